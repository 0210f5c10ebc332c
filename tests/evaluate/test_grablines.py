"""Grab-line accuracy (seed 000 Table 3, Figs. 11–12) with the real grab-line method of
clutterkit.grasp.grabline: zero error for GT masks, known shifts and turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clutterkit.errors import UserError
from clutterkit.evaluate.grablines import (
    GrabLineConfig,
    LinePose,
    angle_error_deg,
    grab_line_accuracy,
    pose_of_annotation,
)
from clutterkit.evaluate.quality import QualityConfig, match_predictions
from clutterkit.grasp.grabline import grab_line_from_mask
from clutterkit.masks import encode_rle, mask_bbox

SIZE = 96


def bar(cx, cy, length, width, angle_deg):
    """A filled rotated bar (a straight 'cucumber') as a bool mask."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    t = math.radians(angle_deg)
    along = (xx - cx) * math.cos(t) + (yy - cy) * math.sin(t)
    across = -(xx - cx) * math.sin(t) + (yy - cy) * math.cos(t)
    return (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)


def dataset(masks, priority, with_grasp=True):
    anns, images = [], [{"id": 1, "file_name": "000000.png", "height": SIZE, "width": SIZE}]
    for k, (mask, prio) in enumerate(zip(masks, priority, strict=True), 1):
        ann = {"id": k, "image_id": 1, "category_id": 1, "segmentation": encode_rle(mask),
               "area": int(mask.sum()), "bbox": mask_bbox(mask), "iscrowd": 0, "priority": prio}
        if with_grasp:
            ann["grasp"] = grab_line_from_mask(mask).to_dict()
        anns.append(ann)
    return {"images": images, "annotations": anns,
            "categories": [{"id": 1, "name": "cucumber", "supercategory": "x", "isthing": 1}]}


def score(gt, pred_masks):
    results = [{"image_id": 1, "category_id": 1, "score": 0.9, "segmentation": encode_rle(m),
                "bbox": mask_bbox(m)} for m in pred_masks]
    matches = match_predictions(gt, results, QualityConfig())
    return grab_line_accuracy({"generator": "cucumbers"}, gt, results, matches, GrabLineConfig())


def test_gt_equal_masks_give_zero_error():
    masks = [bar(30, 30, 50, 10, 20), bar(60, 70, 40, 8, -50)]
    out = score(dataset(masks, [True, True]), masks)
    assert out["applicable"] and out["num_matched"] == 2
    for ref in ("annotation", "gt_mask"):
        r = out["references"][ref]
        assert r["position_px"]["mean"] == pytest.approx(0.0, abs=1e-9)
        assert r["angle_deg"]["mean"] == pytest.approx(0.0, abs=1e-6)
        assert r["share_position_below_px"]["share"] == 1.0


def test_known_shift_and_rotation():
    gt_mask = bar(40, 40, 60, 30, 0)
    shifted = np.roll(np.roll(gt_mask, 3, axis=1), 4, axis=0)  # (+3, +4) px → 5 px
    out = score(dataset([gt_mask], [True]), [shifted])
    r = out["references"]["annotation"]
    assert r["position_px"]["mean"] == pytest.approx(5.0)
    assert r["angle_deg"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert r["share_position_below_px"]["share"] == 1.0
    assert r["position_px"]["histogram"]["counts"][1] == 1  # the 5–10 px bin
    assert len(r["position_px"]["histogram"]["counts"]) == 20
    assert len(r["angle_deg"]["histogram"]["counts"]) == 24
    rotated = bar(40, 40, 60, 30, 10)  # same centre, 10° turned
    out = score(dataset([gt_mask], [True]), [rotated])
    r = out["references"]["annotation"]
    assert r["angle_deg"]["mean"] == pytest.approx(10.0, abs=0.5)
    assert r["position_px"]["mean"] == pytest.approx(0.0, abs=0.1)


def test_only_priority_cucumbers_are_scored():
    masks = [bar(30, 30, 50, 10, 20), bar(60, 70, 40, 8, -50)]
    out = score(dataset(masks, [True, False]), masks)
    assert out["num_priority"] == 1
    assert out["references"]["annotation"]["position_px"]["count"] == 1


def test_not_applicable_cases():
    gt = dataset([bar(30, 30, 50, 10, 0)], [True])
    out = grab_line_accuracy({"generator": "plants"}, gt, [], [], None)
    assert out == {"applicable": False, "reason": "grab lines are scored on cucumber datasets; "
                   "this one was made by 'plants'"}


def test_annotation_lines_and_angle_folding():
    assert pose_of_annotation({"id": 3, "grasp": {"center": [5, 6], "angle_deg": 45}}) == \
        LinePose((5.0, 6.0), 45.0)
    assert pose_of_annotation({"id": 3, "grasp": None}) is None
    assert pose_of_annotation({"id": 3}) is None
    with pytest.raises(UserError, match="annotation 3: 'grasp' is not a cucumber grab line"):
        pose_of_annotation({"id": 3, "grasp": {"width_px": 3}})
    assert angle_error_deg(179.0, 1.0) == pytest.approx(2.0)
    assert angle_error_deg(-90.0, 90.0) == pytest.approx(0.0)
    assert angle_error_deg(10.0, 100.0) == pytest.approx(90.0)


def test_gt_mask_reference_without_annotation_lines():
    masks = [bar(40, 40, 60, 12, 30)]
    gt = dataset(masks, [True], with_grasp=False)
    results = [{"image_id": 1, "category_id": 1, "score": 0.9, "segmentation": encode_rle(m),
                "bbox": mask_bbox(m)} for m in masks]
    out = grab_line_accuracy({"generator": "cucumbers"}, gt, results,
                             match_predictions(gt, results, QualityConfig()))
    r = out["references"]["gt_mask"]
    assert r["position_px"]["count"] == 1
    assert r["position_px"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert r["angle_deg"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert out["references"]["annotation"]["position_px"]["count"] == 0
