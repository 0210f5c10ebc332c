"""CIP stem grasps on GT masks of a synthetic plant set, beside the seed's Table 3.

Runs :mod:`clutterkit.grasp.cip` on the ground-truth masks of the Target and Singularized
cuttings of a plant dataset, scores the grasps with the rectangle metric grid
(:mod:`clutterkit.evaluate.grasps`) and prints it beside the seed's Table 3 (002 §4.2: 94 %
at IoU 0.50 / 30°) with the runtime per image (the seed: 15 ms on a Xeon Silver 4216).
Then, in the same run, a few CIR / tie-break variants, and where the predicted grasps lie
relative to the nearest GT rectangle (along and across the stem), which is what decides
the IoU of rectangles only ``h`` = 10 px high.

    python benchmarks/cip.py                       # generates /tmp/cip_bench if missing
    python benchmarks/cip.py --data D --splits test --pictures /tmp/cip_cases.png
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
from machine import cpu_name

from clutterkit.config import load_config
from clutterkit.dataset import Dataset
from clutterkit.evaluate.grasps import (
    SEED_TABLE_3,
    grid_markdown,
    ground_truth_rects,
    rect_corners,
    rectangle_metric_grid,
)
from clutterkit.grasp.cip_config import CIPConfig
from clutterkit.grasp.plants import grasps_on_ground_truth

VARIANTS = {
    "seed (CIR 0.5 x 0.9 on the main stem, most-room tie-break)": [],
    "before issue 28: CIR on the box centre, clearance tie-break": ["cir_centre=box",
                                                                    "tie_break=clearance"],
    "CIR on the box centre, main-stem most-room tie-break": ["cir_centre=box"],
    "CIR on the main stem, clearance tie-break": ["tie_break=clearance"],
    "CIR 1.0 x 0.9 (no horizontal limit)": ["cir_ratio=[1.0,0.9]"],
    "stem 2-9 px (the generator's thickest bases)": ["stem_width_range_px=[2,9]",
                                                     "leaf_kernel_px=11"],
    "tie-break by CIR centre only": ["tie_break=centre"],
}


def ensure_dataset(root: Path, num: int) -> None:
    if (root / "dataset.json").is_file():
        return
    print(f"generating {root} ({num} images) ...", flush=True)
    subprocess.run([sys.executable, "-m", "clutterkit.cli", "synth", "plants", "--out", str(root),
                    "--num", str(num), "--workers", "1", "--quiet"], check=True)


def run(ds: Dataset, splits: list[str], sets: list[str]) -> tuple[list[dict], dict, dict, dict]:
    """Grasps, GT rects, timing (summed over splits) and annotations by id."""
    config = load_config(CIPConfig, None, sets)
    records, gt, anns = [], {}, {}
    timing = {"images": 0, "instances": 0, "seconds": 0.0, "cpu_seconds": 0.0}
    for split in splits:
        instances = ds.load(split)
        recs, t = grasps_on_ground_truth(instances, config)
        records += recs
        gt.update(ground_truth_rects(instances))
        anns.update({a["id"]: a for a in instances["annotations"]})
        for k in timing:
            timing[k] += t[k]
    return records, gt, timing, anns


def offsets(records: list[dict], gt: dict) -> list[dict]:
    """Per predicted grasp: offset to the nearest GT rect centre, along / across its stem."""
    rows = []
    for rec in records:
        rects = gt.get(rec["annotation_id"])
        if not rects or rec["rect"] is None:
            continue
        centre = np.array(rec["rect"][:2])
        dist = [float(np.hypot(*(centre - np.array(r[:2])))) for r in rects]
        near = rects[int(np.argmin(dist))]
        t = math.radians(near[4])
        finger_axis = np.array([math.cos(t), math.sin(t)])       # across the stem
        stem_axis = np.array([-math.sin(t), math.cos(t)])         # along the stem
        d = centre - np.array(near[:2])
        rows.append({"annotation_id": rec["annotation_id"], "distance": min(dist),
                     "along": float(d @ stem_axis), "across": float(d @ finger_axis),
                     "width_error": rec["rect"][2] - near[2]})
    return rows


def pictures(path: Path, ds: Dataset, anns: dict, records: list[dict], gt: dict,
             ids: list[int], scale: int = 3) -> None:
    """A contact sheet: mask white, GT rects green (main one yellow), ours red."""
    import cv2

    from clutterkit.masks import decode_rle

    by_id = {r["annotation_id"]: r for r in records}
    tiles = []
    for ann_id in ids:
        ann = anns[ann_id]
        mask = decode_rle(ann["segmentation"])
        x, y, w, h = (int(v) for v in ann["bbox"])
        x0, y0 = max(0, x - 8), max(0, y - 8)
        x1, y1 = min(mask.shape[1], x + w + 8), min(mask.shape[0], y + h + 8)
        tile = np.where(mask[y0:y1, x0:x1, None], 235, 45).astype(np.uint8).repeat(3, axis=2)
        tile = cv2.resize(tile, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)

        origin = np.array([x0 - 0.5, y0 - 0.5])
        drawn = [(rect, (0, 220, 255) if k == 0 else (0, 180, 0))
                 for k, rect in enumerate(gt.get(ann_id, []))]
        if by_id[ann_id]["rect"] is not None:
            drawn.append((by_id[ann_id]["rect"], (0, 0, 255)))
        for rect, colour in drawn:
            corners = (rect_corners(rect) - origin) * scale
            cv2.polylines(tile, [np.round(corners).astype(np.int32)], True, colour, 2)
        cv2.putText(tile, f"ann {ann_id}", (4, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 80, 0), 2)
        tiles.append(tile)
    if not tiles:
        return
    height = max(t.shape[0] for t in tiles)
    row = np.concatenate([np.pad(t, ((0, height - t.shape[0]), (0, 6), (0, 0))) for t in tiles],
                         axis=1)
    cv2.imwrite(str(path), row)
    print(f"pictures: {path} (white mask, yellow GT grasp, green GT alternatives, red CIP)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("/tmp/cip_bench"))
    parser.add_argument("--num", type=int, default=30, help="images to generate if --data is missing")
    parser.add_argument("--splits", default="train,val,test",
                        help="comma-separated splits to pool (default: all, for more instances)")
    parser.add_argument("--pictures", type=Path, default=None,
                        help="write a PNG of up to 8 missed instances here")
    args = parser.parse_args()
    ensure_dataset(args.data, args.num)
    ds = Dataset(args.data)
    splits = [s for s in args.splits.split(",") if s in ds.splits()]

    results = {}
    for name, sets in VARIANTS.items():
        records, gt, timing, anns = run(ds, splits, sets)
        results[name] = (records, gt, timing, anns, rectangle_metric_grid(records, gt))

    name = next(iter(VARIANTS))
    records, gt, timing, anns, grid = results[name]
    print(f"\nCIP on GT masks of {args.data} ({'+'.join(splits)}): {timing['images']} images, "
          f"{grid['num_instances']} Target/Singularized cuttings with a GT grasp "
          f"({timing['instances']} masks run; {grid['num_no_grasp']} without a grasp)")
    print(f"\nRectangle metric, {name} — ours (seed Table 3):\n")
    print(grid_markdown(grid, SEED_TABLE_3))
    ms_image = 1000 * timing["seconds"] / max(timing["images"], 1)
    cpu_image = 1000 * timing["cpu_seconds"] / max(timing["images"], 1)
    cpu_inst = 1000 * timing["cpu_seconds"] / max(timing["instances"], 1)
    print(f"\nruntime per image: {ms_image:.1f} ms wall, {cpu_image:.1f} ms CPU "
          f"({cpu_inst:.1f} ms CPU per cutting) on {cpu_name()}; the seed: 15 ms per image on "
          f"a Xeon Silver 4216 — ratio ours/seed {cpu_image / 15.0:.1f}x (CPU), "
          f"{ms_image / 15.0:.1f}x (wall, on a shared machine)")

    print("\nVariants at 30° for IoU 0.25 / 0.50 / 0.75 (the seed: 95 / 94 / 67 %):")
    for variant, (*_, g) in results.items():
        column = [row[g["angle_thresholds_deg"].index(30.0)] for row in g["accuracy"]]
        cells = " / ".join("n/a" if v is None else f"{100 * v:.0f}" for v in column)
        print(f"  {variant:62s} {cells} %")

    rows = offsets(records, gt)
    if rows:
        along = np.abs([r["along"] for r in rows])
        across = np.abs([r["across"] for r in rows])
        width = np.array([r["width_error"] for r in rows])
        n = len(rows)
        print(f"\nWhere the {n} grasps lie (seed config) relative to the nearest GT rect centre:")
        print(f"  across the stem: median {np.median(across):.2f} px, {np.mean(across <= 1):.0%} "
              f"within 1 px; width error median {np.median(width):+.2f} px")
        print(f"  along the stem:  median {np.median(along):.1f} px; "
              f"<= 3.3 px (IoU > 0.5 possible) {np.mean(along <= 10 / 3):.0%}, "
              f"3.3-10 px {np.mean((along > 10 / 3) & (along <= 10)):.0%}, "
              f"> 10 px (another stretch of stem) {np.mean(along > 10):.0%}")
    if args.pictures:
        missed = [r["annotation_id"] for r in grid["instances"] if r["best_iou"] <= 0.5]
        pictures(args.pictures, ds, anns, records, gt, missed[:8])
    print("\n" + json.dumps({"standard_iou50_angle30": grid["accuracy"][1][2],
                             "ms_per_image": ms_image, "cpu_ms_per_image": cpu_image}))


if __name__ == "__main__":
    main()
