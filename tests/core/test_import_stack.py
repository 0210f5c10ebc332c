"""The packages form a stack (README, "Layout"): an import between two packages points down.

The graph is built from the files (the folders the packages import from), with every
import in them, function-local ones included::

    clutterkit (format, masks, config, results reader)  ←  grasp  ←  evaluate, synth
      ←  train (may use both)  ←  sim, experiment (experiment may use sim)  ←  the root CLI

A package never imports one of its own rank (bar experiment → sim) or above it, so there
is no circle between packages.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RANK = {"clutterkit": 0, "grasp": 1, "evaluate": 2, "synth": 2, "train": 3, "sim": 4,
        "experiment": 4, "cli": 5}
"""Package → its rank in the stack; ``cli`` is the root command, ``clutterkit/cli.py``."""
ALSO_ALLOWED = {("experiment", "sim")}


def package_of(module: str) -> str | None:
    """The stack package of module ``clutterkit.x.y`` (None for another distribution)."""
    parts = module.split(".")
    if parts[0] != "clutterkit":
        return None
    if len(parts) > 1 and parts[1] in RANK and parts[1] != "clutterkit":
        return parts[1]
    return "cli" if parts[1:2] == ["cli"] else "clutterkit"


def import_edges(package_folders: dict[str, Path]) -> list[tuple[str, str, str]]:
    """``(from package, to package, "file:line module")`` of every clutterkit import between
    two packages, in every file of every package."""
    edges = []
    for package, folder in package_folders.items():
        for path in sorted(folder.glob("*.py")):
            name = f"{package}.{path.stem}"
            source = package_of(name)
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    targets = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom):
                    assert node.level == 0, f"{path}:{node.lineno}: a relative import"
                    targets = [node.module]
                else:
                    continue
                for target in targets:
                    to = package_of(target)
                    if to is not None and to != source:
                        where = f"{folder.name}/{path.name}:{node.lineno} {target}"
                        edges.append((source, to, where))
    return edges


def against_the_stack(edges) -> list[str]:
    """The edges that do not point down the stack."""
    return [f"{a} -> {b}: {where}" for a, b, where in edges
            if not (RANK[b] < RANK[a] or (a, b) in ALSO_ALLOWED)]


def test_every_import_between_packages_points_down_the_stack(package_folders):
    edges = import_edges(package_folders)
    assert len(edges) > 100  # the walk reached the packages (function-local imports too)
    assert {("train", "evaluate"), ("sim", "synth"), ("experiment", "train")} <= {
        (a, b) for a, b, _ in edges}
    assert against_the_stack(edges) == []


def test_the_check_catches_an_upward_import():
    edges = [("synth", "sim", "synth/ycb.py:1 clutterkit.sim.trial"),
             ("grasp", "evaluate", "grasp/cli.py:1 clutterkit.evaluate.coco"),
             ("evaluate", "synth", "evaluate/x.py:1 clutterkit.synth.render"),
             ("sim", "experiment", "sim/x.py:1 clutterkit.experiment.runner")]
    assert len(against_the_stack(edges)) == 4
    assert against_the_stack([("experiment", "sim", "ok"), ("cli", "sim", "ok")]) == []


START_UP = "# start-up: defers "
"""The comment a function-local import carries, on its line or the line above: what importing
it at the top of its file would load for every importer (``# start-up: defers torch, cv2``)."""


def unexplained_local_imports(path: Path, source: str) -> list[str]:
    """``"file:line"`` of every import inside a function of ``source`` with no start-up comment
    naming what it defers."""
    lines = source.splitlines()
    missing = []
    for node in ast.walk(ast.parse(source, str(path))):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for inner in ast.walk(node):
            if isinstance(inner, ast.Import | ast.ImportFrom):
                here = lines[inner.lineno - 1]
                above = lines[inner.lineno - 2].strip() if inner.lineno > 1 else ""
                if START_UP not in here and not above.startswith(START_UP):
                    missing.append(f"{path.parent.name}/{path.name}:{inner.lineno}")
    return missing


def test_every_function_local_import_says_what_it_keeps_out_of_start_up(package_folders):
    missing, deferred = [], set()
    for folder in package_folders.values():
        for path in sorted(folder.glob("*.py")):
            source = path.read_text()
            missing += unexplained_local_imports(path, source)
            for line in source.splitlines():
                if START_UP in line:
                    deferred.update(n.strip() for n in line.split(START_UP)[1].split(","))
    assert missing == []
    assert "torch" in deferred  # the walk reached the comments
    unknown = {name for name in deferred if importlib.util.find_spec(name) is None}
    assert unknown == set(), "a start-up comment names a module that does not exist"


def test_the_start_up_check_catches_an_unexplained_local_import():
    source = ("import os\n\n\ndef f():\n    import json\n    return json\n\n\n"
              "def g():\n    import torch  # start-up: defers torch\n\n    # start-up: defers cv2\n"
              "    import cv2\n    return torch, cv2\n")
    assert unexplained_local_imports(Path("pkg/m.py"), source) == ["pkg/m.py:5"]
