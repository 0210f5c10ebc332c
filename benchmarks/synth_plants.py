"""Benchmark of the plant generator, measured side by side in one run.

Prints: images/s at --workers 1 and 2 and their ratio (target ≥ 1.8×); the ratio of
generation time to the encode-only bound — the time to PNG-encode the same images and
panoptic PNGs, RLE-encode the same masks and write the same JSON, with the encoders the
writer itself uses (``encode_png``, ``encode_panoptic_png``, ``encode_rle``), from arrays
already in memory (target ≤ 1.5×); and peak memory (peak RSS, VmHWM) of generation at two
--num values, which must not grow with --num.

    python benchmarks/synth_plants.py [--num 150] [--size 640]

With ``--backend ray`` it prints instead: images/s of ``--backend ray`` on a local 2-CPU Ray
against the 2-worker process pool, the two interleaved in one run, and their ratio (target
≥ 0.9×); Ray is started (and its two workers warmed) once, before the timed runs.

The local run ends with the cost of each blending mode: the same --blend-num compositions
generated in memory (no writing) with only that mode's weight, in ms per image beside
``none`` (hard paste), side by side in one run; ``--blend-only`` measures only that.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from clutterkit.dataset import Dataset, encode_panoptic_png, encode_png
from clutterkit.masks import decode_rle, encode_rle
from clutterkit.outdir import atomic_write_bytes
from clutterkit.synth.blend import BLEND_MODES
from clutterkit.synth.plants import build_generator
from clutterkit.synth.runner import RunOptions, run

# VmHWM (this process's own peak RSS); ru_maxrss would carry the parent's over fork + exec.
MEMORY_PROBE = """
import sys
from pathlib import Path
from clutterkit.synth.plants import build_generator
from clutterkit.synth.runner import RunOptions, run
run(build_generator(None, [f"size=[{sys.argv[2]},{sys.argv[2]}]"]),
    RunOptions(out=Path(sys.argv[3]), num=int(sys.argv[1]), seed=0, workers=1, progress=False))
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0]
print(int(hwm.split()[1]) / 1024)
"""


def generate(out: Path, num: int, size: int, workers: int, backend: str = "local") -> float:
    gen = build_generator(None, [f"size=[{size},{size}]"])
    start = time.perf_counter()
    run(gen, RunOptions(out=out, num=num, seed=0, workers=workers, progress=False,
                        backend=backend))
    return time.perf_counter() - start


def ray_vs_pool(num: int, size: int, tmp: Path, rounds: int = 2) -> None:
    """Print --backend ray (local Ray, 2 CPUs) vs the 2-worker pool, interleaved."""
    import logging

    import ray

    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    try:
        generate(tmp / "warm", 8, size, 2, backend="ray")
        pool, on_ray = [], []
        for r in range(rounds):
            for backend, times in (("local", pool), ("ray", on_ray)):
                times.append(generate(tmp / f"{backend}{r}", num, size, 2, backend=backend))
                shutil.rmtree(tmp / f"{backend}{r}")
    finally:
        ray.shutdown()
    print(f"plant generator, {num} images at {size}x{size}, {rounds} interleaved rounds")
    for name, times in (("pool, 2 workers", pool), ("ray, 2 CPUs    ", on_ray)):
        runs = ", ".join(f"{t:.2f}" for t in times)
        print(f"  {name}: {num / min(times):7.2f} images/s  (runs: {runs} s)")
    print(f"  ray / pool throughput (best runs): {min(pool) / min(on_ray):.2f}x   "
          f"(target >= 0.9x)")


def encode_bound(dataset: Path, scratch: Path) -> float:
    """Seconds to encode and write what ``dataset`` holds, from decoded arrays in memory."""
    ds = Dataset(dataset)
    items = []
    for split in ds.splits():
        data = ds.load(split)
        by_image: dict[int, list] = {}
        for ann in data["annotations"]:
            by_image.setdefault(ann["image_id"], []).append(ann)
        for image in data["images"]:
            anns = by_image.get(image["id"], [])
            masks = [decode_rle(a["segmentation"]) for a in anns]
            masks += [decode_rle(a["amodal_segmentation"]) for a in anns]
            items.append((image, ds.read_image(image), ds.read_panoptic(image), masks, anns))
    scratch.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    records = []
    for image, rgb, pan, masks, anns in items:
        atomic_write_bytes(scratch / f"i{image['id']}.png", encode_png(rgb))
        atomic_write_bytes(scratch / f"p{image['id']}.png", encode_panoptic_png(pan))
        rles = [encode_rle(m) for m in masks]
        records.append({"image": image, "annotations": anns, "rles": rles})
    (scratch / "all.json").write_text(json.dumps(records, separators=(",", ":")))
    return time.perf_counter() - start


def peak_memory_mb(num: int, size: int, out: Path) -> float:
    result = subprocess.run([sys.executable, "-c", MEMORY_PROBE, str(num), str(size), str(out)],
                            capture_output=True, text=True, check=True)
    return float(result.stdout.strip().splitlines()[-1])


def blend_costs(num: int, size: int, rounds: int = 5) -> dict[str, float]:
    """Seconds per image of ``generate`` (composition + render + labels, in memory) with
    only one blending mode's weight, for each mode; the same images (seeds) for every mode.
    Timed in CPU seconds of this process (``time.process_time``: time spent waiting for a
    busy CPU does not count); the modes take turns over ``rounds`` rounds and each keeps its
    fastest round, so load from other processes falls on all of them alike."""
    gens = {}
    for mode in BLEND_MODES:
        weights = [f"blend.{m}={1.0 if m == mode else 0.0}" for m in BLEND_MODES]
        gens[mode] = build_generator(None, [f"size=[{size},{size}]", *weights])
    plan = gens["none"].plan(num, 0)
    costs = {mode: float("inf") for mode in BLEND_MODES}
    for _ in range(rounds):
        for mode, gen in gens.items():
            start = time.process_time()
            for i in range(num):
                gen.generate(i, np.random.default_rng([0, i]), plan[i])
            costs[mode] = min(costs[mode], (time.process_time() - start) / num)
    return costs


def print_blend_costs(num: int, size: int) -> None:
    costs = blend_costs(num, size)
    base = costs["none"]
    print(f"blending cost per image, {num} images at {size}x{size} (generate only, no writing; "
          "CPU time, fastest of 5 interleaved rounds)")
    for mode, seconds in costs.items():
        print(f"  {mode:9s} {1000 * seconds:7.2f} ms/image  (+{1000 * (seconds - base):6.2f} ms, "
              f"{seconds / base:.2f}x none)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=150)
    parser.add_argument("--size", type=int, default=640)
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help="ray: time --backend ray against the process pool instead")
    parser.add_argument("--blend-num", type=int, default=20)
    parser.add_argument("--blend-only", action="store_true",
                        help="measure only the blending modes (a short run)")
    args = parser.parse_args()
    if args.blend_only:
        print_blend_costs(args.blend_num, args.size)
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench_plants_"))
    try:
        if args.backend == "ray":
            ray_vs_pool(args.num, args.size, tmp)
            return
        t1 = generate(tmp / "w1", args.num, args.size, 1)
        t2 = generate(tmp / "w2", args.num, args.size, 2)
        bound = encode_bound(tmp / "w1", tmp / "bound")
        # The runner also writes parts, the card and validates; all of it is counted in t1.
        mem_small = peak_memory_mb(args.num // 2, args.size, tmp / "m1")
        mem_large = peak_memory_mb(args.num * 2, args.size, tmp / "m2")
        print(f"plant generator, {args.num} images at {args.size}x{args.size}")
        print(f"  workers 1: {args.num / t1:7.2f} images/s  ({t1:.2f} s)")
        print(f"  workers 2: {args.num / t2:7.2f} images/s  ({t2:.2f} s)")
        print(f"  speed-up 2 vs 1 workers: {t1 / t2:.2f}x   (target >= 1.8x)")
        print(f"  encode-only bound: {args.num / bound:7.2f} images/s  ({bound:.2f} s)")
        print(f"  generation / encode bound: {t1 / bound:.2f}x   (target <= 1.5x)")
        print(f"  peak RSS: {mem_small:.0f} MB at --num {args.num // 2}, "
              f"{mem_large:.0f} MB at --num {args.num * 2} "
              f"(ratio {mem_large / mem_small:.2f})")
        print_blend_costs(args.blend_num, args.size)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
