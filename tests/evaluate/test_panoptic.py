"""PQ/SQ/RQ to the COCO panoptic definition: hand-computed void and crowd cases, GT = PQ 1."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from clutterkit.dataset import (
    Dataset,
    Instance,
    Sample,
    encode_png,
    ids_to_rgb,
)
from clutterkit.errors import UserError
from clutterkit.evaluate.panoptic import panoptic_quality, pq_average, pq_image

CATS = [{"id": 1, "name": "thing", "supercategory": "x", "isthing": 1},
        {"id": 2, "name": "stuff", "supercategory": "x", "isthing": 0}]


def hand_case():
    """A 10 x 12 image. GT: g1 thing (rows 0-4, cols 0-4), g2 crowd thing (rows 0-4, cols
    5-9), g3 stuff (rows 5-9, cols 0-7), VOID (rows 5-9, cols 8-9), g5 thing (cols 10-11).
    Pred: p1 thing (rows 0-4, cols 0-3), p4 thing (rows 0-4, col 4), p2 thing inside the
    crowd (rows 0-4, cols 6-9), p3 stuff (rows 5-9, cols 0-8: 5 px on VOID), p5 stuff (rows
    5-9, col 9: all VOID); nothing over g5."""
    gt = np.zeros((10, 12), np.int64)
    gt[0:5, 0:5] = 1
    gt[0:5, 5:10] = 2
    gt[5:10, 0:8] = 3
    gt[:, 10:12] = 5
    gt_segments = [{"id": 1, "category_id": 1, "iscrowd": 0, "area": 25},
                   {"id": 2, "category_id": 1, "iscrowd": 1, "area": 25},
                   {"id": 3, "category_id": 2, "iscrowd": 0, "area": 40},
                   {"id": 5, "category_id": 1, "iscrowd": 0, "area": 20}]
    pred = np.zeros((10, 12), np.int64)
    pred[0:5, 0:4] = 11
    pred[0:5, 4] = 14
    pred[0:5, 6:10] = 12
    pred[5:10, 0:9] = 13
    pred[5:10, 9] = 15
    pred_segments = [{"id": 11, "category_id": 1}, {"id": 12, "category_id": 1},
                     {"id": 13, "category_id": 2}, {"id": 14, "category_id": 1},
                     {"id": 15, "category_id": 2}]
    return gt, gt_segments, pred, pred_segments


def test_void_and_crowd_by_hand():
    stats = pq_image(*hand_case())
    # thing: p1-g1 IoU 20 / (20 + 25 - 20) = 0.8 → TP; p4 unmatched, not in void/crowd → FP;
    # p2 lies in the crowd region of its class → ignored; crowd g2 is never FN; g5 → FN.
    assert (stats[1].tp, stats[1].fp, stats[1].fn) == (1, 1, 1)
    assert stats[1].iou == pytest.approx(0.8)
    # stuff: p3-g3 IoU 40 / (45 + 40 - 40 - 5 void px) = 1.0 → TP; p5 is all VOID → ignored.
    assert (stats[2].tp, stats[2].fp, stats[2].fn) == (1, 0, 0)
    assert stats[2].iou == pytest.approx(1.0)
    result = pq_average(stats, CATS)
    thing = result["per_class"][1]
    assert thing["pq"] == pytest.approx(0.8 / (1 + 0.5 + 0.5))
    assert thing["sq"] == pytest.approx(0.8)
    assert thing["rq"] == pytest.approx(1 / 2)
    assert result["things"]["pq"] == pytest.approx(0.4)
    assert result["stuff"]["pq"] == pytest.approx(1.0)
    assert result["all"]["pq"] == pytest.approx((0.4 + 1.0) / 2)
    assert result["all"]["n"] == 2


def test_iou_exactly_half_is_not_a_match():
    gt = np.zeros((2, 4), np.int64)
    gt[:, :2] = 1
    pred = np.zeros((2, 4), np.int64)
    pred[:, 1:3] = 7  # overlap 2, union 6 → IoU 1/3
    stats = pq_image(gt, [{"id": 1, "category_id": 1, "iscrowd": 0, "area": 4}], pred,
                     [{"id": 7, "category_id": 1}])
    assert (stats[1].tp, stats[1].fp, stats[1].fn) == (0, 1, 1)
    gt = np.array([[1, 1, 2, 2]])
    pred = np.full((1, 4), 7)  # overlap 2 with each, union 4 → IoU 0.5, not > 0.5
    stats = pq_image(gt, [{"id": 1, "category_id": 1, "iscrowd": 0, "area": 2},
                          {"id": 2, "category_id": 1, "iscrowd": 0, "area": 2}], pred,
                     [{"id": 7, "category_id": 1}])
    assert (stats[1].tp, stats[1].fp, stats[1].fn) == (0, 1, 2)


def test_class_with_nothing_is_left_out_and_pq_is_not_sq_times_rq():
    stats = pq_image(*hand_case())
    cats = CATS + [{"id": 9, "name": "absent", "supercategory": "x", "isthing": 1}]
    result = pq_average(stats, cats)
    assert result["per_class"][9]["pq"] is None
    assert result["things"]["n"] == 1


def test_png_and_json_mismatch_is_a_user_error():
    gt, gt_segments, pred, pred_segments = hand_case()
    with pytest.raises(UserError, match="segment id 15"):
        pq_image(gt, gt_segments, pred, pred_segments[:-1])
    with pytest.raises(UserError, match="no pixel"):
        pq_image(gt, gt_segments, pred, pred_segments + [{"id": 99, "category_id": 1}])


@pytest.fixture()
def dataset(tmp_path, write_dataset, box_mask):
    """Three 32 x 32 'test' images at ``tmp_path / "D"``, two things each and stuff."""
    samples = [Sample(np.zeros((32, 32, 3), np.uint8),
                      [Instance(1, box_mask(2, 12, 2, 20, (32, 32))),
                       Instance(1, box_mask(15, 30, 5 + i, 25, (32, 32)))],
                      fields={"occlusion": ["normal", "complex", "normal"][i]},
                      stuff_category_id=2) for i in range(3)]
    return Dataset(write_dataset(tmp_path / "D", samples, CATS, config={}))


def copy_gt_as_prediction(dataset, pred_dir, skip=()):
    pan = dataset.load("test", "panoptic")
    (pred_dir / "panoptic").mkdir(parents=True)
    entries = [e for e in pan["annotations"] if e["image_id"] not in skip]
    for e in entries:
        shutil.copy(dataset.root / "panoptic" / e["file_name"], pred_dir / "panoptic")
    (pred_dir / "panoptic.json").write_text(json.dumps({"annotations": entries,
                                                        "categories": pan["categories"]}))
    return entries


def test_gt_equal_prediction_gives_pq_one_per_level(tmp_path, dataset):
    copy_gt_as_prediction(dataset, tmp_path / "P")
    result = panoptic_quality(dataset, "test", tmp_path / "P")
    assert result["overall"]["things"] == {"pq": 1.0, "sq": 1.0, "rq": 1.0, "n": 1}
    assert result["overall"]["stuff"]["pq"] == 1.0
    assert set(result["by_occlusion"]) == {"normal", "complex"}
    assert result["by_occlusion"]["complex"]["per_class"][1]["tp"] == 2
    assert result["by_occlusion"]["normal"]["per_class"][1]["tp"] == 4


def test_missing_prediction_counts_as_empty_and_unknown_image_is_an_error(tmp_path, dataset):
    entries = copy_gt_as_prediction(dataset, tmp_path / "P", skip={2})
    result = panoptic_quality(dataset, "test", tmp_path / "P")
    assert result["images_without_prediction"] == 1
    thing = result["overall"]["per_class"][1]
    assert (thing["tp"], thing["fp"], thing["fn"]) == (4, 0, 2)
    assert thing["rq"] == pytest.approx(4 / (4 + 1))
    entries[0] = dict(entries[0], image_id=77)
    (tmp_path / "P" / "panoptic.json").write_text(json.dumps({"annotations": entries}))
    with pytest.raises(UserError, match="image_id 77"):
        panoptic_quality(dataset, "test", tmp_path / "P")


def test_empty_prediction_png_gives_zero_things(tmp_path, dataset):
    pan = dataset.load("test", "panoptic")
    (tmp_path / "P" / "panoptic").mkdir(parents=True)
    entries = []
    for e in pan["annotations"]:
        (tmp_path / "P" / "panoptic" / e["file_name"]).write_bytes(
            encode_png(ids_to_rgb(np.zeros((32, 32), np.int64))))
        entries.append({"image_id": e["image_id"], "file_name": e["file_name"],
                        "segments_info": []})
    (tmp_path / "P" / "panoptic.json").write_text(json.dumps({"annotations": entries}))
    result = panoptic_quality(dataset, "test", tmp_path / "P")
    assert result["overall"]["things"]["pq"] == 0.0
    assert result["overall"]["per_class"][1]["fn"] == 6
