"""The thesis's object-detection test (``001_3a30fc69cbf3b219.txt`` §4.6, Table 4.4): every GT
instance of the test split is one test; it is *correct* when a detection scoring at least the
confidence (0.8) has its category and mask IoU ≥ 0.5 with it, an *empty prediction* when its
image has no detection at that confidence, else *wrongly predicted*; performance = correct /
instances."""

from __future__ import annotations

import numpy as np


def detection_score(gt: dict, results: list[dict], confidence: float,
                    min_iou: float = 0.5) -> dict:
    """Seed 001 Table 4.4 counts over the GT instances of a COCO instances dict ``gt``.

    ``results``: COCO results with RLE ``segmentation`` and ``score``. Returns
    ``{"instances", "correct", "wrong", "empty", "performance", "confidence"}``
    (performance = correct / instances, None without instances).
    """
    from pycocotools import mask as mask_utils  # start-up: defers pycocotools

    from clutterkit.masks import rle_bytes  # start-up: defers numpy, cv2, pycocotools

    by_image: dict[int, list[dict]] = {}
    for res in results:
        if float(res.get("score", 0.0)) >= confidence:
            by_image.setdefault(int(res["image_id"]), []).append(res)
    counts = {"instances": 0, "correct": 0, "wrong": 0, "empty": 0}
    for ann in gt["annotations"]:
        if ann.get("iscrowd", 0):
            continue
        counts["instances"] += 1
        dets = by_image.get(int(ann["image_id"]), [])
        if not dets:
            counts["empty"] += 1
            continue
        ious = np.asarray(mask_utils.iou([rle_bytes(d["segmentation"]) for d in dets],
                                         [rle_bytes(ann["segmentation"])], [0]),
                          np.float64).reshape(-1)
        hit = any(iou >= min_iou and int(d["category_id"]) == int(ann["category_id"])
                  for d, iou in zip(dets, ious, strict=True))
        counts["correct" if hit else "wrong"] += 1
    n = counts["instances"]
    return {**counts, "performance": counts["correct"] / n if n else None,
            "confidence": confidence, "min_iou": min_iou}


def detection_by_image_field(gt: dict, results: list[dict], confidence: float,
                             key: str = "scenario", min_iou: float = 0.5) -> dict[str, dict]:
    """:func:`detection_score` per value of image field ``key`` of ``gt`` (e.g. the sim
    frames' ``scenario``): ``{value: score}``, values in first-seen order; empty when no
    image has the field. ``performance`` is then the recall at IoU ``min_iou`` and
    ``confidence`` of that group's instances."""
    groups: dict[str, set[int]] = {}
    for image in gt.get("images", []):
        if key in image:
            groups.setdefault(str(image[key]), set()).add(int(image["id"]))
    out = {}
    for value, ids in groups.items():
        part = {**gt, "images": [i for i in gt["images"] if int(i["id"]) in ids],
                "annotations": [a for a in gt["annotations"] if int(a["image_id"]) in ids]}
        out[value] = detection_score(part, [r for r in results if int(r["image_id"]) in ids],
                                     confidence, min_iou)
    return out
