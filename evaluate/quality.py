"""Mask AP tables, per-GT mask quality, Boundary IoU and speed (seed 000, Tables 1–2, Fig. 8).

Seed ``000_ab76e0d81fdef510.txt`` section 3.1 measures "mask AP and mask quality":

* **Table 1 / Fig. 7b** — mask AP at each IoU threshold 0.50:0.05:0.95, ``Mean@0.50`` (the
  mean over 0.50–0.95, COCO's AP) and ``Mean@0.80`` (the mean over 0.80–0.95), formatted
  from the precision array :func:`clutterkit.evaluate.coco.coco_eval` returns (shape
  [T, R, K, A, M]; area range "all", the last maxDets), per class and overall, for masks
  and boxes, plus the precision–recall curves. A class with no GT is -1 in pycocotools and
  is left out of the means (``None`` here); no detections at all give COCOeval's AP 0.
* **Table 2 / Fig. 8** — per GT instance the best-match mask IoU (Eq. 12; the highest IoU with
  a same-class prediction scoring at least ``score_threshold``, 0 when there is none), its
  mean, standard deviation, box plot and histogram; the ratio of continuity (Eq. 13: share of
  matched predicted masks with exactly one 8-connected component), beside the GT masks' own
  ratio (a synthetic visible mask can be split by an occluder); FPS from ``P/timing.json``.
* **Boundary IoU** (Cheng et al., CVPR 2021; beyond the seed): the IoU of the two masks'
  inner boundary bands of width ``d = max(1, round(0.02 · image diagonal))`` px, computed as
  ``mask − erode(mask, 3×3, d iterations)`` after a 1-px zero pad, as boundary-iou-api does.

Masks are COCO compressed RLE (``counts`` str); boxes are ``[x, y, w, h]`` pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from pycocotools import mask as mask_utils

from clutterkit.dataset import read_json
from clutterkit.errors import UserError
from clutterkit.evaluate.coco import coco_eval, mean_valid
from clutterkit.masks import decode_rle, rle_bytes


@dataclass
class QualityConfig:
    """Settings of the mask-quality metrics (seed 000 section 3.1.3–3.1.4)."""

    score_threshold: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Predictions scoring below this are not candidates for the per-GT best match (the seed
    scores the masks its networks output, i.e. after the usual 0.5 confidence cut)."""
    match_iou: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """A GT counts as matched when its best-match IoU exceeds this (as PQ's IoU > 0.5, which
    makes the match unique because GT visible masks do not overlap)."""
    connectivity: int = field(default=8, metadata={"choices": (4, 8)})
    """Pixel connectivity of the continuity test (seed 000 Eq. 13: connected domains; 8)."""
    min_component_px: int = field(default=1, metadata={"min": 1})
    """Components smaller than this many pixels are not counted (1 = every pixel counts)."""
    boundary_dilation_ratio: float = field(default=0.02, metadata={"min": 0.0, "max": 1.0})
    """Boundary band width as a fraction of the image diagonal (Cheng et al. 2021: 0.02)."""
    histogram_bins: int = field(default=20, metadata={"min": 1, "max": 1000})
    """Bins of the IoU histogram over [0, 1] (Fig. 8)."""


@dataclass
class APConfig:
    """Settings of the COCO AP tables (seed 000 Table 1)."""

    max_detections: int = field(default=100, metadata={"min": 1})
    """Detections per image kept by COCOeval (pycocotools' default 100; raise it for bins
    with more than 100 objects — the AP is then read from the precision array directly)."""
    iou_types: list[str] = field(default_factory=lambda: ["segm", "bbox"])
    """Which COCOeval iouTypes to run: ``segm`` (mask AP) and/or ``bbox`` (box AP)."""


# ----------------------------------------------------------------------------- AP (Table 1)


def ap_table_from_precision(precision: np.ndarray, cat_ids: list[int],
                            iou_thresholds: np.ndarray) -> dict:
    """The seed 000 Table 1 rows from a COCOeval precision array.

    ``precision``: float [T, R, K, A, M] (``CocoMetrics.precision``; -1 = no GT); area index
    0 ("all") and the last maxDets are used. Returns ``{"overall": row, "per_class":
    {cat_id: row}}`` with ``row = {"ap": {"0.50": AP, …, "0.95": AP}, "mean_050":
    AP[.50:.95], "mean_080": AP[.80:.95]}``; a value is None when no class in it has GT.
    """
    p = precision[:, :, :, 0, -1]  # [T, R, K]
    hi = np.isclose(iou_thresholds, 0.8) | (iou_thresholds > 0.8)

    def row(block: np.ndarray) -> dict:
        return {"ap": {f"{t:.2f}": mean_valid(block[i]) for i, t in enumerate(iou_thresholds)},
                "mean_050": mean_valid(block), "mean_080": mean_valid(block[hi])}

    return {"overall": row(p),
            "per_class": {int(c): row(p[:, :, [k]]) for k, c in enumerate(cat_ids)}}


def pr_curves(precision: np.ndarray, recall_thresholds: np.ndarray,
              iou_thresholds: np.ndarray) -> dict:
    """Class-averaged precision–recall curves per IoU threshold (area "all", last maxDets).

    Returns ``{"recall": [101 floats], "precision": {"0.50": [101 floats], …}}``; precision
    is averaged over the classes with GT (None where no class has GT).
    """
    p = precision[:, :, :, 0, -1]
    curves = {}
    for i, t in enumerate(iou_thresholds):
        block = p[i]  # [R, K]
        valid = block[:, (block > -1).all(axis=0)]
        curves[f"{t:.2f}"] = valid.mean(axis=1).round(6).tolist() if valid.size else None
    return {"recall": [round(float(r), 4) for r in recall_thresholds], "precision": curves}


def ap_tables(gt: dict, results: list[dict], config: APConfig | None = None) -> dict:
    """Mask and box AP in the seed 000 Table 1 layout, per class and overall, with PR curves.

    ``gt``: a COCO instances dict (the dataset split; not modified); ``results``: checked COCO
    results (:func:`clutterkit.evaluate.coco.read_results`). Formats the precision array
    of :func:`clutterkit.evaluate.coco.coco_eval` (the one COCOeval run per iouType).
    Returns ``{iou_type: {"overall", "per_class", "pr_curves", "ar", "num_detections",
    "max_detections"}}`` for each requested iouType; ``segm`` is ``{"skipped": reason}``
    when some results carry no segmentation.
    """
    config = config or APConfig()
    out: dict = {}
    for iou_type in config.iou_types:
        if iou_type not in ("segm", "bbox"):
            raise UserError(f"ap.iou_types: {iou_type!r} is not one of 'segm', 'bbox'")
        if iou_type == "segm" and any("segmentation" not in r for r in results):
            out[iou_type] = {"skipped": "the results carry no 'segmentation' for some entries"}
            continue
        m = coco_eval(gt, results, iou_type, max_dets=config.max_detections)
        table = ap_table_from_precision(m.precision, m.cat_ids, m.iou_thresholds)
        out[iou_type] = {**table, "ar": m["AR"],
                         "pr_curves": pr_curves(m.precision, m.recall_thresholds,
                                                m.iou_thresholds),
                         "num_detections": m["num_results"],
                         "max_detections": config.max_detections}
    return out


# ----------------------------------------------------------------------------- mask quality


def mask_iou_matrix(pred_rles: list[dict], gt_rles: list[dict]) -> np.ndarray:
    """IoU (P, G) float64 between predicted and GT compressed RLEs of one image (Eq. 12)."""
    if not pred_rles or not gt_rles:
        return np.zeros((len(pred_rles), len(gt_rles)))
    ious = mask_utils.iou([rle_bytes(r) for r in pred_rles], [rle_bytes(r) for r in gt_rles],
                          [0] * len(gt_rles))
    return np.asarray(ious, dtype=np.float64).reshape(len(pred_rles), len(gt_rles))


def count_components(mask: np.ndarray, connectivity: int = 8, min_px: int = 1) -> int:
    """Connected components (N_d of seed 000 Eq. 13) of a bool (H, W) mask with ≥ ``min_px`` px."""
    if not mask.any():
        return 0
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8),
                                                      connectivity=connectivity)
    return int((stats[1:, cv2.CC_STAT_AREA] >= min_px).sum())


def boundary_width(height: int, width: int, dilation_ratio: float = 0.02) -> int:
    """Boundary band width d (px) = max(1, round(ratio · diagonal)) (Cheng et al. 2021)."""
    return max(1, int(round(dilation_ratio * math.hypot(height, width))))


def mask_boundary(mask: np.ndarray, d: int) -> np.ndarray:
    """Inner boundary band of a bool (H, W) mask: ``mask − erode(mask, 3×3, d)`` after a 1-px
    zero pad, so pixels at the image border are boundary (boundary-iou-api's rule)."""
    padded = cv2.copyMakeBorder(mask.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    eroded = cv2.erode(padded, np.ones((3, 3), np.uint8), iterations=d)[1:-1, 1:-1]
    return mask.astype(bool) & ~eroded.astype(bool)


def boundary_iou(gt: np.ndarray, pred: np.ndarray, d: int) -> float:
    """Boundary IoU of two bool (H, W) masks with band width ``d`` px (1.0 when both empty).

    Works on the crop of both masks' union box grown by 1 px, which gives the same bands as
    the full frame (erosion is local and the crop edge is either background or image border).
    """
    union = gt | pred
    if not union.any():
        return 1.0
    ys = np.flatnonzero(union.any(axis=1))
    xs = np.flatnonzero(union.any(axis=0))
    y0, y1 = max(ys[0] - 1, 0), min(ys[-1] + 2, gt.shape[0])
    x0, x1 = max(xs[0] - 1, 0), min(xs[-1] + 2, gt.shape[1])
    g = mask_boundary(gt[y0:y1, x0:x1], d)
    p = mask_boundary(pred[y0:y1, x0:x1], d)
    denom = int((g | p).sum())
    return float((g & p).sum()) / denom if denom else 1.0


def _summary(values: list[float]) -> dict:
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        return {"count": 0, "mean": None, "std": None, "median": None, "q25": None, "q75": None}
    return {"count": int(arr.size), "mean": float(arr.mean()), "std": float(arr.std()),
            "median": float(np.median(arr)), "q25": float(np.quantile(arr, 0.25)),
            "q75": float(np.quantile(arr, 0.75))}


def match_predictions(gt: dict, results: list[dict], config: QualityConfig) -> list[dict]:
    """Per non-crowd GT annotation, its best same-class prediction.

    Returns one record per GT: ``{"ann_id", "image_id", "category_id", "iou", "pred_index"}``
    where ``pred_index`` indexes ``results`` (None when no candidate) and ``iou`` is the best
    mask IoU (0.0 when no candidate). Candidates score ≥ ``config.score_threshold`` and
    carry a segmentation.
    """
    preds: dict[tuple[int, int], list[int]] = {}
    for k, det in enumerate(results):
        if det.get("score", 0.0) >= config.score_threshold and "segmentation" in det:
            preds.setdefault((det["image_id"], det["category_id"]), []).append(k)
    gts: dict[tuple[int, int], list[dict]] = {}
    for ann in gt["annotations"]:
        if not ann.get("iscrowd", 0):
            gts.setdefault((ann["image_id"], ann["category_id"]), []).append(ann)
    matches = []
    for key, anns in gts.items():
        cand = preds.get(key, [])
        ious = mask_iou_matrix([results[k]["segmentation"] for k in cand],
                               [a["segmentation"] for a in anns])
        for j, ann in enumerate(anns):
            if cand:
                best = int(np.argmax(ious[:, j]))
                iou, index = float(ious[best, j]), cand[best]
            else:
                iou, index = 0.0, None
            matches.append({"ann_id": ann["id"], "image_id": ann["image_id"],
                            "category_id": ann["category_id"], "iou": iou, "pred_index": index})
    matches.sort(key=lambda m: m["ann_id"])
    return matches


def mask_quality(gt: dict, results: list[dict], config: QualityConfig | None = None,
                 timing: dict | None = None) -> dict:
    """Seed 000 Table 2 (+ Boundary IoU) from GT instances and checked COCO results.

    Returns ``{"iou_all": summary over every GT (unmatched = 0), "iou_matched": summary over
    matched GT (IoU > match_iou), "boundary_iou_matched": summary, "continuity": {"pred_ratio",
    "gt_ratio", …}, "per_class": {cat_id: {…}}, "fps": …, "per_gt": [records]}``. Summaries
    hold count, mean, std (population, ddof 0), median, q25, q75; ``per_gt`` keeps every
    GT's record (ann_id, image_id, category_id, iou, pred_index, matched, components,
    boundary_iou) for the figures and the grab-line scoring.
    """
    config = config or QualityConfig()
    matches = match_predictions(gt, results, config)
    images = {img["id"]: img for img in gt["images"]}
    anns = {a["id"]: a for a in gt["annotations"]}
    per_gt = []
    for m in matches:
        ann = anns[m["ann_id"]]
        gt_mask = decode_rle(ann["segmentation"])
        record = {**m, "gt_components": count_components(gt_mask, config.connectivity,
                                                         config.min_component_px),
                  "matched": m["iou"] > config.match_iou}
        if record["matched"]:
            pred_mask = decode_rle(results[m["pred_index"]]["segmentation"])
            img = images[m["image_id"]]
            d = boundary_width(img["height"], img["width"], config.boundary_dilation_ratio)
            record["boundary_iou"] = boundary_iou(gt_mask, pred_mask, d)
            record["pred_components"] = count_components(pred_mask, config.connectivity,
                                                         config.min_component_px)
        per_gt.append(record)

    def block(records: list[dict]) -> dict:
        matched = [r for r in records if r["matched"]]
        pred_cont = [r["pred_components"] == 1 for r in matched]
        gt_cont = [r["gt_components"] == 1 for r in records]
        same = [r["pred_components"] == r["gt_components"] for r in matched]
        return {
            "num_gt": len(records), "num_matched": len(matched),
            "iou_all": _summary([r["iou"] for r in records]),
            "iou_matched": _summary([r["iou"] for r in matched]),
            "boundary_iou_matched": _summary([r["boundary_iou"] for r in matched]),
            "continuity": {
                "pred_ratio": float(np.mean(pred_cont)) if pred_cont else None,
                "gt_ratio": float(np.mean(gt_cont)) if gt_cont else None,
                "pred_matches_gt_components": float(np.mean(same)) if same else None,
                "connectivity": config.connectivity,
            },
        }

    out = block(per_gt)
    out["per_class"] = {int(c["id"]): block([r for r in per_gt if r["category_id"] == c["id"]])
                        for c in gt["categories"]}
    counts, edges = np.histogram([r["iou"] for r in per_gt], bins=config.histogram_bins,
                                 range=(0.0, 1.0))
    out["iou_histogram"] = {"edges": edges.round(4).tolist(), "counts": counts.tolist()}
    out["fps"] = None if timing is None else timing.get("fps")
    out["timing"] = timing
    out["settings"] = {"score_threshold": config.score_threshold, "match_iou": config.match_iou,
                       "min_component_px": config.min_component_px,
                       "boundary_dilation_ratio": config.boundary_dilation_ratio}
    out["per_gt"] = [{k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()}
                     for r in per_gt]
    return out


def load_timing(path: Path) -> dict | None:
    """``P/timing.json`` as a dict (images, mean_ms, p50_ms, p90_ms, fps, device, input_size),
    or None when the file is absent; :class:`UserError` when it is malformed."""
    path = Path(path)
    if not path.is_file():
        return None
    timing = read_json(path)
    if not isinstance(timing, dict):
        raise UserError(f"{path}: expected a JSON object with 'fps', 'mean_ms', …")
    for key in ("fps", "mean_ms", "p50_ms", "p90_ms", "ms_per_image"):
        value = timing.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not math.isfinite(value) or value < 0):
            raise UserError(f"{path}: {key!r} is {value!r}; expected a finite number >= 0")
    if timing.get("fps") is None and timing.get("mean_ms"):
        timing["fps"] = 1000.0 / float(timing["mean_ms"])
    return timing
