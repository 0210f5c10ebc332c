"""Old code beside new in one benchmark run: an importable ``clutterkit`` of another git revision.

A benchmark that compares this checkout with an earlier commit (``--baseline REV``) runs its
measurement twice: here, and in a child process whose ``clutterkit`` is REV's code. The child
imports REV from a scratch folder built by :func:`baseline_tree` (``git archive`` of REV,
laid out as ``pyproject.toml``'s ``package-dir`` maps the packages: ``synth/`` becomes
``clutterkit/synth`` and so on), so nothing is installed and the working tree is untouched.
The child gets the same arguments plus ``--json FILE`` and writes its figures there.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Callable
from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parent.parent
BASELINE = "f8c5c90"
"""The default revision to compare with: the commit before issue 30's physics work."""


def baseline_tree(rev: str, into: Path) -> Path:
    """Lay out git revision ``rev`` of this repository under ``into`` as an importable
    ``clutterkit`` package tree; returns the folder to put first on ``PYTHONPATH``."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", rev],
                             capture_output=True, check=True).stdout
    source = into / "source"
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(source, filter="data")
    setup = tomllib.loads((source / "pyproject.toml").read_text())["tool"]["setuptools"]
    root = into / "importable"
    for package, folder in sorted(setup["package-dir"].items(), key=lambda kv: kv[0].count(".")):
        target = root.joinpath(*package.split("."))
        if package.count(".") == 0:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to((source / folder).resolve(), target_is_directory=True)
            continue
        if target.is_symlink() or target.exists():  # a sub-folder already there (train/models)
            continue
        target.symlink_to((source / folder).resolve(), target_is_directory=True)
    return root


def run_baseline(rev: str, script: Path, args: list[str], scratch: Path) -> dict:
    """Run benchmark ``script`` with ``args`` on revision ``rev``'s code (module doc) and
    return what it wrote with ``--json``."""
    root = baseline_tree(rev, scratch)
    out = scratch / "baseline.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(REPO / "benchmarks")])}
    subprocess.run([sys.executable, str(script), *args, "--json", str(out)], env=env,
                   check=True, cwd=scratch)
    return json.loads(out.read_text())


def add_options(parser: argparse.ArgumentParser) -> None:
    """``--baseline REV`` (default :data:`BASELINE`; ``none``: this code only) and the
    child's hidden ``--json FILE``."""
    parser.add_argument("--baseline", default=BASELINE, help="git revision to compare with "
                        "('none': this code only)")
    parser.add_argument("--json", default=None, help=argparse.SUPPRESS)  # the baseline child


def side_by_side(args: argparse.Namespace, script: str | Path,
                 measure: Callable[[], dict]) -> tuple[dict, dict] | None:
    """(old, new) figures of benchmark ``script``: ``measure()`` on ``args.baseline``'s code
    in a child process ({} with ``none``), then here. In the child itself (``--json``) it
    writes ``measure()`` there and returns None: the caller stops."""
    if args.json:
        Path(args.json).write_text(json.dumps(measure()))
        return None
    old: dict = {}
    if args.baseline != "none":
        with tempfile.TemporaryDirectory() as scratch:
            old = run_baseline(args.baseline, Path(script).resolve(), list(sys.argv[1:]),
                               Path(scratch))
    return old, measure()
