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
