import math

import pytest

from clutterkit.evaluate.grasps import (
    ANGLE_THRESHOLDS_DEG,
    IOU_THRESHOLDS,
    angle_difference_deg,
    grid_markdown,
    ground_truth_rects,
    rect_corners,
    rectangle_metric_grid,
    rotated_rect_iou,
)


def test_rect_corners_follow_the_convention():
    # theta = 90°: the w axis points along +y (image down), so w spans y.
    corners = rect_corners([10, 20, 6, 2, 90])
    xs, ys = corners[:, 0], corners[:, 1]
    assert xs.max() - xs.min() == pytest.approx(2)
    assert ys.max() - ys.min() == pytest.approx(6)


def test_identical_rects_have_iou_one():
    for rect in ([50, 40, 6, 10, 0], [317.25, 411.5, 4.5, 10, 33.3], [1e4, 1e4, 3, 9, 171]):
        assert rotated_rect_iou(rect, rect) == pytest.approx(1.0, abs=1e-6)


def test_square_rotated_by_90_degrees_is_the_same_square():
    assert rotated_rect_iou([5, 5, 8, 8, 0], [5, 5, 8, 8, 90]) == pytest.approx(1.0, abs=1e-6)
    assert rotated_rect_iou([5, 5, 8, 8, 15], [5, 5, 8, 8, 105]) == pytest.approx(1.0, abs=1e-6)


def test_disjoint_and_touching_rects_have_iou_zero():
    assert rotated_rect_iou([0, 0, 4, 10, 0], [100, 0, 4, 10, 0]) == 0.0
    assert rotated_rect_iou([0, 0, 2, 2, 0], [2, 0, 2, 2, 0]) == pytest.approx(0.0, abs=1e-6)


def test_one_rect_inside_another_gives_the_area_ratio():
    assert rotated_rect_iou([10, 10, 4, 4, 0], [10, 10, 8, 8, 0]) == pytest.approx(16 / 64)
    # A rotated inner rect that still fits: 2x2 at 30° inside a 10x10 square.
    assert rotated_rect_iou([10, 10, 2, 2, 30], [10, 10, 10, 10, 0]) == pytest.approx(4 / 100)


def test_shifted_rects_overlap_exactly():
    # 6x10 rects shifted by 3 px along w: intersection 3x10 = 30, union 90.
    assert rotated_rect_iou([0, 0, 6, 10, 0], [3, 0, 6, 10, 0]) == pytest.approx(1 / 3)
    # The same shift along w when theta = 90° is a shift along y.
    assert rotated_rect_iou([0, 0, 6, 10, 90], [0, 3, 6, 10, 90]) == pytest.approx(1 / 3)
    # A cross: 4x20 and 20x4 centred together: 16 / (80 + 80 - 16).
    assert rotated_rect_iou([0, 0, 4, 20, 0], [0, 0, 4, 20, 90]) == pytest.approx(16 / 144)


def test_degenerate_rect_has_iou_zero():
    assert rotated_rect_iou([0, 0, 0, 10, 0], [0, 0, 5, 10, 0]) == 0.0


def test_angle_difference_is_modulo_180():
    assert angle_difference_deg(179, 1) == pytest.approx(2)
    assert angle_difference_deg(10, 190) == pytest.approx(0)
    assert angle_difference_deg(0, 90) == pytest.approx(90)
    assert angle_difference_deg(-30, 30) == pytest.approx(60)
    assert angle_difference_deg(170, 20) == pytest.approx(30)


def _coco(annotations):
    return {"images": [{"id": 1}], "categories": [], "annotations": annotations}


def test_ground_truth_rects_join_main_rect_and_alternatives():
    coco = _coco([
        {"id": 1, "category_id": 1, "grasp": {"rect": [1, 2, 3, 4, 5]},
         "grasp_alternatives": [[6, 7, 8, 9, 10]]},
        {"id": 2, "category_id": 3, "grasp": None, "grasp_alternatives": []},
        {"id": 3, "category_id": 2},
        {"id": 4, "category_id": 3, "grasp": {"rect": [0, 0, 4, 10, 0]}},
    ])
    gt = ground_truth_rects(coco)
    assert gt == {1: [[1, 2, 3, 4, 5], [6, 7, 8, 9, 10]], 4: [[0, 0, 4, 10, 0]]}
    assert ground_truth_rects(coco, category_ids=[3]) == {4: [[0, 0, 4, 10, 0]]}


def test_ground_truth_rects_read_simulated_grasps_lists():
    coco = _coco([
        {"id": 1, "category_id": 1, "grasps": [[10, 20, 30, 9, 45.0], [11, 21, 28, 9, 50.0]]},
        {"id": 2, "category_id": 1, "grasps": []},
        {"id": 3, "category_id": 1, "grasp": {"rect": [1, 2, 3, 4, 5]},
         "grasps": [[9, 9, 9, 9, 9]]},
    ])
    assert ground_truth_rects(coco) == {1: [[10, 20, 30, 9, 45.0], [11, 21, 28, 9, 50.0]],
                                        3: [[1, 2, 3, 4, 5]]}


def test_grid_counts_each_criterion():
    gt = {
        1: [[100, 100, 5, 10, 0]],
        2: [[200, 100, 5, 10, 0]],
        3: [[300, 100, 5, 10, 0]],
        4: [[400, 100, 5, 10, 0]],
        5: [[500, 100, 5, 10, 0]],
        6: [[600, 100, 5, 10, 0], [600, 150, 5, 10, 90]],
    }
    # IoU of a shift by d px along h (y): (10 - d) / (10 + d): d = 2 -> 0.667.
    shifted_iou = 8 / 12
    preds = [
        {"annotation_id": 1, "rect": [100, 100, 5, 10, 0]},        # perfect
        {"annotation_id": 2, "rect": [200, 102, 5, 10, 0]},        # IoU 0.667, angle 0
        {"annotation_id": 3, "rect": [300, 100, 5, 10, 20]},       # angle 20°
        {"annotation_id": 4, "rect": None, "reason": "no gap"},    # no grasp
        # 5: no prediction at all (unmatched)
        {"annotation_id": 6, "rect": [600, 150, 5, 10, 92]},       # matches the alternative
        {"annotation_id": None, "rect": [0, 0, 5, 10, 0]},         # a false positive
        {"annotation_id": 99, "rect": [0, 0, 5, 10, 0]},           # GT without grasp
    ]
    grid = rectangle_metric_grid(preds, gt)
    assert grid["iou_thresholds"] == list(IOU_THRESHOLDS)
    assert grid["angle_thresholds_deg"] == list(ANGLE_THRESHOLDS_DEG)
    assert grid["num_instances"] == 6
    assert grid["num_predicted"] == 4
    assert grid["num_no_grasp"] == 1
    assert grid["num_unmatched"] == 1
    assert grid["num_extra"] == 2
    iou = {t: i for i, t in enumerate(grid["iou_thresholds"])}
    ang = {a: j for j, a in enumerate(grid["angle_thresholds_deg"])}
    correct = grid["correct"]
    assert correct[iou[0.25]][ang[5.0]] == 3       # 1, 2 and 6 (2° off the alternative)
    assert correct[iou[0.25]][ang[30.0]] == 4      # + 3 (20°; IoU of the turned rect > 0.25)
    assert correct[iou[0.75]][ang[5.0]] == 2       # 2 has IoU 0.667 < 0.75
    assert correct[iou[0.50]][ang[15.0]] == 3
    assert grid["accuracy"][iou[0.25]][ang[30.0]] == pytest.approx(4 / 6)
    by_id = {r["annotation_id"]: r for r in grid["instances"]}
    assert by_id[2]["best_iou"] == pytest.approx(shifted_iou)
    assert by_id[3]["best_angle_deg"] == pytest.approx(20)
    assert by_id[4]["status"] == "no_grasp" and by_id[5]["status"] == "unmatched"
    assert math.isclose(by_id[6]["best_angle_deg"], 2.0)


def test_grid_scores_the_highest_scoring_prediction_per_instance():
    gt = {1: [[10, 10, 5, 10, 0]]}
    preds = [{"annotation_id": 1, "rect": [40, 10, 5, 10, 0], "score": 0.3},
             {"annotation_id": 1, "rect": [10, 10, 5, 10, 0], "score": 0.9}]
    assert rectangle_metric_grid(preds, gt)["correct"][0][0] == 1
    preds[1]["score"] = 0.1
    assert rectangle_metric_grid(preds, gt)["correct"][0][0] == 0


def test_grid_without_instances_is_undefined_not_an_error():
    grid = rectangle_metric_grid([], {})
    assert grid["num_instances"] == 0
    assert all(v is None for row in grid["accuracy"] for v in row)
    assert "n/a" in grid_markdown(grid)


def test_markdown_table_puts_the_seed_beside_ours():
    gt = {1: [[10, 10, 5, 10, 0]]}
    table = grid_markdown(rectangle_metric_grid([{"annotation_id": 1, "rect": gt[1][0]}], gt))
    assert "| 0.50 | 100 % (67 %) | 100 % (92 %) | 100 % (94 %) | 100 % (94 %) |" in table
