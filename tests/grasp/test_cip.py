import json
import math

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.config import load_config
from clutterkit.errors import UserError
from clutterkit.grasp.cip import detect_grasp
from clutterkit.grasp.cip_config import CIPConfig, scale_parameters
from clutterkit.grasp.cip_steps import (
    cir_bounds,
    cir_filter,
    grasp_proposals,
    leaf_pixels,
    longest_path,
    main_stem,
    overlapped_grasp_index,
    preprocess,
    regions_of_interest,
    skeleton,
    upright,
    width_filter,
)

# The analytic cutting: a 128-px crop of a 640-px image (so the seed's 640-px parameters
# apply unscaled). The stem is columns 62..65 (4 px; edges at x = 61.5 and 65.5 in pixel-
# centre coordinates, axis x = 63.5), rows 20..105. A pair of leaves at y = 25 and one at
# y = 100 hide its ends; between them the stem is bare for y in (33.4, 91.6).
STEM_AXIS_X, STEM_WIDTH, STEM_TOP, STEM_BOTTOM = 63.5, 4, 20, 105
# Fingertips sit half a pixel outside each stem edge (CIPConfig.fingertip_margin_px).
FINGERTIP_DISTANCE = STEM_WIDTH + 2 * CIPConfig().fingertip_margin_px
BARE_STEM = (33.4, 91.6)
FINGER = 10.0


def analytic_cutting(leaf_rows=(25, 100), size=128) -> np.ndarray:
    mask = np.zeros((size, size), np.uint8)
    mask[STEM_TOP:STEM_BOTTOM + 1, 62:66] = 1
    for y in leaf_rows:
        for side in (-1, 1):
            cv2.ellipse(mask, (int(round(STEM_AXIS_X + side * 14)), y), (15, 6), -side * 25,
                        0, 360, 1, -1)
    return mask.astype(bool)


def rotate(mask: np.ndarray, angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The mask turned about the crop centre, and the 2x3 matrix used (OpenCV convention)."""
    h, w = mask.shape
    matrix = cv2.getRotationMatrix2D((w / 2, h / 2), angle_deg, 1.0)
    turned = cv2.warpAffine(mask.astype(np.float32), matrix, (w, h), flags=cv2.INTER_LINEAR)
    return turned > 0.5, matrix


def test_bare_stem_between_leaves_is_grasped_across_the_stem():
    mask = analytic_cutting()
    result = detect_grasp(mask, image_size=640)
    assert result.found and result.reason is None
    cx, cy, w, h, theta = result.rect
    assert abs(cx - STEM_AXIS_X) <= 1.0                       # on the stem
    assert BARE_STEM[0] + FINGER / 2 <= cy <= BARE_STEM[1] - FINGER / 2   # between leaves
    assert min(theta % 180, 180 - theta % 180) <= 5.0         # across the (vertical) stem
    assert abs(w - FINGERTIP_DISTANCE) <= 0.5 and h == pytest.approx(FINGER)
    assert result.ogi == pytest.approx(1.0, abs=0.05)
    # The two fingertip points lie on either stem edge, level with each other.
    (x1, y1), (x2, y2) = sorted(result.points)
    assert abs(x1 - (STEM_AXIS_X - FINGERTIP_DISTANCE / 2)) <= 0.5
    assert abs(x2 - (STEM_AXIS_X + FINGERTIP_DISTANCE / 2)) <= 0.5
    assert abs(y1 - y2) <= 1.0


@pytest.mark.parametrize("angle", [30.0, 90.0, 127.0])
def test_turned_cutting_is_grasped_across_its_stem(angle):
    mask, matrix = rotate(analytic_cutting(), angle)
    result = detect_grasp(mask, image_size=640)
    assert result.found
    ends = np.array([[STEM_AXIS_X, STEM_TOP, 1.0], [STEM_AXIS_X, STEM_BOTTOM, 1.0]]) @ matrix.T
    stem_dir = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
    centre = np.array(result.rect[:2])
    offset = centre - ends[0]
    across = abs(offset[0] * stem_dir[1] - offset[1] * stem_dir[0])
    along = float(offset @ stem_dir)                          # from the stem's top end
    assert across <= 1.0
    assert BARE_STEM[0] - STEM_TOP + FINGER / 2 - 1 <= along <= BARE_STEM[1] - STEM_TOP - FINGER / 2 + 1
    stem_angle = math.degrees(math.atan2(stem_dir[1], stem_dir[0]))
    d = abs(result.rect[4] - (stem_angle + 90.0)) % 180.0
    assert min(d, 180.0 - d) <= 5.0
    assert abs(result.rect[2] - FINGERTIP_DISTANCE) <= 1.0


def test_preprocessing_cleans_specks_and_pinholes_before_the_grasp():
    mask = analytic_cutting()
    rng = np.random.default_rng(0)
    noisy = mask.copy()
    ys, xs = rng.integers(0, 128, 40), rng.integers(0, 128, 40)
    noisy[ys, xs] = True                                   # isolated specks around
    noisy[24:26, 48:50] = False                            # a pinhole in the upper left leaf
    params = scale_parameters(CIPConfig(), 640)
    clean = preprocess(np.pad(noisy, 8), params)
    count, _ = cv2.connectedComponents(clean.astype(np.uint8))
    assert count - 1 == 1                                  # one piece: specks gone
    assert clean[8 + 24:8 + 26, 8 + 48:8 + 50].all()       # pinhole filled
    result = detect_grasp(noisy, image_size=640)
    assert result.found and abs(result.rect[0] - STEM_AXIS_X) <= 1.0
    assert BARE_STEM[0] + FINGER / 2 <= result.rect[1] <= BARE_STEM[1] - FINGER / 2


def test_points_and_rect_agree():
    result = detect_grasp(analytic_cutting(), image_size=640)
    (x1, y1), (x2, y2) = result.points
    cx, cy, w, _, theta = result.rect
    assert (cx, cy) == pytest.approx(((x1 + x2) / 2, (y1 + y2) / 2))
    assert w == pytest.approx(math.hypot(x2 - x1, y2 - y1))
    assert theta == pytest.approx(math.degrees(math.atan2(y2 - y1, x2 - x1)) % 180.0)


def _upright_rois(mask, config=None):
    params = scale_parameters(config or CIPConfig(), 640)
    up, _ = upright(preprocess(np.pad(mask, 8), params))
    return up, regions_of_interest(up, params), params


def _upright_axis_x(up):
    """The stem axis x of the upright analytic cutting (its middle row crosses the stem)."""
    ys = np.flatnonzero(up.any(axis=1))
    columns = np.flatnonzero(up[(ys[0] + ys[-1]) // 2])
    return (columns[0] + columns[-1]) / 2


def test_width_filter_keeps_only_the_stem_width_range():
    first = np.zeros((5, 2))
    second = np.array([[1.0, 0], [2.0, 0], [3.0, 4.0], [7.0, 0], [7.01, 0]])   # d = 1, 2, 5, 7, 7.01
    assert width_filter(first, second, 2.0, 7.0).tolist() == [False, True, True, True, False]


def test_width_filter_removes_the_wide_pairs_of_a_cutting():
    up, rois, params = _upright_rois(analytic_cutting())
    assert len(rois.contours) >= 2
    every = grasp_proposals(rois)                       # all pairs, no distance bound
    d = np.linalg.norm(every.second - every.first, axis=1)
    keep = width_filter(every.first, every.second, params.stem_min, params.stem_max)
    assert d.max() > 40 and (~keep).sum() > 10 * keep.sum()    # leaf-to-leaf pairs exist
    assert np.all((d[keep] >= 2) & (d[keep] <= 7))
    assert np.all((d[~keep] < 2) | (d[~keep] > 7))
    # The bounded enumeration the pipeline uses finds exactly the kept pairs' upper side.
    bounded = grasp_proposals(rois, max_distance=params.stem_max)
    assert len(bounded) == int((d <= params.stem_max).sum())
    # Pairs across the bare stem survive: one point on each side of it, level.
    axis_x = _upright_axis_x(up)
    kept_first, kept_second = every.first[keep], every.second[keep]
    across = ((np.minimum(kept_first[:, 0], kept_second[:, 0]) < axis_x)
              & (np.maximum(kept_first[:, 0], kept_second[:, 0]) > axis_x)
              & (np.abs(kept_first[:, 1] - kept_second[:, 1]) <= 1))
    assert across.sum() >= 10


def test_cir_is_the_centred_part_of_the_box():
    mask = np.zeros((120, 80), bool)
    mask[10:110, 20:60] = True                          # box x 19.5..59.5, y 9.5..109.5
    x0, y0, x1, y1 = cir_bounds(mask, (0.5, 0.9))
    assert (x0, x1) == pytest.approx((29.5, 49.5))
    assert (y0, y1) == pytest.approx((14.5, 104.5))
    first = np.array([[30.0, 50.0], [30.0, 50.0], [20.0, 50.0], [40.0, 12.0]])
    second = np.array([[35.0, 50.0], [49.5, 104.5], [25.0, 50.0], [40.0, 60.0]])
    assert cir_filter(first, second, (x0, y0, x1, y1)).tolist() == [True, True, False, False]


def test_each_filter_can_leave_no_grasp():
    mask = analytic_cutting()
    narrow = CIPConfig(stem_width_range_px=(0.5, 2.0))             # stem pairs are >= 5 apart
    result = detect_grasp(mask, narrow, image_size=640)
    assert not result.found and "stem width" in result.reason
    assert result.stages["proposals"] > 0 and result.stages["width"] == 0
    # A CIR a sliver wide cannot hold both points of a pair across the 4-px stem.
    sliver = CIPConfig(cir_ratio=(0.02, 0.9))
    result = detect_grasp(mask, sliver, image_size=640)
    assert not result.found and "interested region" in result.reason
    assert result.stages["width"] > 0 and result.stages["cir"] == 0
    # A CIR 0.3 of the box high keeps the pairs across the middle of the bare stem only.
    ys = np.flatnonzero(mask.any(axis=1))
    low, high = ys[0] - 0.5, ys[-1] + 0.5
    middle = ((low + high) / 2 - 0.15 * (high - low), (low + high) / 2 + 0.15 * (high - low))
    short = detect_grasp(mask, CIPConfig(cir_ratio=(0.5, 0.3)), image_size=640)
    assert short.found and 0 < short.stages["cir"] < short.stages["width"] < short.stages["proposals"]
    assert middle[0] <= short.rect[1] <= middle[1]


def test_ogi_is_one_on_the_stem_and_larger_with_a_leaf_in_the_rectangle():
    mask = np.zeros((40, 40), bool)
    mask[:, 18:22] = True                                  # a 4-px stem, x 17.5..21.5
    rect = np.array([[19.5, 20.0, 4.0, 10.0, 0.0]])
    assert overlapped_grasp_index(mask, rect, opening=20.0)[0] == pytest.approx(1.0)
    leafy = mask.copy()
    leafy[10:31, 24:27] = True                             # 3 px of leaf inside the opening
    assert overlapped_grasp_index(leafy, rect, opening=20.0)[0] == pytest.approx(1.75)
    # The same leaf outside the open gripper's reach does not count.
    far = mask.copy()
    far[10:31, 34:37] = True
    assert overlapped_grasp_index(far, rect, opening=20.0)[0] == pytest.approx(1.0)
    # On the analytic cutting: on the bare stem 1, next to a leaf base more.
    up, rois, params = _upright_rois(analytic_cutting())
    axis_x = _upright_axis_x(up)
    top = np.flatnonzero(up.any(axis=1))[0]
    bare = np.array([[axis_x, top + 42.0, 4.0, 10.0, 0.0]])      # y = 62 in the crop
    near_leaf = np.array([[axis_x, top + 16.0, 4.0, 10.0, 0.0]])
    assert overlapped_grasp_index(up, bare, params.gripper_opening)[0] == pytest.approx(1.0, abs=0.05)
    assert overlapped_grasp_index(up, near_leaf, params.gripper_opening)[0] > 1.2


def test_no_gap_between_leaves_gives_no_grasp():
    # Leaves every 6 px on both sides overlap one another along the whole stem.
    crowded = analytic_cutting(leaf_rows=tuple(range(25, 101, 6)))
    result = detect_grasp(crowded, image_size=640)
    assert not result.found and result.rect is None and result.points is None
    assert result.reason
    # A convex blob has no region of interest at all.
    blob = np.zeros((128, 128), np.uint8)
    cv2.ellipse(blob, (64, 64), (20, 50), 0, 0, 360, 1, -1)
    result = detect_grasp(blob.astype(bool), image_size=640)
    assert not result.found and "regions of interest" in result.reason


def test_empty_mask_is_a_result_not_an_error():
    result = detect_grasp(np.zeros((32, 32), bool))
    assert not result.found and result.reason == "empty mask" and result.ogi is None


def test_parameters_scale_with_resolution():
    params = scale_parameters(CIPConfig(), 1280)
    assert (params.stem_min, params.stem_max) == pytest.approx((4.0, 14.0))
    assert params.min_roi_area == pytest.approx(500.0)
    assert params.finger_thickness == pytest.approx(20.0)
    assert params.smoothing_kernel == 11 and params.opening_kernel == 7
    # The same cutting drawn at twice the resolution gets the grasp at twice the place.
    small = detect_grasp(analytic_cutting(), image_size=640)
    big_mask = cv2.resize(analytic_cutting().astype(np.uint8), None, fx=2, fy=2,
                          interpolation=cv2.INTER_NEAREST).astype(bool)
    big = detect_grasp(big_mask, image_size=1280)
    assert big.found and big.rect[3] == pytest.approx(20.0)
    assert abs(big.rect[0] - (2 * small.rect[0] + 0.5)) <= 2.0
    assert abs(big.rect[2] - (2 * STEM_WIDTH + FINGERTIP_DISTANCE - STEM_WIDTH)) <= 1.0


# ----------------------------------------------------------------------------- main stem
# Issue 28: on the plant generator's cuttings CIP grasped stem ends (the clearance tie-break
# runs to the bare cut end, the farthest place from every leaf) and petioles (the CIR,
# centred on the box, misses a stem that lies at one side of it).

# The state before issue 28, as a config: CIR on the box centre, most clearance wins.
BEFORE_28 = CIPConfig(cir_centre="box", tie_break="clearance")


def leafy_top_cutting(size=160) -> np.ndarray:
    """Stem columns 78..81 (axis x = 79.5), rows 10..150; two leaf pairs at the top (the
    lower pair ends near y = 48); bare from there to the cut end at y = 150."""
    mask = np.zeros((size, size), np.uint8)
    mask[10:151, 78:82] = 1
    for y in (22, 42):
        for side in (-1, 1):
            cv2.ellipse(mask, (80 + side * 14, y), (15, 6), -side * 25, 0, 360, 1, -1)
    return mask.astype(bool)


def one_sided_cutting(size=160) -> np.ndarray:
    """Stem columns 20..23 (axis x = 21.5), rows 10..150; 4-px petioles to the right at
    y = 29..32 and 69..72 carry large blades (x 60..120), a short one to the left carries a
    small leaf at the top; bare stem from y = 73 to the cut end at y = 150."""
    mask = np.zeros((size, size), np.uint8)
    mask[10:151, 20:24] = 1
    for y in (30, 70):
        mask[y - 1:y + 3, 24:62] = 1
        cv2.ellipse(mask, (90, y + 1), (30, 12), 0, 0, 360, 1, -1)
    mask[17:21, 12:20] = 1
    cv2.ellipse(mask, (8, 18), (7, 4), 0, 0, 360, 1, -1)
    return mask.astype(bool)


def test_skeleton_is_thin_and_longest_path_follows_the_stem_not_a_petiole():
    mask = one_sided_cutting()
    skel = skeleton(mask)
    assert skel.sum() < 0.2 * mask.sum() and (skel <= mask).all()
    assert skel[100:140, 20:24].any(axis=1).all()          # one centre line down the stem
    assert (skel[100:140, 20:24].sum(axis=1) == 1).all()
    # By pixels, blade + petiole (about 100 px) beat the bare stem below the lower node
    # (80 px); counted on stem-like pixels only, the path runs down to the cut end.
    leaves = leaf_pixels(mask, 9)
    path = longest_path(skel, ~leaves)
    ends = sorted(path[[0, -1], 1])
    assert ends[1] >= 145                                   # the cut end is a path end
    bare = path[(path[:, 1] > 80) & (path[:, 1] < 140)]
    assert len(bare) >= 55 and np.abs(bare[:, 0] - 21.5).max() <= 1.0


def test_main_stem_locates_points_on_it_and_their_distance_from_its_ends():
    mask = one_sided_cutting()
    stem = main_stem(mask, 4.5, leaf_pixels(mask, 9))
    gap, from_end = stem.locate(np.array([[21.5, 120.0], [45.0, 70.5], [21.5, 148.0]]))
    assert gap[0] <= 1.0 and gap[1] > 4.5                   # stem, lower petiole
    assert from_end[0] == pytest.approx(30.0, abs=2.0)      # 30 px above the cut end
    assert from_end[2] <= 3.0
    assert stem.band[120, 20:24].all() and not stem.band[70, 40:60].any()
    assert stem.axis_x(leaf_pixels(mask, 9), (17.0, 143.0)) == pytest.approx(21.5, abs=1.0)


def test_cir_is_centred_on_the_given_stem_axis():
    mask = np.zeros((100, 60), bool)
    mask[10:91, 5:45] = True                                # box x -0.5..44.5, y 9.5..90.5
    x0, y0, x1, y1 = cir_bounds(mask, (0.5, 0.9), centre_x=12.0)
    assert (x0, x1) == pytest.approx((2.0, 22.0))
    assert (y0, y1) == pytest.approx(cir_bounds(mask, (0.5, 0.9))[1::2])


def test_grasp_keeps_away_from_the_bare_cut_end():
    """Most clearance alone is the cut end; the most room (to leaves and stem ends) is the
    middle of the bare stretch, as the generator's GT (no grasp on the last 10 %)."""
    mask = leafy_top_cutting()
    result = detect_grasp(mask, image_size=640)
    assert result.found and abs(result.rect[0] - 79.5) <= 1.0
    stem_length = 141.0
    assert 150.5 - result.rect[1] >= 0.25 * stem_length      # well away from the cut end
    assert result.rect[1] >= 48 + 15                          # and from the lowest leaves
    before = detect_grasp(mask, BEFORE_28, image_size=640)
    assert 150.5 - before.rect[1] < 0.1 * stem_length         # what issue 28 found


def test_stem_at_one_side_of_the_box_is_grasped_not_a_petiole():
    """The leaves spread to one side put the stem outside a box-centred CIR, which left only
    the petioles; centred on the main stem the CIR holds its bare stretch."""
    mask = one_sided_cutting()
    result = detect_grasp(mask, image_size=640)
    assert result.found
    cx, cy, w, _, theta = result.rect
    assert abs(cx - 21.5) <= 1.0 and 73 + 5 <= cy <= 150 - 14
    assert min(theta % 180, 180 - theta % 180) <= 5.0         # across the vertical stem
    before = detect_grasp(mask, BEFORE_28, image_size=640)
    assert before.rect[0] > 24                                # on a petiole


def test_config_errors_name_the_key():
    with pytest.raises(UserError, match="cir_ratio"):
        load_config(CIPConfig, None, ["cir_ratio=[0.5,1.5]"])
    with pytest.raises(UserError, match="stem_width_range_px"):
        load_config(CIPConfig, None, ["stem_width_range_px=[7,2]"])
    with pytest.raises(UserError, match="did you mean"):
        load_config(CIPConfig, None, ["cir_ratios=[0.5,0.9]"])


# ----------------------------------------------------------------------------- CLI


def _tiny_dataset(write_dataset, root):
    from clutterkit.dataset import Instance, Sample

    cutting = analytic_cutting()
    other = np.zeros_like(cutting)
    other[5:15, 100:120] = True
    truth = {"points": [[61.0, 62.0], [66.0, 62.0]], "rect": [63.5, 62.0, 5.0, 10.0, 0.0]}
    sample = Sample(
        image=np.zeros((128, 128, 3), np.uint8),
        instances=[Instance(1, cutting, cutting, {"grasp": truth, "grasp_alternatives": [
                       [63.5, y, 5.0, 10.0, 0.0] for y in (42.0, 52.0, 72.0, 82.0)]}),
                   Instance(2, other, other, {})])
    categories = [{"id": 1, "name": "Target Cutting", "supercategory": "plant", "isthing": 1},
                  {"id": 2, "name": "Occluded Cutting", "supercategory": "plant", "isthing": 1},
                  {"id": 3, "name": "Singularized Cutting", "supercategory": "plant",
                   "isthing": 1}]
    write_dataset(root, [sample], categories, generator="plants")
    return cutting, other


def test_cli_runs_on_ground_truth_masks_and_refuses_to_overwrite(tmp_path, write_dataset):
    from clutterkit.cli import app
    from clutterkit.evaluate.grasps import ground_truth_rects, rectangle_metric_grid

    data, out = tmp_path / "D", tmp_path / "G"
    _tiny_dataset(write_dataset, data)
    runner = CliRunner()
    args = ["grasp", "plants", "--data", str(data), "--out", str(out), "-q",
            "--set", "reference_size_px=128"]                 # the 128-px image is "640 px"
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    records = json.loads((out / "grasps.json").read_text())
    assert len(records) == 1                                  # the Occluded Cutting is skipped
    record = records[0]
    assert record["image_id"] == 1 and record["annotation_id"] == 1
    assert record["category_id"] == 1 and "reason" not in record
    assert abs(record["rect"][0] - STEM_AXIS_X) <= 1.0 and record["ogi"] == pytest.approx(1, abs=0.05)
    assert (out / "config.yaml").is_file() and json.loads((out / "timing.json").read_text())["instances"] == 1
    instances = json.loads((data / "annotations" / "instances_test.json").read_text())
    grid = rectangle_metric_grid(records, ground_truth_rects(instances))
    # GT rects every 10 px along the bare stem: the grasp is at most 5 px from one, so its
    # IoU is above (10 - 5) / (10 + 5) = 1/3 > 0.25, and its angle within 5°.
    assert grid["num_instances"] == 1 and grid["correct"][0][0] == 1
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "--overwrite" in again.output
    assert runner.invoke(app, args + ["--overwrite"]).exit_code == 0


def test_cli_on_predicted_masks_matches_them_to_ground_truth(tmp_path, write_dataset):
    from clutterkit.cli import app
    from clutterkit.masks import encode_rle

    data, pred, out = tmp_path / "D", tmp_path / "P", tmp_path / "G"
    cutting, other = _tiny_dataset(write_dataset, data)
    pred.mkdir()
    stray = np.zeros_like(cutting)
    stray[100:125, 5:30] = True
    results = [
        {"image_id": 1, "category_id": 3, "segmentation": encode_rle(cutting), "score": 0.9},
        {"image_id": 1, "category_id": 1, "segmentation": encode_rle(stray), "score": 0.8},
        {"image_id": 1, "category_id": 2, "segmentation": encode_rle(other), "score": 0.7},
    ]
    (pred / "results.json").write_text(json.dumps(results))
    runner = CliRunner()
    result = runner.invoke(app, ["grasp", "plants", "--data", str(data), "--pred", str(pred),
                                 "--out", str(out), "-q", "--set", "reference_size_px=128"])
    assert result.exit_code == 0, result.output
    records = json.loads((out / "grasps.json").read_text())
    assert [r["prediction_index"] for r in records] == [0, 1]    # class 2 is not grasped
    assert records[0]["annotation_id"] == 1 and records[0]["mask_iou"] == pytest.approx(1.0)
    assert records[0]["rect"] is not None
    assert records[1]["annotation_id"] is None and records[1]["rect"] is None
    assert records[1]["reason"]                                  # a square has no stem
    missing = runner.invoke(app, ["grasp", "plants", "--data", str(data), "--pred",
                                  str(tmp_path / "nowhere"), "--out", str(tmp_path / "G2")])
    assert missing.exit_code == 2 and "results.json" in missing.output


def test_cli_refuses_outputs_it_did_not_write(tmp_path, write_dataset):
    """--out equal to the dataset, or a user's folder, is refused with --overwrite too, and
    nothing in them changes (issue 14)."""
    from clutterkit.cli import app

    data = tmp_path / "D"
    _tiny_dataset(write_dataset, data)
    user = tmp_path / "U"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    before = sorted((p.relative_to(tmp_path), p.stat().st_mtime_ns)
                    for p in tmp_path.rglob("*"))
    runner = CliRunner()
    for out, text in ((data, "is or holds the input"), (user, "not a folder clutterkit wrote")):
        result = runner.invoke(app, ["grasp", "plants", "--data", str(data), "--out", str(out),
                                     "--overwrite", "-q"])
        assert result.exit_code == 2, result.output
        errors = [ln for ln in result.output.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1 and text in errors[0], result.output
    assert sorted((p.relative_to(tmp_path), p.stat().st_mtime_ns)
                  for p in tmp_path.rglob("*")) == before
