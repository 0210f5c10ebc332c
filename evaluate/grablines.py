"""Grab-line accuracy on cucumber data (seed 000 section 3.3, Table 3, Figs. 11–12).

For each GT *priority* cucumber (annotation ``priority`` true; every annotation when the
dataset carries no ``priority`` field) matched to a prediction (best-match mask IoU > 0.5,
:func:`clutterkit.evaluate.quality.match_predictions`), the grab line is computed from the
predicted mask with the seed's method (:func:`clutterkit.grasp.grabline.grab_line_from_mask`)
and compared with a reference line:

* position error ``Δd = sqrt((u_p − u_g)² + (v_p − v_g)²)`` between the grab positions
  (the line midpoints), pixels (Eq. 14);
* angle error ``Δθ = |θ_p − θ_g|`` between the lines' angles to the image u-axis (Eq. 15),
  degrees, taken modulo 180° (a line has no direction) so it lies in [0°, 90°].

Two references are reported: ``annotation`` — the GT grab line stored in the annotation's
``grasp`` field (from the 3-D model) — and ``gt_mask`` — the grab line the same method draws
on the GT mask, which isolates the error the segmentation adds. Table 3 gives mean and std
of both errors; Fig. 11 the position errors in 5 px bins over 0–100 px, Fig. 12 the angle
errors in 2.5° bins over 0–60°; the text quotes the share under 10 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from clutterkit.errors import UserError
from clutterkit.grasp.grabline import GrabLine, grab_line_from_mask
from clutterkit.masks import decode_rle


@dataclass
class GrabLineConfig:
    """Settings of the grab-line accuracy (seed 000 section 3.3.2)."""

    position_bin_px: float = field(default=5.0, metadata={"min": 1e-6})
    """Fig. 11 bin width: 5 px."""
    position_range_px: float = field(default=100.0, metadata={"min": 1e-6})
    """Fig. 11 range: 0–100 px (20 bins)."""
    angle_bin_deg: float = field(default=2.5, metadata={"min": 1e-6})
    """Fig. 12 bin width: 2.5°."""
    angle_range_deg: float = field(default=60.0, metadata={"min": 1e-6, "max": 90.0})
    """Fig. 12 range: 0–60° (24 bins)."""
    good_position_px: float = field(default=10.0, metadata={"min": 0.0})
    """The text's 'position error less than 10 pixels' share."""


@dataclass(frozen=True)
class LinePose:
    """Where a grab line is: ``center`` (u, v) px (the grab position, Eq. 5) and
    ``angle_deg``, the line's direction in :class:`clutterkit.grasp.grabline.GrabLine`'s
    convention (degrees in [0, 180), counter-clockwise from +u on screen)."""

    center: tuple[float, float]
    angle_deg: float


def pose_of_line(line: GrabLine) -> LinePose:
    """The :class:`LinePose` of a grab line drawn on a mask."""
    return LinePose((float(line.center[0]), float(line.center[1])), float(line.angle_deg))


def pose_of_annotation(ann: dict) -> LinePose | None:
    """The :class:`LinePose` of a cucumber annotation's GT ``grasp`` (its ``center`` and
    ``angle_deg``, written by the cucumber generator in the GrabLine convention), or None
    when the annotation has no grab line (``grasp`` null or absent). A ``grasp`` without
    those fields raises :class:`UserError` naming the annotation."""
    grasp = ann.get("grasp")
    if grasp is None:
        return None
    try:
        center, angle = grasp["center"], grasp["angle_deg"]
        return LinePose((float(center[0]), float(center[1])), float(angle))
    except (KeyError, TypeError, IndexError, ValueError):
        raise UserError(f"annotation {ann.get('id')}: 'grasp' is not a cucumber grab line "
                        "(needs 'center' [u, v] and 'angle_deg')") from None


def angle_error_deg(a: float, b: float) -> float:
    """|a − b| for undirected line angles in degrees, folded into [0, 90]."""
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def _stats(values: list[float], bin_width: float, top: float) -> dict:
    arr = np.asarray(values, dtype=np.float64)
    edges = np.arange(0.0, top + bin_width / 2, bin_width)
    counts, _ = np.histogram(np.clip(arr, 0, top), bins=edges) if arr.size else (
        np.zeros(len(edges) - 1, int), None)
    return {"count": int(arr.size),
            "mean": float(arr.mean()) if arr.size else None,
            "std": float(arr.std()) if arr.size else None,
            "median": float(np.median(arr)) if arr.size else None,
            "histogram": {"edges": edges.round(4).tolist(), "counts": counts.tolist()}}


def grab_line_accuracy(manifest: dict, gt: dict, results: list[dict], matches: list[dict],
                       config: GrabLineConfig | None = None) -> dict:
    """Seed 000 Table 3 and Figs. 11–12 for a cucumber dataset split.

    ``manifest``: the dataset's ``dataset.json``; ``gt``: COCO instances of the split;
    ``results``: checked COCO results; ``matches``: per-GT best matches (``match_predictions``).
    Returns ``{"applicable": False, "reason": …}`` for a non-cucumber dataset, else
    ``{"applicable": True, "num_priority",
    "num_matched", "num_without_line", "references": {"annotation"|"gt_mask": {"position_px":
    stats, "angle_deg": stats, "share_position_below_px", "pairs": [...]}}}``.
    """
    config = config or GrabLineConfig()
    if manifest.get("generator") != "cucumbers":
        return {"applicable": False,
                "reason": f"grab lines are scored on cucumber datasets; this one was made by "
                          f"{manifest.get('generator')!r}"}
    anns = {a["id"]: a for a in gt["annotations"]}
    has_priority = any("priority" in a for a in gt["annotations"])
    priority = [m for m in matches
                if (anns[m["ann_id"]].get("priority") if has_priority else True)]
    matched = [m for m in priority if m["iou"] > 0.5 and m["pred_index"] is not None]
    pairs = {"annotation": [], "gt_mask": []}
    without_line = 0
    for m in matched:
        ann = anns[m["ann_id"]]
        pred_line = grab_line_from_mask(decode_rle(results[m["pred_index"]]["segmentation"]))
        if pred_line is None:
            without_line += 1
            continue
        pred = pose_of_line(pred_line)
        gt_line = grab_line_from_mask(decode_rle(ann["segmentation"]))
        references = {"annotation": pose_of_annotation(ann),
                      "gt_mask": None if gt_line is None else pose_of_line(gt_line)}
        for name, ref in references.items():
            if ref is None:
                continue
            (up, vp), tp = pred.center, pred.angle_deg
            (ug, vg), tg = ref.center, ref.angle_deg
            pairs[name].append({"ann_id": m["ann_id"], "image_id": m["image_id"],
                                "position_px": round(math.hypot(up - ug, vp - vg), 6),
                                "angle_deg": round(angle_error_deg(tp, tg), 6)})
    out = {"applicable": True, "num_priority": len(priority), "num_matched": len(matched),
           "num_without_line": without_line, "references": {}}
    for name, rows in pairs.items():
        pos = [r["position_px"] for r in rows]
        ang = [r["angle_deg"] for r in rows]
        out["references"][name] = {
            "position_px": _stats(pos, config.position_bin_px, config.position_range_px),
            "angle_deg": _stats(ang, config.angle_bin_deg, config.angle_range_deg),
            "share_position_below_px": {
                "threshold_px": config.good_position_px,
                "share": float(np.mean(np.asarray(pos) < config.good_position_px))
                if pos else None},
            "pairs": rows}
    return out
