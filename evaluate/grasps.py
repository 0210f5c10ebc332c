"""The grasp rectangle metric (Jiang et al. 2011; the plant seed ``002_5fee67a01e17e683.txt`` §4.2).

Rectangle convention (:mod:`clutterkit.grasp.rects`, which holds the geometry; shared with
:mod:`clutterkit.grasp.cip` and the plant generator's ``grasp["rect"]``): ``[cx, cy, w, h, theta_deg]`` in image pixels, image coordinates (x to
the right, y down). ``w`` is the distance between the two fingertip points (the opening,
across the stem), ``h`` the finger thickness, ``theta_deg`` the angle of the ``w`` axis (the
finger-to-finger direction) from the image x axis, in degrees, measured in image coordinates
(so a positive angle turns x towards +y, clockwise on screen). The ``w`` axis is
``(cos θ, sin θ)``, the ``h`` axis ``(-sin θ, cos θ)``. A two-finger grasp is symmetric, so
``θ`` and ``θ + 180°`` are the same grasp: angle differences are taken modulo 180° and lie
in [0°, 90°].

A predicted rectangle is *correct* at ``(IoU t, angle a)`` when, for ANY ground-truth
rectangle ``g`` of its instance (the annotation's ``grasp["rect"]`` plus its
``grasp_alternatives``), the angle difference is below ``a`` and the Jaccard index
``|R_p ∩ R_g| / |R_p ∪ R_g|`` is above ``t`` (the seed: "less than 30° ... more than 0.5").
The IoU is exact polygon geometry (OpenCV's ``intersectConvexConvex`` on the rotated
corners), not a rasterisation, so it is exact even for the few-pixel rectangles of stems.

The grid of the seed's Table 3 is IoU ∈ {0.25, 0.50, 0.75} × angle ∈ {5, 15, 30, 45}°.
Every scoreable instance (one with at least one ground-truth rectangle) is in the
denominator; an instance with no predicted rectangle (no grasp found, or no prediction
matched to it) counts as a miss. Only one prediction is scored per instance: the one with
the highest ``score`` (the first one when there is no score).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import cv2
import numpy as np

from clutterkit.grasp.rects import rect_corners

IOU_THRESHOLDS: tuple[float, ...] = (0.25, 0.50, 0.75)
"""IoU criteria of the seed's Table 3 (§4.2)."""
ANGLE_THRESHOLDS_DEG: tuple[float, ...] = (5.0, 15.0, 30.0, 45.0)
"""Angle criteria of the seed's Table 3 (§4.2), degrees."""
SEED_TABLE_3: dict[float, dict[float, float]] = {
    0.25: {5.0: 0.68, 15.0: 0.93, 30.0: 0.95, 45.0: 0.95},
    0.50: {5.0: 0.67, 15.0: 0.92, 30.0: 0.94, 45.0: 0.94},
    0.75: {5.0: 0.50, 15.0: 0.66, 30.0: 0.67, 45.0: 0.67},
}
"""The seed's Table 3 (CIP on ~250 Target/Singularized instances of 100 real test images),
as fractions: ``SEED_TABLE_3[iou][angle]``."""


def rect_area(rect: Sequence[float]) -> float:
    """Area ``w·h`` of a rectangle, pixels²."""
    return abs(float(rect[2]) * float(rect[3]))


def rotated_rect_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Exact IoU in [0, 1] of two rotated rectangles ``[cx, cy, w, h, theta_deg]``.

    The intersection is the convex polygon OpenCV's ``intersectConvexConvex`` returns; the
    corners are taken relative to ``a``'s centre before the float32 cast, so far-from-origin
    coordinates keep their precision. Degenerate rectangles (zero area) give 0.
    """
    area_a, area_b = rect_area(a), rect_area(b)
    if area_a <= 0.0 or area_b <= 0.0:
        return 0.0
    origin = np.array([float(a[0]), float(a[1])])
    corners_a = (rect_corners(a) - origin).astype(np.float32)
    corners_b = (rect_corners(b) - origin).astype(np.float32)
    inter, _ = cv2.intersectConvexConvex(corners_a, corners_b)
    inter = max(0.0, float(inter))
    union = area_a + area_b - inter
    return float(min(1.0, inter / union)) if union > 0 else 0.0


def angle_difference_deg(theta_a: float, theta_b: float) -> float:
    """Smallest difference in [0, 90] degrees between two grasp angles, modulo 180°."""
    d = abs(float(theta_a) - float(theta_b)) % 180.0
    return min(d, 180.0 - d)


def ground_truth_rects(instances: dict, category_ids: Iterable[int] | None = None
                       ) -> dict[int, list[list[float]]]:
    """Ground-truth rectangles per annotation id from a COCO instances dict.

    For each annotation (of ``category_ids`` when given) whose ``grasp`` holds a ``rect``,
    the list is ``[grasp["rect"], *annotation["grasp_alternatives"]]``; an annotation with a
    ``grasps`` list instead (``synth ycb --set grasps.enabled=true``: simulated grasps,
    best first) gives that list. Annotations with neither (``grasp`` null or absent, no or
    empty ``grasps``) are left out, so they are not scored.
    """
    keep = None if category_ids is None else {int(c) for c in category_ids}
    rects: dict[int, list[list[float]]] = {}
    for ann in instances.get("annotations", []):
        if keep is not None and int(ann["category_id"]) not in keep:
            continue
        grasp = ann.get("grasp")
        if isinstance(grasp, dict) and grasp.get("rect") is not None:
            options = [list(map(float, grasp["rect"]))]
            options += [list(map(float, r)) for r in ann.get("grasp_alternatives") or [] if r]
        elif ann.get("grasps"):
            options = [list(map(float, r)) for r in ann["grasps"]]
        else:
            continue
        rects[int(ann["id"])] = options
    return rects


def _pick_predictions(predictions: Iterable[dict]) -> dict[int, dict]:
    """The one prediction scored per annotation id: highest ``score``, else the first."""
    chosen: dict[int, dict] = {}
    for pred in predictions:
        ann_id = pred.get("annotation_id")
        if ann_id is None:
            continue
        ann_id = int(ann_id)
        old = chosen.get(ann_id)
        if old is None or float(pred.get("score", 0.0)) > float(old.get("score", 0.0)):
            chosen[ann_id] = pred
    return chosen


def rectangle_metric_grid(predictions: Iterable[dict],
                          ground_truth: dict[int, list[Sequence[float]]],
                          iou_thresholds: Sequence[float] = IOU_THRESHOLDS,
                          angle_thresholds: Sequence[float] = ANGLE_THRESHOLDS_DEG) -> dict:
    """The rectangle metric at every (IoU, angle) criterion.

    ``predictions``: dicts with ``annotation_id`` (the ground-truth annotation it is for;
    None for a prediction matched to none), ``rect`` ``[cx, cy, w, h, theta_deg]`` or None
    (no grasp), optional ``score`` — e.g. the entries of ``grasps.json``.
    ``ground_truth``: annotation id → its ground-truth rectangles (see
    :func:`ground_truth_rects`). Returns a JSON-able dict:

    - ``iou_thresholds``, ``angle_thresholds_deg``: the axes;
    - ``accuracy[i][j]``: fraction of scoreable instances whose prediction is correct at
      ``iou_thresholds[i]`` and ``angle_thresholds[j]`` (None when there are no instances);
    - ``correct[i][j]``: the counts behind it;
    - ``num_instances`` (scoreable ground truth), ``num_predicted`` (instances with a
      predicted rectangle), ``num_no_grasp`` (a prediction with ``rect`` None),
      ``num_unmatched`` (no prediction at all), ``num_extra`` (predictions for annotations
      not in ``ground_truth`` or for none);
    - ``instances``: per scoreable instance ``annotation_id``, ``best_iou`` (max over the
      ground-truth rectangles, 0 without a prediction), ``best_angle_deg`` (the smallest
      angle difference, None without a prediction) and ``status`` (``scored``,
      ``no_grasp``, ``unmatched``).
    """
    predictions = list(predictions)
    chosen = _pick_predictions(predictions)
    num_extra = sum(1 for p in predictions
                    if p.get("annotation_id") is None or int(p["annotation_id"]) not in ground_truth)
    iou_thresholds = [float(t) for t in iou_thresholds]
    angle_thresholds = [float(a) for a in angle_thresholds]
    correct = np.zeros((len(iou_thresholds), len(angle_thresholds)), np.int64)
    instances = []
    counts = {"scored": 0, "no_grasp": 0, "unmatched": 0}
    scoreable = {int(k): v for k, v in ground_truth.items() if v}
    for ann_id in sorted(scoreable):
        pred = chosen.get(ann_id)
        rect = None if pred is None else pred.get("rect")
        status = "unmatched" if pred is None else ("no_grasp" if rect is None else "scored")
        counts[status] += 1
        record = {"annotation_id": ann_id, "status": status, "best_iou": 0.0,
                  "best_angle_deg": None}
        if rect is not None:
            pairs = np.array([(rotated_rect_iou(rect, g), angle_difference_deg(rect[4], g[4]))
                              for g in scoreable[ann_id]], np.float64)
            record["best_iou"] = float(pairs[:, 0].max())
            record["best_angle_deg"] = float(pairs[:, 1].min())
            for i, t in enumerate(iou_thresholds):
                for j, a in enumerate(angle_thresholds):
                    correct[i, j] += bool(np.any((pairs[:, 0] > t) & (pairs[:, 1] < a)))
        instances.append(record)
    n = len(scoreable)
    accuracy = [[(float(c) / n if n else None) for c in row] for row in correct]
    return {
        "iou_thresholds": iou_thresholds,
        "angle_thresholds_deg": angle_thresholds,
        "accuracy": accuracy,
        "correct": correct.tolist(),
        "num_instances": n,
        "num_predicted": counts["scored"],
        "num_no_grasp": counts["no_grasp"],
        "num_unmatched": counts["unmatched"],
        "num_extra": num_extra,
        "instances": instances,
    }


def grid_markdown(grid: dict, reference: dict[float, dict[float, float]] | None = SEED_TABLE_3
                  ) -> str:
    """A markdown table of ``grid["accuracy"]`` in percent, rows IoU, columns angle.

    With ``reference`` (default: the seed's Table 3) each cell reads ``ours (seed)`` where the
    reference has that cell.
    """
    angles = grid["angle_thresholds_deg"]
    lines = ["| IoU | " + " | ".join(f"angle {a:g}°" for a in angles) + " |",
             "|---|" + "---|" * len(angles)]
    for t, row in zip(grid["iou_thresholds"], grid["accuracy"], strict=True):
        cells = []
        for a, value in zip(angles, row, strict=True):
            ours = "n/a" if value is None else f"{100 * value:.0f} %"
            ref = (reference or {}).get(t, {}).get(a)
            cells.append(ours if ref is None else f"{ours} ({100 * ref:.0f} %)")
        lines.append(f"| {t:.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
