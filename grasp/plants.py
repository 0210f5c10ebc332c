"""CIP stem grasps on plant-cutting masks: the library under ``clutterkit grasp plants`` and the
``cip`` experiment's grasps stage (:func:`grasp_plants`), and its two halves on GT and on
predicted masks.

``G/grasps.json`` is a list, one entry per mask::

    {"image_id": int,
     "annotation_id": int | null,   # the GT annotation: itself on GT masks; for a predicted
                                    # mask the GT it matched by mask IoU (null: none)
     "category_id": int,            # of the mask (GT or predicted)
     "points": [[x1, y1], [x2, y2]] | null,  # fingertip points, image px (x right, y down;
                                    # pixel (i, j) has its centre at (i, j))
     "rect": [cx, cy, w, h, theta_deg] | null,  # w = fingertip distance (across the stem),
                                    # h = finger thickness, theta = angle of the w axis
                                    # from the image x axis in [0, 180), image coordinates
     "ogi": float | null,           # overlapped grasp index of the grasp (seed Eq. 3)
     "reason": str,                 # only when no grasp was found: the step that left none
     # with --pred only:
     "prediction_index": int,       # position in results.json
     "score": float, "mask_iou": float | null}   # confidence; IoU with the matched GT

``G/timing.json`` holds the CIP runtime (``ms_per_image``, ``ms_per_instance`` wall clock,
``cpu_ms_per_image``, counts) and
``G/config.yaml`` the resolved :class:`~clutterkit.grasp.cip_config.CIPConfig`.

``G`` is claimed through :mod:`clutterkit.outdir` (kind ``grasps``) after every input is
read and checked: an ``--out`` that is or holds the dataset or the predictions is refused,
and ``--overwrite`` replaces only a grasps folder holding nothing but those three files.
Predicted masks are read with the one results reader, :func:`clutterkit.results.read_results`
(in the root package: ``grasp`` sits below ``evaluate`` in the stack).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml
from pycocotools import mask as mask_utils

from clutterkit.config import to_dict
from clutterkit.dataset import Dataset
from clutterkit.errors import UserError
from clutterkit.grasp.cip import detect_grasp
from clutterkit.masks import decode_rle, rle_bytes
from clutterkit.outdir import atomic_write_json, atomic_write_text, check_dir, claim_dir
from clutterkit.progress import ProgressBar
from clutterkit.results import read_results

KIND = "grasps"
"""The outdir kind of a ``clutterkit grasp plants`` folder."""
OWNED = ("grasps.json", "timing.json", "config.yaml")
"""What ``clutterkit grasp plants`` writes in its folder."""

GRASP_CATEGORY_NAMES: tuple[str, ...] = ("Target Cutting", "Singularized Cutting")
"""The plant classes grasps are detected for (seed 002 §3.4)."""

def grasp_category_ids(categories: list[dict], where: str) -> set[int]:
    """Ids of the Target and Singularized Cutting categories; UserError if neither exists."""
    ids = {int(c["id"]) for c in categories if c.get("name") in GRASP_CATEGORY_NAMES}
    if not ids:
        names = ", ".join(repr(c.get("name")) for c in categories)
        raise UserError(f"{where}: no category named {' or '.join(GRASP_CATEGORY_NAMES)} "
                        f"(categories: {names}); grasp plants needs a plant dataset "
                        "(clutterkit synth plants)")
    return ids


def _record(image_id: int, annotation_id: int | None, category_id: int, result) -> dict:
    record = {"image_id": int(image_id),
              "annotation_id": None if annotation_id is None else int(annotation_id),
              "category_id": int(category_id), "points": result.points, "rect": result.rect,
              "ogi": result.ogi}
    if result.rect is None:
        record["reason"] = result.reason
    return record


def grasps_on_ground_truth(instances: dict, config, progress: bool = False
                           ) -> tuple[list[dict], dict]:
    """CIP grasps on the GT masks of the grasping classes of a COCO instances dict.

    Returns ``(records, timing)``: the ``grasps.json`` entries (module docstring) in image
    then annotation order, and ``{"images", "instances", "seconds", "cpu_seconds",
    "ms_per_image", "ms_per_instance", "cpu_ms_per_image"}`` (CIP time only, wall clock and
    process CPU; masks decoded beforehand).
    """
    keep = grasp_category_ids(instances.get("categories", []), "dataset categories")
    by_image: dict[int, list[dict]] = {}
    for ann in instances.get("annotations", []):
        if int(ann["category_id"]) in keep:
            by_image.setdefault(int(ann["image_id"]), []).append(ann)
    images = sorted(instances.get("images", []), key=lambda im: im["id"])
    records, seconds, cpu = [], 0.0, 0.0
    for image in _maybe_track(images, progress, "CIP on GT masks"):
        size = max(int(image["width"]), int(image["height"]))
        for ann in sorted(by_image.get(int(image["id"]), []), key=lambda a: a["id"]):
            mask = decode_rle(ann["segmentation"])
            start, cpu_start = time.perf_counter(), time.process_time()
            result = detect_grasp(mask, config, image_size=size)
            seconds += time.perf_counter() - start
            cpu += time.process_time() - cpu_start
            records.append(_record(image["id"], ann["id"], ann["category_id"], result))
    return records, _timing(len(images), len(records), seconds, cpu)


def _match(preds: list[tuple[int, dict]], anns: list[dict], min_iou: float
           ) -> dict[int, tuple[int, float]]:
    """Greedy one-to-one match of predictions (by score) to GT by mask IoU ≥ ``min_iou``.

    Returns prediction index → ``(annotation id, IoU)`` for the matched ones.
    """
    if not preds or not anns:
        return {}

    iou = mask_utils.iou([rle_bytes(p["segmentation"]) for _, p in preds],
                         [rle_bytes(a["segmentation"]) for a in anns], [0] * len(anns))
    iou = np.asarray(iou, np.float64).reshape(len(preds), len(anns))
    taken: set[int] = set()
    matched = {}
    for row in np.argsort([-float(p.get("score", 0.0)) for _, p in preds], kind="stable"):
        order = [j for j in np.argsort(-iou[row], kind="stable") if j not in taken]
        if order and iou[row, order[0]] >= min_iou:
            taken.add(int(order[0]))
            matched[preds[row][0]] = (int(anns[order[0]]["id"]), float(iou[row, order[0]]))
    return matched


def grasps_on_predictions(instances: dict, results: list[dict], config, min_iou: float = 0.5,
                          progress: bool = False) -> tuple[list[dict], dict]:
    """CIP grasps on predicted masks of the grasping classes, matched to GT by mask IoU.

    ``results``: checked COCO results with masks
    (:func:`clutterkit.evaluate.coco.read_results`). Each kept prediction takes the
    best-IoU unmatched GT annotation of a grasping class with IoU ≥ ``min_iou`` (greedy in
    score order); unmatched ones get ``annotation_id`` None. Returns ``(records, timing)``
    as :func:`grasps_on_ground_truth`.
    """
    keep = grasp_category_ids(instances.get("categories", []), "dataset categories")
    gt_by_image: dict[int, list[dict]] = {}
    for ann in instances.get("annotations", []):
        if int(ann["category_id"]) in keep:
            gt_by_image.setdefault(int(ann["image_id"]), []).append(ann)
    pred_by_image: dict[int, list[tuple[int, dict]]] = {}
    for i, res in enumerate(results):
        if int(res["category_id"]) in keep:
            pred_by_image.setdefault(int(res["image_id"]), []).append((i, res))
    images = sorted(instances.get("images", []), key=lambda im: im["id"])
    records, seconds, cpu = [], 0.0, 0.0
    for image in _maybe_track(images, progress, "CIP on predicted masks"):
        preds = pred_by_image.get(int(image["id"]), [])
        matched = _match(preds, gt_by_image.get(int(image["id"]), []), min_iou)
        size = max(int(image["width"]), int(image["height"]))
        for i, res in preds:
            mask = decode_rle(res["segmentation"])
            start, cpu_start = time.perf_counter(), time.process_time()
            result = detect_grasp(mask, config, image_size=size)
            seconds += time.perf_counter() - start
            cpu += time.process_time() - cpu_start
            ann_id, iou = matched.get(i, (None, None))
            record = _record(image["id"], ann_id, res["category_id"], result)
            record.update(prediction_index=i, score=float(res.get("score", 1.0)), mask_iou=iou)
            records.append(record)
    return records, _timing(len(images), len(records), seconds, cpu)


def _timing(images: int, instances: int, seconds: float, cpu_seconds: float) -> dict:
    return {"images": images, "instances": instances, "seconds": seconds,
            "cpu_seconds": cpu_seconds,
            "ms_per_image": 1000.0 * seconds / images if images else None,
            "ms_per_instance": 1000.0 * seconds / instances if instances else None,
            "cpu_ms_per_image": 1000.0 * cpu_seconds / images if images else None}


def _maybe_track(items: list, progress: bool, label: str):
    """Yield ``items`` while a progress bar (:class:`clutterkit.progress.ProgressBar`, off
    unless ``progress``) counts them."""
    with ProgressBar(label, len(items), enabled=progress) as bar:
        for item in items:
            yield item
            bar.advance()


def grasp_plants(data: Path, out: Path, *, split: str = "test", pred: Path | None = None,
                 cip_config, match_iou: float = 0.5, overwrite: bool = False,
                 progress: bool = False) -> dict:
    """CIP grasps on split ``split`` of plant dataset ``data``: its GT masks, or with ``pred``
    the masks of ``pred/results.json``; writes ``out`` (module docstring). ``cip_config``: a
    :class:`~clutterkit.grasp.cip_config.CIPConfig`. Every input is read and checked before
    ``out`` is claimed; the claim is released whatever happens. Returns ``{"records",
    "timing", "instances"}`` (the grasps.json entries, timing.json, the split's GT dict)."""
    inputs = [Path(data)] + ([Path(pred)] if pred is not None else [])
    check_dir(out, KIND, owned=OWNED, overwrite=overwrite, inputs=inputs, legacy="grasps.json")
    instances = Dataset(data).load(split)
    grasp_category_ids(instances.get("categories", []), "dataset categories")
    if pred is None:
        records, timing = grasps_on_ground_truth(instances, cip_config, progress=progress)
    else:
        results = read_results(Path(pred) / "results.json", instances, need_masks=True)
        records, timing = grasps_on_predictions(instances, results, cip_config, match_iou,
                                                progress=progress)
    claim = claim_dir(out, KIND, owned=OWNED, overwrite=overwrite, inputs=inputs,
                      legacy="grasps.json")
    try:
        atomic_write_json(claim.path / "grasps.json", records)
        atomic_write_json(claim.path / "timing.json", timing)
        atomic_write_text(claim.path / "config.yaml",
                          yaml.safe_dump(to_dict(cip_config), sort_keys=False))
    finally:
        claim.release()
    return {"records": records, "timing": timing, "instances": instances}
