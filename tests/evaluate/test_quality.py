"""AP tables (vs pycocotools' own COCOeval), per-GT mask IoU, continuity, Boundary IoU."""

from __future__ import annotations

import contextlib
import functools
import io
import json

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from clutterkit.dataset import Dataset, Instance, Sample
from clutterkit.errors import UserError
from clutterkit.evaluate.coco import coco_eval
from clutterkit.evaluate.quality import (
    APConfig,
    QualityConfig,
    ap_tables,
    boundary_iou,
    boundary_width,
    count_components,
    load_timing,
    mask_quality,
)
from clutterkit.masks import encode_rle, mask_bbox

CATS = [{"id": 1, "name": "long", "supercategory": "x", "isthing": 1},
        {"id": 2, "name": "round", "supercategory": "x", "isthing": 1},
        {"id": 3, "name": "never", "supercategory": "x", "isthing": 1}]
SIZE = 64


@pytest.fixture()
def box(box_mask):
    """``box(y0, y1, x0, x1)`` → a bool (SIZE, SIZE) mask of that rectangle."""
    return functools.partial(box_mask, shape=(SIZE, SIZE))


@pytest.fixture()
def make_dataset(write_dataset):
    """``make_dataset(root, scenes)`` → the 'test' split's COCO dict; ``scenes``: per image a
    list of (category_id, visible mask)."""
    def make(root, scenes):
        samples = [Sample(np.zeros((SIZE, SIZE, 3), np.uint8),
                          [Instance(c, m) for c, m in objects]) for objects in scenes]
        return Dataset(write_dataset(root, samples, CATS, config={})).load("test")
    return make


def det(image_id, category_id, mask, score):
    return {"image_id": image_id, "category_id": category_id, "score": score,
            "bbox": mask_bbox(mask), "segmentation": encode_rle(mask)}


def gt_results(gt, score=0.9):
    return [{"image_id": a["image_id"], "category_id": a["category_id"], "score": score,
             "bbox": a["bbox"], "segmentation": a["segmentation"]} for a in gt["annotations"]]


@pytest.fixture()
def gt(tmp_path, make_dataset, box):
    return make_dataset(tmp_path, [
        [(1, box(2, 10, 2, 40)), (2, box(20, 40, 20, 40)), (1, box(45, 52, 5, 60))],
        [(2, box(5, 25, 5, 25)), (2, box(30, 50, 30, 50))],
        [],  # an image with no GT
        [(1, box(10, 14, 0, 64)), (2, box(30, 40, 10, 20))],
    ])


def noisy_results(gt, box):
    """Shifted masks, a duplicate, false positives (one on the empty image), a miss."""
    rng = np.random.default_rng(0)
    out = []
    for ann in gt["annotations"][:-1]:  # the last GT is missed
        x, y, w, h = (int(v) for v in ann["bbox"])
        dx, dy = rng.integers(-3, 4, size=2)
        m = box(max(y + dy, 0), y + dy + h, max(x + dx, 0), x + dx + w)
        out.append(det(ann["image_id"], ann["category_id"], m, float(rng.uniform(0.3, 1))))
    first = gt["annotations"][0]
    x, y, w, h = (int(v) for v in first["bbox"])
    out.append(det(first["image_id"], first["category_id"], box(y, y + h, x + 1, x + w - 1), 0.95))
    out.append(det(3, 1, box(0, 10, 0, 10), 0.99))  # FP on the image with no GT
    out.append(det(2, 1, box(50, 60, 0, 20), 0.4))  # FP of a class absent from image 2
    return out


def pycocotools_stats(gt, results, iou_type, cat_ids=None):
    coco = COCO()
    coco.dataset = json.loads(json.dumps(gt))
    with contextlib.redirect_stdout(io.StringIO()):
        coco.createIndex()
        dt = coco.loadRes(json.loads(json.dumps(results)))
        ev = COCOeval(coco, dt, iou_type)
        if cat_ids is not None:
            ev.params.catIds = cat_ids
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return ev.stats


@pytest.mark.parametrize("iou_type", ["segm", "bbox"])
def test_ap_equals_pycocotools(gt, box, iou_type):
    results = noisy_results(gt, box)
    ours = ap_tables(gt, results, APConfig(iou_types=[iou_type]))[iou_type]
    stats = pycocotools_stats(gt, results, iou_type)
    assert ours["overall"]["mean_050"] == pytest.approx(stats[0], abs=1e-12)
    assert ours["overall"]["ap"]["0.50"] == pytest.approx(stats[1], abs=1e-12)
    assert ours["overall"]["ap"]["0.75"] == pytest.approx(stats[2], abs=1e-12)
    summary = coco_eval(gt, results, iou_type)  # the run ap_tables formats
    for k, key in enumerate(("mAP", "AP50", "AP75", "AP_small")):
        assert summary[key] == pytest.approx(stats[k], abs=1e-12)
    assert stats[4] == stats[5] == -1  # every GT is small: COCOeval has no medium/large
    assert summary["AP_medium"] is None and summary["AP_large"] is None
    assert summary["AR"] == pytest.approx(stats[8], abs=1e-12)  # AR@100, area all
    assert summary["mAP"] == pytest.approx(0.3662, abs=1e-4)  # the noise costs AP
    for cat in (1, 2):
        per_class = pycocotools_stats(gt, results, iou_type, cat_ids=[cat])
        assert ours["per_class"][cat]["mean_050"] == pytest.approx(per_class[0], abs=1e-12)
    assert ours["per_class"][3]["mean_050"] is None  # no GT in that class
    means = [ours["overall"]["ap"][f"{t:.2f}"] for t in (0.8, 0.85, 0.9, 0.95)]
    assert ours["overall"]["mean_080"] == pytest.approx(np.mean(means))


def test_gt_equal_predictions_give_ap_one(gt):
    ap = ap_tables(gt, gt_results(gt))
    for iou_type in ("segm", "bbox"):
        assert set(ap[iou_type]["overall"]["ap"].values()) == {1.0}
        assert ap[iou_type]["overall"]["mean_080"] == 1.0
        assert ap[iou_type]["pr_curves"]["precision"]["0.95"][-1] == 1.0


def test_empty_predictions_give_ap_zero(gt):
    ap = ap_tables(gt, [])
    assert ap["segm"]["overall"]["mean_050"] == 0.0
    assert ap["segm"]["per_class"][1]["ap"]["0.50"] == 0.0
    assert ap["segm"]["per_class"][3]["mean_050"] is None
    quality = mask_quality(gt, [])
    assert quality["num_matched"] == 0
    assert quality["iou_all"]["mean"] == 0.0
    assert quality["iou_matched"]["mean"] is None
    assert quality["continuity"]["pred_ratio"] is None


def test_shifted_square_iou_and_boundary_iou_by_hand(tmp_path, make_dataset, box):
    square = box(10, 30, 10, 30)  # 20 x 20
    gt = make_dataset(tmp_path, [[(2, square)]])
    shifted = box(10, 30, 15, 35)  # 5 px to the right
    quality = mask_quality(gt, [det(1, 2, shifted, 0.9)])
    # IoU: overlap 15 x 20 = 300, union 25 x 20 = 500.
    assert quality["per_gt"][0]["iou"] == pytest.approx(300 / 500)
    # Boundary band d = round(0.02 * sqrt(64² + 64²)) = 2 px: each ring holds 20² - 16² = 144
    # pixels; the rings share the top and bottom 2 rows over columns 15..29 = 4 x 15 = 60.
    assert boundary_width(SIZE, SIZE) == 2
    assert quality["boundary_iou_matched"]["mean"] == pytest.approx(60 / (144 + 144 - 60))
    assert boundary_iou(square, square, 2) == 1.0


def test_continuity_ratio_and_gt_ratio(tmp_path, make_dataset, box):
    a, b = box(5, 25, 5, 25), box(35, 55, 35, 55)
    gt = make_dataset(tmp_path, [[(1, a), (2, b)]])
    split = a.copy()
    split[:, 15] = False  # one column removed: two 8-connected parts
    quality = mask_quality(gt, [det(1, 1, split, 0.9), det(1, 2, b, 0.8)])
    assert count_components(split) == 2
    assert quality["per_gt"][0]["iou"] == pytest.approx((400 - 20) / 400)
    assert quality["continuity"]["pred_ratio"] == 0.5
    assert quality["continuity"]["gt_ratio"] == 1.0
    assert quality["iou_matched"]["mean"] == pytest.approx((0.95 + 1.0) / 2)
    assert quality["iou_matched"]["std"] == pytest.approx(0.025)
    # a diagonal touch is one 8-connected component but two 4-connected ones
    diagonal = np.zeros((4, 4), bool)
    diagonal[0, 0] = diagonal[1, 1] = True
    assert count_components(diagonal, 8) == 1 and count_components(diagonal, 4) == 2


def test_score_threshold_and_wrong_class_do_not_match(tmp_path, make_dataset, box):
    a = box(5, 25, 5, 25)
    gt = make_dataset(tmp_path, [[(1, a)]])
    quality = mask_quality(gt, [det(1, 1, a, 0.2), det(1, 2, a, 0.9)],
                           QualityConfig(score_threshold=0.5))
    assert quality["per_gt"][0]["iou"] == 0.0
    assert quality["num_matched"] == 0


def test_timing_file_values_are_checked(tmp_path):
    path = tmp_path / "timing.json"
    assert load_timing(tmp_path / "absent.json") is None
    path.write_text(json.dumps({"mean_ms": 80.0}))
    assert load_timing(path)["fps"] == 12.5
    for bad, shown in (({"mean_ms": "x"}, "'x'"), ({"fps": -1}, "-1"), ({"p90_ms": True}, "True")):
        path.write_text(json.dumps(bad))
        with pytest.raises(UserError, match=f"is {shown}; expected a finite number >= 0"):
            load_timing(path)
