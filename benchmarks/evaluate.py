"""Benchmark: ``clutterkit evaluate``'s mask AP and PQ vs bare pycocotools on the same files.

    .venv/bin/python benchmarks/evaluate.py [--data D] [--num 500] [--size 256] [--repeats 3]

Without ``--data`` it generates ``--num`` plant images (``clutterkit synth plants``, all in the
test split) under a temporary folder. Predictions are the GT with noise: each mask shifted by
up to 1 px and, for a third of them, grown or shrunk by one pixel, 5 % of instances missed, one false positive per
ten images, random scores; a panoptic prediction is painted from the same masks in score
order. It then times, in one run and interleaved (median of ``--repeats``):

* **bare** pycocotools: ``COCO(instances.json)``, ``loadRes(results.json)``, ``COCOeval(segm)``
  evaluate + accumulate + summarize;
* **ours, AP part**: reading the split and results (:func:`clutterkit.evaluate.coco.
  read_results`, with its checks, RLE strings included) and
  :func:`clutterkit.evaluate.quality.ap_tables` for ``segm`` (Table 1 rows, per class, PR
  curves, formatted from the one COCOeval run of ``coco_eval``);
* **ours, PQ**: :func:`clutterkit.evaluate.panoptic.panoptic_quality` over the PNGs.

It prints the seconds, the ratio ours-AP / bare (target ≤ 1.2) and checks that both give
the same AP.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def generate(out: Path, num: int, size: int) -> None:
    exe = Path(sys.executable).with_name("clutterkit")
    subprocess.run([str(exe), "synth", "plants", "--out", str(out), "--num", str(num),
                    "--workers", "2", "--set", f"size=[{size},{size}]",
                    "--set", "splits=[0,0,1]", "-q"], check=True)


def noisy_predictions(data: Path, pred: Path, seed: int = 0) -> int:
    """Write ``pred/results.json`` and ``pred/panoptic*`` from the GT with noise."""
    from clutterkit.dataset import Dataset, encode_panoptic_png
    from clutterkit.masks import decode_rle, encode_rle, mask_bbox
    from clutterkit.outdir import atomic_write_bytes

    rng = np.random.default_rng(seed)
    ds = Dataset(data)
    gt = ds.load("test")
    stuff = [c["id"] for c in ds.categories if not c.get("isthing", 1)]
    by_image: dict[int, list] = {}
    for ann in gt["annotations"]:
        by_image.setdefault(ann["image_id"], []).append(ann)
    kernel = np.ones((3, 3), np.uint8)
    results, panoptic = [], []
    for img in gt["images"]:
        h, w = img["height"], img["width"]
        dets = []
        for ann in by_image.get(img["id"], []):
            if rng.random() < 0.05:
                continue
            m = decode_rle(ann["segmentation"]).astype(np.uint8)
            dx, dy = rng.integers(-1, 2, size=2)
            m = np.roll(np.roll(m, int(dx), axis=1), int(dy), axis=0)
            op = rng.integers(6)
            m = cv2.dilate(m, kernel) if op == 1 else (cv2.erode(m, kernel) if op == 2 else m)
            if m.any():
                dets.append((float(rng.uniform(0.3, 1.0)), ann["category_id"], m.astype(bool)))
        if rng.random() < 0.1:
            m = np.zeros((h, w), bool)
            y, x = rng.integers(0, h - 20), rng.integers(0, w - 20)
            m[y:y + 20, x:x + 20] = True
            dets.append((float(rng.uniform(0.0, 0.5)), 1, m))
        ids = np.zeros((h, w), np.int32)
        segments = []
        for k, (score, cat, m) in enumerate(sorted(dets, key=lambda d: -d[0]), 1):
            results.append({"image_id": img["id"], "category_id": int(cat), "score": score,
                            "bbox": mask_bbox(m), "segmentation": encode_rle(m)})
            free = m & (ids == 0)
            if free.any():
                ids[free] = k
                segments.append({"id": k, "category_id": int(cat), "iscrowd": 0})
        if stuff and (ids == 0).any():
            ids[ids == 0] = len(dets) + 1
            segments.append({"id": len(dets) + 1, "category_id": stuff[0], "iscrowd": 0})
        atomic_write_bytes(pred / "panoptic" / img["file_name"], encode_panoptic_png(ids))
        panoptic.append({"image_id": img["id"], "file_name": img["file_name"],
                         "segments_info": segments})
    (pred / "results.json").write_text(json.dumps(results))
    (pred / "panoptic.json").write_text(json.dumps({"annotations": panoptic}))
    return len(results)


def bare_pycocotools(gt_file: Path, results_file: Path) -> float:
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        coco = COCO(str(gt_file))
        dt = coco.loadRes(str(results_file))
        ev = COCOeval(coco, dt, "segm")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return float(ev.stats[0])


def ours_ap(data: Path, pred: Path) -> float:
    from clutterkit.dataset import Dataset
    from clutterkit.evaluate.quality import APConfig, ap_tables
    from clutterkit.results import read_results

    gt = Dataset(data).load("test")
    results = read_results(pred / "results.json", gt)
    return ap_tables(gt, results, APConfig(iou_types=["segm"]))["segm"]["overall"]["mean_050"]


def ours_pq(data: Path, pred: Path) -> float:
    from clutterkit.dataset import Dataset
    from clutterkit.evaluate.panoptic import panoptic_quality

    return panoptic_quality(Dataset(data), "test", pred)["overall"]["things"]["pq"]


def timed(fn, *args) -> tuple[float, float]:
    start = time.perf_counter()
    value = fn(*args)
    return time.perf_counter() - start, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, help="a dataset with a test split (default: "
                        "generate plant images)")
    parser.add_argument("--num", type=int, default=500)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = args.data
        if data is None:
            data = tmp / "D"
            start = time.perf_counter()
            generate(data, args.num, args.size)
            print(f"generated {args.num} plant images {args.size}x{args.size} in "
                  f"{time.perf_counter() - start:.1f} s")
        pred = tmp / "P"
        n = noisy_predictions(data, pred)
        gt_file = data / "annotations" / "instances_test.json"
        images = len(json.loads(gt_file.read_text())["images"])
        print(f"{images} images, {n} noisy detections")
        bare, ours, pq = [], [], []
        for _ in range(args.repeats):
            t, ap_bare = timed(bare_pycocotools, gt_file, pred / "results.json")
            bare.append(t)
            t, ap_ours = timed(ours_ap, data, pred)
            ours.append(t)
            t, pq_value = timed(ours_pq, data, pred)
            pq.append(t)
        b, o, p = (statistics.median(x) for x in (bare, ours, pq))
        print(f"bare pycocotools COCOeval segm: {b:.3f} s   (AP {ap_bare:.4f})")
        print(f"ours mask AP (Table 1 + PR):    {o:.3f} s   (AP {ap_ours:.4f})")
        print(f"ours PQ over {images} PNGs:       {p:.3f} s   (PQ things {100 * pq_value:.1f})")
        print(f"AP part ratio ours / bare: {o / b:.3f}  (target <= 1.2)")
        print(f"AP + PQ vs bare AP:        {(o + p) / b:.3f}")
        print(f"same AP: {abs(ap_bare - ap_ours) < 1e-12}")


if __name__ == "__main__":
    main()
