"""What holds on other CPUs: the learning tests on other kernel paths (and once with a model
that cannot learn), and the generators' bytes under the same settings.

Training is bit-identical only for one CPU and one thread count: torch picks its kernels by
instruction set (``ATEN_CPU_CAPABILITY``), oneDNN by its own (``DNNL_MAX_CPU_ISA``), and
reductions split by thread. A test asserting what training reaches (AP, a loss ratio, a
correlation) must hold with margin on every path. This script runs the learning tests once
per *cell* of a matrix that covers every value of every axis:

- ``ATEN_CPU_CAPABILITY`` ∈ {default, avx2, avx512 where the CPU has it};
- ``DNNL_MAX_CPU_ISA`` ∈ {native, AVX2, SSE41};
- torch threads ∈ {1, 2} (``CLUTTERKIT_TEST_THREADS`` and ``OMP_NUM_THREADS``);
- model seeds 0, 1, 2 (``CLUTTERKIT_TEST_SEED``),

plus a *null* cell (``CLUTTERKIT_NULL_LEARNING=1``: ``Tensor.backward`` does nothing) in
which every learning test must fail. Each ``expect(...)`` in a test appends its value to a
JSONL log (``tests/conftest.py``); the table reads those logs.

``datasets`` generates a few images with each built-in generator (plants, cucumbers, ycb)
in every cell but the null one, and in two more that hold numpy, OpenCV and llvmpipe to AVX2
and to SSE, with ``SOURCE_DATE_EPOCH`` pinned; it compares the files' sha256 with cell 0's.

Usage (``make test-matrix`` runs both)::

    python tests/cpu_matrix.py learning [--jobs 2] [-k EXPR] [--cells 0,3,null] [--out DIR]
    python tests/cpu_matrix.py datasets [--jobs 2] [--cells 0,1] [--out DIR]

Exit status 0 when every cell passes and the null cell fails every learning test (datasets:
every cell's bytes equal cell 0's), 1 when not. A learning cell on a SIMD path takes a
few minutes at one thread; the ATen ``default`` cells (no SIMD) take several times that.
``--jobs 2`` runs two one-thread cells at once; a two-thread cell runs alone.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Cell:
    """One run of the learning tests: kernel paths (``None`` = the CPU's own), threads,
    seed; ``null`` makes every gradient vanish."""

    name: str
    aten: str | None
    dnnl: str | None
    threads: int
    seed: int
    null: bool = False
    extra: tuple[tuple[str, str], ...] = ()
    """More environment: the SIMD switches of numpy, OpenCV and Mesa's llvmpipe (datasets)."""

    def env(self, log: Path) -> dict[str, str]:
        """The environment of this cell's pytest process, logging ``expect`` to ``log``."""
        env = {k: v for k, v in os.environ.items()
               if k not in ("ATEN_CPU_CAPABILITY", "DNNL_MAX_CPU_ISA")}
        if self.aten:
            env["ATEN_CPU_CAPABILITY"] = self.aten
        if self.dnnl:
            env["DNNL_MAX_CPU_ISA"] = self.dnnl
        env.update({"CLUTTERKIT_TEST_THREADS": str(self.threads),
                    "OMP_NUM_THREADS": str(self.threads), "CLUTTERKIT_TEST_SEED": str(self.seed),
                    "CLUTTERKIT_LEARNING_LOG": str(log), "PYOPENGL_PLATFORM": "egl"})
        if self.null:
            env["CLUTTERKIT_NULL_LEARNING"] = "1"
        env.update(self.extra)
        return env

    def label(self) -> str:
        """``aten/dnnl/threads/seed`` as the table prints it."""
        return (f"{self.aten or 'native'}/{self.dnnl or 'native'}/{self.threads}t/"
                f"s{self.seed}" + (" NULL" if self.null else ""))


def cells(has_avx512: bool) -> list[Cell]:
    """Eight cells covering every axis value (avx512 ones fall back to native without it),
    then the null cell."""
    top = "avx512" if has_avx512 else None
    return [
        Cell("0", "default", None, 1, 0),
        Cell("1", "avx2", "AVX2", 1, 1),
        Cell("2", top, None, 2, 2),
        Cell("3", "default", "SSE41", 2, 1),
        Cell("4", "avx2", "SSE41", 1, 2),
        Cell("5", top, "AVX2", 1, 0),
        Cell("6", "avx2", "AVX2", 2, 0),
        Cell("7", "default", "AVX2", 1, 2),
        Cell("null", None, None, 1, 0, null=True),
    ]


AVX2_LIBRARIES = (("NPY_DISABLE_CPU_FEATURES", "X86_V4 AVX512_ICL AVX512_SPR"),
                  ("OPENCV_CPU_DISABLE", "AVX512_SKX,AVX512_CLX,AVX_VNNI"),
                  ("LP_NATIVE_VECTOR_WIDTH", "256"))
SSE_LIBRARIES = (("NPY_DISABLE_CPU_FEATURES", "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"),
                 ("OPENCV_CPU_DISABLE", "SSE4_1,SSE4_2,AVX,FP16,AVX2,AVX_VNNI,AVX512_SKX,"
                                        "AVX512_CLX"),
                 ("LP_NATIVE_VECTOR_WIDTH", "128"))
"""numpy's, OpenCV's and llvmpipe's own dispatch held to AVX2 or to SSE (a feature the CPU
lacks is simply not used; numpy refuses to disable its baseline, X86_V2, so SSE here is
SSE4.2)."""


def dataset_cells(has_avx512: bool) -> list[Cell]:
    """The learning cells but the null one, then two that hold every library the generators
    use (numpy, OpenCV, pyrender's llvmpipe) to AVX2 and to SSE."""
    return [c for c in cells(has_avx512) if not c.null] + [
        Cell("avx2-libs", "avx2", "AVX2", 2, 0, extra=AVX2_LIBRARIES),
        Cell("sse-libs", "default", "SSE41", 1, 0, extra=SSE_LIBRARIES),
    ]


def native_capability(env: dict[str, str] | None = None) -> str:
    """The ATen kernel path torch picks under ``env`` (e.g. ``AVX2``, ``DEFAULT``)."""
    code = "import torch; print(torch.backends.cpu.get_cpu_capability())"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=True).stdout.strip()


def run_cell(cell: Cell, out: Path, pytest_args: list[str]) -> dict:
    """Run the learning tests under ``cell``; its records, test outcomes, path and seconds."""
    log, junit = out / f"cell_{cell.name}.jsonl", out / f"cell_{cell.name}.xml"
    log.unlink(missing_ok=True)
    env = cell.env(log)
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "pytest", "-m", "learning", "-q",
                           "-p", "no:cacheprovider", f"--junitxml={junit}", *pytest_args],
                          cwd=REPO, env=env, capture_output=True, text=True)
    (out / f"cell_{cell.name}.out").write_text(done.stdout + done.stderr)
    records = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    outcomes = {}
    if junit.exists():
        for case in ET.parse(junit).getroot().iter("testcase"):
            test = f"{case.get('classname', '').replace('.', '/')}.py::{case.get('name')}"
            failed = any(child.tag in ("failure", "error") for child in case)
            outcomes[test] = "failed" if failed else "passed"
    return {"cell": cell, "records": records, "outcomes": outcomes, "rc": done.returncode,
            "capability": native_capability(env), "seconds": time.monotonic() - start}


def _test_key(test: str) -> str:
    return test.split("::")[-1]


def _failed(result: dict) -> set[str]:
    """The tests of a cell that failed: by pytest and, in the null cell (where ``expect``
    records without raising), by any assertion that did not hold."""
    failed = {t for t, o in result["outcomes"].items() if o == "failed"}
    if result["cell"].null:
        failed |= {rec["test"] for rec in result["records"] if not rec["passed"]}
    return failed


def report(results: list[dict]) -> bool:
    """Print the per-quantity table and the per-cell lines; True when the matrix holds."""
    normal = [r for r in results if not r["cell"].null]
    null = next((r for r in results if r["cell"].null), None)
    print("cells:")
    for r in results:
        failed = _failed(r)
        names = sorted(_test_key(t) for t in failed)
        print(f"  {r['cell'].label():28s} ATen {r['capability']:8s} {r['seconds']:5.0f} s  "
              f"{len(r['outcomes']) - len(failed)} passed, {len(failed)} failed"
              + (f": {', '.join(names)}" if names and not r["cell"].null else ""))
    quantities: dict[tuple[str, str], dict] = {}
    for r in results:
        for rec in r["records"]:
            q = quantities.setdefault((rec["test"], rec["name"]),
                                      {"op": rec["op"], "threshold": rec["threshold"],
                                       "values": [], "null": None})
            if r["cell"].null:
                q["null"] = rec["value"]
            else:
                q["values"].append(rec["value"])
    print(f"\n{'test':58s} {'quantity':38s} {'assert':>9s} {'worst':>8s} {'median':>8s} "
          f"{'n':>2s} {'null':>8s}")
    ok = True
    for (test, name), q in sorted(quantities.items()):
        values = q["values"]
        worst = (max if q["op"] == "<" else min)(values) if values else float("nan")
        median = statistics.median(values) if values else float("nan")
        null_value = "-" if q["null"] is None else f"{q['null']:.4g}"
        print(f"{_test_key(test)[:58]:58s} {name[:38]:38s} {q['op']} {q['threshold']:<7.4g} "
              f"{worst:8.4g} {median:8.4g} {len(values):2d} {null_value:>8s}")
    for r in normal:
        if r["rc"] != 0:
            ok = False
            print(f"FAIL: cell {r['cell'].label()} exit {r['rc']} "
                  f"(see cell_{r['cell'].name}.out)")
    if null is not None:
        tests = set(null["outcomes"]) or {rec["test"] for rec in null["records"]}
        meets = sorted(_test_key(t) for t in tests - _failed(null))
        if meets:
            ok = False
            print(f"FAIL: a model that cannot learn passes {', '.join(meets)}")
        else:
            print(f"null cell: all {len(tests)} learning tests fail without gradients")
    return ok


GENERATORS = {
    "plants": ["--num", "3"],
    "cucumbers": ["--num", "2", "--set", "pile.max=6"],
    "ycb": ["--num", "2", "--set", "scenes=piled", "--set", "background=textured"],
}
"""The generators ``datasets`` runs, with their (small) arguments; default image sizes."""


def generate_cell(cell: Cell, out: Path) -> dict[str, dict[str, str]]:
    """Generate every set of ``GENERATORS`` under ``cell``'s environment into ``out/cell_N/``;
    ``{generator: {relative path: sha256}}``. Raises when a generator fails."""
    env = {**cell.env(out / "unused.jsonl"), "SOURCE_DATE_EPOCH": "1700000000"}
    digests = {}
    for name, extra in GENERATORS.items():
        root = out / f"cell_{cell.name}" / name
        done = subprocess.run([sys.executable, "-m", "clutterkit.cli", "synth", name, "--out",
                               str(root), "--overwrite", "--quiet", "--workers", "1",
                               "--seed", "0", *extra], cwd=REPO, env=env, capture_output=True,
                              text=True)
        if done.returncode != 0:
            raise RuntimeError(f"synth {name} failed in cell {cell.label()}: "
                               f"{done.stdout[-500:]}{done.stderr[-500:]}")
        digests[name] = {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
                         for p in sorted(root.rglob("*"))
                         if p.is_file() and not p.name.startswith(".")}
    return digests


def report_datasets(chosen: list[Cell], digests: list[dict]) -> bool:
    """Print, per generator, whether every cell's files equal the first cell's."""
    ok = True
    for name in GENERATORS:
        base = digests[0][name]
        differing = {}
        for cell, d in zip(chosen[1:], digests[1:], strict=True):
            files = sorted(p for p in set(base) | set(d[name]) if base.get(p) != d[name].get(p))
            if files:
                differing[cell.label()] = files
        if differing:
            ok = False
            print(f"{name}: DIFFERS from {chosen[0].label()} in")
            for label, files in differing.items():
                print(f"  {label}: {len(files)} files, e.g. {', '.join(files[:4])}")
        else:
            print(f"{name}: {len(base)} files byte-identical in all {len(chosen)} cells")
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("what", choices=["learning", "datasets"], nargs="?", default="learning",
                        help="run the learning tests (default) or compare generated bytes")
    parser.add_argument("--jobs", type=int, default=2, help="cells run at once (default 2)")
    parser.add_argument("--cells", default="all",
                        help="comma-separated cell names (0-7, null) or 'all'")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the per-cell logs (default: a temporary one)")
    parser.add_argument("-k", default=None, help="pytest -k expression to pick tests")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix=f"cpu_matrix_{args.what}_"))
    out.mkdir(parents=True, exist_ok=True)
    native = native_capability()
    has_avx512 = native.upper().startswith("AVX512")
    chosen = dataset_cells(has_avx512) if args.what == "datasets" else cells(has_avx512)
    if args.cells != "all":
        wanted = set(args.cells.split(","))
        chosen = [c for c in chosen if c.name in wanted]
    print(f"{args.what} matrix: {len(chosen)} cells, native ATen path {native}, files in {out}",
          flush=True)
    if args.what == "datasets":
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            digests = list(pool.map(lambda c: generate_cell(c, out), chosen))
        return 0 if report_datasets(chosen, digests) else 1
    pytest_args = ["-k", args.k] if args.k else []
    # One-thread cells run --jobs at a time; a multi-thread cell runs alone: torch's OpenMP
    # threads spin while they wait, and beside another cell they took 10-50 times as long.
    single = [c for c in chosen if c.threads == 1]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        done = dict(zip(single, pool.map(lambda c: run_cell(c, out, pytest_args), single),
                        strict=True))
    done.update({c: run_cell(c, out, pytest_args) for c in chosen if c.threads > 1})
    return 0 if report([done[c] for c in chosen]) else 1


if __name__ == "__main__":
    sys.exit(main())
