"""evaluate/coco.py: AP 1.0 for predictions equal to the GT, 0 for none, per-IoU values, the
precision array, and the one results reader's checks (NaN, garbage RLE, ids, boxes)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from clutterkit.errors import UserError
from clutterkit.evaluate.coco import IOU_THRESHOLDS, coco_eval, format_ap_table
from clutterkit.masks import encode_rle, mask_bbox
from clutterkit.results import check_results, read_results


def _gt_dict() -> dict:
    """Two 48x48 images; three rectangles of two categories (ids from 1)."""
    images, anns = [], []
    shapes = {1: [(1, (4, 4, 20, 30)), (2, (26, 10, 44, 40))], 2: [(1, (8, 8, 40, 24))]}
    next_id = 1
    for image_id, rects in shapes.items():
        images.append({"id": image_id, "file_name": f"{image_id}.png", "height": 48, "width": 48})
        for cat, (x0, y0, x1, y1) in rects:
            mask = np.zeros((48, 48), bool)
            mask[y0:y1, x0:x1] = True
            anns.append({"id": next_id, "image_id": image_id, "category_id": cat,
                         "segmentation": encode_rle(mask), "area": int(mask.sum()),
                         "bbox": mask_bbox(mask), "iscrowd": 0})
            next_id += 1
    cats = [{"id": 1, "name": "a", "supercategory": "x"}, {"id": 2, "name": "b", "supercategory": "x"}]
    return {"info": {}, "licenses": [], "images": images, "annotations": anns, "categories": cats}


def _perfect(gt: dict) -> list[dict]:
    return [{"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.9,
             "bbox": a["bbox"], "segmentation": a["segmentation"]} for a in gt["annotations"]]


@pytest.mark.parametrize("iou_type", ["segm", "bbox"])
def test_ground_truth_as_predictions_scores_one(iou_type):
    gt = _gt_dict()
    m = coco_eval(gt, _perfect(gt), iou_type)
    assert m["mAP"] == pytest.approx(1.0)
    assert list(m["AP_by_iou"]) == [f"{t:.2f}" for t in IOU_THRESHOLDS]
    assert all(v == pytest.approx(1.0) for v in m["AP_by_iou"].values())
    assert [c["AP"] for c in m["per_class"]] == [pytest.approx(1.0)] * 2
    assert m["num_gt"] == 3 and m["num_results"] == 3
    assert "annotations" in gt and "area" not in _perfect(gt)[0]  # caller's data untouched


def test_no_predictions_scores_zero_without_error():
    m = coco_eval(_gt_dict(), [], "segm")
    assert m["mAP"] == 0.0 and m["AP50"] == 0.0
    assert all(v == 0.0 for v in m["AP_by_iou"].values())
    assert [c["AP"] for c in m["per_class"]] == [0.0, 0.0]
    assert "0.0000" in format_ap_table(m)


def test_empty_results_give_cocoevals_zero_per_area_range():
    """The GT rectangles are 416, 540 and 512 px: small only (area < 32²). COCOeval scores
    medium and large as -1 (no GT) and small as 0.0; so do we."""
    m = coco_eval(_gt_dict(), [], "segm")
    assert m["AP_small"] == 0.0
    assert m["AP_medium"] is None and m["AP_large"] is None
    assert m["AR"] == 0.0
    gt = _gt_dict()
    big = np.zeros((48, 48), bool)
    big[0:40, 0:40] = True  # 1600 px: medium
    gt["annotations"].append({"id": 9, "image_id": 2, "category_id": 2, "iscrowd": 0,
                              "segmentation": encode_rle(big), "area": 1600,
                              "bbox": mask_bbox(big)})
    both = coco_eval(gt, [], "bbox")
    assert both["AP_small"] == 0.0 and both["AP_medium"] == 0.0 and both["AP_large"] is None


def test_precision_array_comes_with_the_summary():
    gt = _gt_dict()
    m = coco_eval(gt, _perfect(gt), "segm")
    assert m.precision.shape == (10, 101, 2, 4, 3)
    assert m.recall.shape == (10, 2, 4, 3)
    assert m.cat_ids == [1, 2]
    assert m.iou_thresholds.tolist() == pytest.approx(list(IOU_THRESHOLDS))
    assert len(m.recall_thresholds) == 101
    assert float(m.precision[:, :, :, 0, -1].mean()) == pytest.approx(m["mAP"])
    assert "precision" not in json.loads(json.dumps(m))  # the dict stays the summary


def test_unknown_image_id_is_an_error_not_dropped():
    gt = _gt_dict()
    bad = _perfect(gt)
    bad[1]["image_id"] = 7
    with pytest.raises(UserError, match="entry 1 has image_id 7"):
        coco_eval(gt, bad, "segm")
    with pytest.raises(UserError, match="image id 5"):
        coco_eval(gt, _perfect(gt), "segm", img_ids=[1, 5])


def test_shrunk_mask_passes_low_thresholds_only():
    """A prediction with IoU 0.64 with its GT counts at IoU 0.50..0.60 and misses above."""
    gt = _gt_dict()
    gt["annotations"] = gt["annotations"][:1]  # 16 x 26 rectangle of image 1
    mask = np.zeros((48, 48), bool)
    mask[4:30, 4:14] = True  # 10 of 16 columns: IoU = 10/16 = 0.625
    pred = [{"image_id": 1, "category_id": 1, "score": 0.8, "segmentation": encode_rle(mask)}]
    m = coco_eval(gt, pred, "segm", img_ids=[1])
    by_iou = m["AP_by_iou"]
    assert by_iou["0.50"] == pytest.approx(1.0) and by_iou["0.60"] == pytest.approx(1.0)
    assert by_iou["0.65"] == 0.0 and by_iou["0.95"] == 0.0
    assert m["mAP"] == pytest.approx(0.3)
    assert m["per_class"][1]["AP"] is None  # class b has no GT in image 1


def test_wrong_category_id_is_a_user_error():
    gt = _gt_dict()
    bad = _perfect(gt)
    bad[0]["category_id"] = 0
    with pytest.raises(UserError, match="category_id 0"):
        coco_eval(gt, bad, "segm")


def test_no_ground_truth_gives_undefined_not_crash():
    gt = _gt_dict()
    gt["annotations"] = []
    m = coco_eval(gt, [], "bbox")
    assert m["mAP"] is None and m["num_gt"] == 0


@pytest.mark.parametrize("field, value, message", [
    ("score", float("nan"), "score nan"),
    ("score", float("inf"), "score inf"),
    ("score", "0.9", "score '0.9'"),
    ("bbox", [1, 2, 3], "bbox [1, 2, 3]"),
    ("bbox", [1, 2, -3, 4], "w, h >= 0"),
    ("bbox", [1, 2, float("nan"), 4], "finite"),
    ("category_id", "1", "category_id '1'"),
    ("image_id", True, "image_id True"),
])
def test_bad_fields_are_named(field, value, message):
    gt = _gt_dict()
    bad = _perfect(gt)
    bad[2][field] = value
    with pytest.raises(UserError, match=f"entry 2 .*{message}".replace("[", r"\[")
                       .replace("]", r"\]").replace("(", r"\(")):
        check_results(bad, gt)


@pytest.mark.parametrize("counts, message", [
    ("!!!!", "not an RLE character"),
    ("PPYo0", "cover"),           # parses, but not 48·48 pixels
    ("0" * 8, "cover"),
    ("oooo", "cut off"),
])
def test_garbage_rle_is_refused_before_pycocotools(counts, message):
    gt = _gt_dict()
    bad = _perfect(gt)
    bad[0]["segmentation"] = {"size": [48, 48], "counts": counts}
    start = time.perf_counter()
    with pytest.raises(UserError, match=f"entry 0 segmentation .*{message}"):
        coco_eval(gt, bad, "segm")
    assert time.perf_counter() - start < 5.0  # pycocotools would loop on '!!!!'


def test_wrong_mask_size_is_refused():
    gt = _gt_dict()
    bad = _perfect(gt)
    bad[0]["segmentation"] = encode_rle(np.zeros((40, 48), bool))
    with pytest.raises(UserError, match=r"mask size \[40, 48\] != image \[48, 48\]"):
        check_results(bad, gt)


def test_results_file_reader(tmp_path):
    gt = _gt_dict()
    path = tmp_path / "results.json"
    results = _perfect(gt)
    del results[0]["bbox"]
    path.write_text(json.dumps(results))
    read = read_results(path, gt)
    assert read[0]["bbox"] == gt["annotations"][0]["bbox"]  # filled from the mask
    path.write_text("[1]")
    with pytest.raises(UserError, match="entry 0 is not an object"):
        read_results(path, gt)
    path.write_text('{"a": 1}')
    with pytest.raises(UserError, match="expected a JSON list of detections, got dict"):
        read_results(path, gt)
    path.write_text("{not json")
    with pytest.raises(UserError, match="not valid JSON"):
        read_results(path, gt)
    with pytest.raises(UserError, match="missing"):
        read_results(tmp_path / "absent.json", gt)
    path.write_text(json.dumps([{"image_id": 1, "category_id": 1, "score": 0.5,
                                 "bbox": [0, 0, 2, 2]}]))
    with pytest.raises(UserError, match="entry 0 has no 'segmentation'"):
        read_results(path, gt, need_masks=True)
    path.write_text("[]")
    assert read_results(path, gt) == []


@pytest.mark.parametrize("iou_type", ["segm", "bbox"])
def test_class_agnostic_ap_finds_objects_whatever_they_are_named(iou_type):
    gt = _gt_dict()
    swapped = [{**r, "category_id": 3 - r["category_id"]} for r in _perfect(gt)]
    named = coco_eval(gt, swapped, iou_type)
    found = coco_eval(gt, swapped, iou_type, class_agnostic=True)
    assert named["AP50"] == 0.0  # every object found, none under its name
    assert found["AP50"] == pytest.approx(1.0)
    assert found["per_class"] == [{"category_id": 0, "name": "any category", "num_gt": 3,
                                   "AP": pytest.approx(1.0), "AP50": pytest.approx(1.0)}]
    # the first object under both names: a hit, then a false positive above the other hits
    twice = [{**swapped[0], "score": 0.95}] + _perfect(gt)
    assert coco_eval(gt, twice, iou_type, class_agnostic=True)["AP50"] < 0.9
    assert coco_eval(gt, [], iou_type, class_agnostic=True)["AP50"] == 0.0


@pytest.mark.parametrize("iou_type", ["segm", "bbox"])
def test_gt_categories_score_some_objects_and_ignore_detections_of_the_others(iou_type):
    gt = _gt_dict()
    perfect = _perfect(gt)
    only_b = [r for r in perfect if r["category_id"] == 2]
    # the "a" objects undetected, the "b" object found with the highest score
    results = [{**r, "score": 0.95} for r in only_b]
    of_b = coco_eval(gt, results, iou_type, class_agnostic=True, gt_categories=[2])
    of_a = coco_eval(gt, results, iou_type, class_agnostic=True, gt_categories=[1])
    assert of_b["AP50"] == pytest.approx(1.0) and of_b["num_gt"] == 1
    assert of_a["AP50"] == 0.0 and of_a["num_gt"] == 2
    # the "a" objects found too, below the "b" detection: that one is ignored, not a false
    # positive ranked first (as it would be with the "b" object dropped from the GT)
    results += [r for r in perfect if r["category_id"] == 1]
    assert coco_eval(gt, results, iou_type, class_agnostic=True,
                     gt_categories=[1])["AP50"] == pytest.approx(1.0)
    dropped = {**gt, "annotations": [a for a in gt["annotations"] if a["category_id"] == 1]}
    assert coco_eval(dropped, results, iou_type, class_agnostic=True)["AP50"] < 0.9
    assert all(not a["iscrowd"] for a in gt["annotations"])  # the caller's GT untouched
    with pytest.raises(UserError, match="gt_categories"):
        coco_eval(gt, results, iou_type, gt_categories=[7])
