"""Numbers of an experiment's targets: the metric expressions of recipes, evaluated.

A target is an arm (its evaluation ``X/eval/<arm>/metrics.json`` and its detection score; a
GR-ConvNet arm: its rectangle metric), a grasps entry (its rectangle-metric grid and CIP
timing, ``X/scores/<name>.json``) or a trials entry (success, binomial interval and target
recall per scenario, ``X/scores/<name>.json``).
:func:`metric_value` evaluates one expression of :mod:`clutterkit.experiment.recipe` on
them; a number the data cannot give (no complex-occlusion test image, no grab lines) is
None, never a made-up 0.

The detection score an arm carries is :func:`clutterkit.evaluate.detection.detection_score`
(the thesis's Table 4.4 test).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from clutterkit.experiment.recipe import parse_metric


@dataclass
class Target:
    """What the metrics of one target are read from (any part may be missing)."""

    evaluation: dict | None = None
    """``metrics.json`` of ``clutterkit evaluate`` (arms)."""
    detection: dict | None = None
    """:func:`clutterkit.evaluate.detection.detection_score` of the arm's predictions."""
    grasps: dict | None = None
    """``{"grid": rectangle_metric_grid, "timing": CIP timing}`` (grasps entries), or
    ``{"rectangle", "grid", "images", "step"}`` (GR-ConvNet arms)."""
    trials: dict | None = None
    """``{"scenarios": {name: {"trials", "successes", "success", "success_low",
    "success_high", "target_recall", ...}}, ...}`` (trials entries)."""
    extra: dict = field(default_factory=dict)


def _dig(tree, *keys):
    """``tree[k1][k2]…`` or None where any level is missing."""
    for key in keys:
        if not isinstance(tree, dict) or key not in tree:
            return None
        tree = tree[key]
    return tree


def _panoptic(ev: dict, name: str, args: list[str]):
    pq = _dig(ev, "panoptic")
    if not pq or not pq.get("applicable", True):
        return None
    level = args[0]
    block = pq.get("overall") if level == "all" else _dig(pq, "by_occlusion", level)
    if block is None:
        return None
    if len(args) == 1:
        return _dig(block, "things", name)
    for entry in (block.get("per_class") or {}).values():
        if entry.get("name") == args[1]:
            return entry.get(name)
    return None


def _grid_cell(grid: dict | None, iou: float, angle: float):
    if not grid:
        return None
    for i, t in enumerate(grid["iou_thresholds"]):
        for j, a in enumerate(grid["angle_thresholds_deg"]):
            if abs(t - iou) < 1e-9 and abs(a - angle) < 1e-9:
                return grid["accuracy"][i][j]
    return None


def _grab(ev: dict, *keys):
    grab = _dig(ev, "grab_lines")
    if not grab or not grab.get("applicable"):
        return None
    return _dig(grab, "references", "annotation", *keys)


def raw_metric(target: Target, name: str, args: list[str]):
    """The value of metric ``name`` with ``args`` on ``target`` (None when not available)."""
    ev = target.evaluation or {}
    quality = _dig(ev, "quality") or {}
    applicable = quality.get("applicable", True)
    if name == "mask_ap":
        return _dig(ev, "ap", "segm", "overall", "ap", f"{float(args[0]):.2f}")
    if name in ("mask_mean_050", "mask_mean_080"):
        return _dig(ev, "ap", "segm", "overall", name[5:])
    if name == "mask_iou_mean":
        return _dig(quality, "iou_matched", "mean") if applicable else None
    if name == "mask_iou_std":
        return _dig(quality, "iou_matched", "std") if applicable else None
    if name == "continuity":
        return _dig(quality, "continuity", "pred_ratio") if applicable else None
    if name == "fps":
        return quality.get("fps")
    if name.startswith("grab_"):
        field_ = {"grab_position_mean": ("position_px", "mean"),
                  "grab_position_std": ("position_px", "std"),
                  "grab_angle_mean": ("angle_deg", "mean"),
                  "grab_angle_std": ("angle_deg", "std"),
                  "grab_below_10px": ("share_position_below_px", "share")}[name]
        return _grab(ev, *field_)
    if name in ("pq", "sq", "rq"):
        return _panoptic(ev, name, args)
    if name == "oos":
        variant, level = args
        occ = _dig(ev, "occlusion") or {}
        block = occ.get("all_images") if level == "all" else _dig(occ, "by_occlusion", level,
                                                                    "all_images")
        return _dig(block, variant)
    if name == "detection":
        return _dig(target.detection, args[0])
    if name == "grasp":
        return _grid_cell(_dig(target.grasps, "grid"), float(args[0]), float(args[1]))
    if name == "grasp_ms_per_image":
        return _dig(target.grasps, "timing", "ms_per_image")
    if name == "rectangle":
        return _dig(target.grasps, "rectangle")
    if name in ("success", "success_low", "success_high", "trials", "target_recall"):
        return _dig(target.trials, "scenarios", args[0], name)
    raise KeyError(name)


def metric_value(target: Target | None, expr: str, where: str = "metric") -> float | None:
    """Evaluate metric expression ``expr`` (``name[:args][*factor]``) on ``target``."""
    name, args, factor = parse_metric(expr, where)
    if target is None:
        return None
    value = raw_metric(target, name, args)
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) * factor
