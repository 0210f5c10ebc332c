import numpy as np
import pytest

from clutterkit.masks import (
    convex_hull_mask,
    decode_rle,
    encode_rle,
    mask_bbox,
    occlusion_level,
    occlusion_patches,
    oos_all,
    oos_bbox,
    oos_from_regions,
    rle_area,
)


def box(shape, y0, x0, y1, x1):
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


def test_rle_round_trip_and_area():
    rng = np.random.default_rng(0)
    mask = rng.random((37, 53)) > 0.6
    rle = encode_rle(mask)
    assert isinstance(rle["counts"], str) and rle["size"] == [37, 53]
    assert np.array_equal(decode_rle(rle), mask)
    assert rle_area(rle) == mask.sum()


def test_mask_bbox_is_xywh_and_empty_is_zero():
    assert mask_bbox(box((10, 10), 2, 3, 5, 9)) == [3.0, 2.0, 6.0, 3.0]
    assert mask_bbox(np.zeros((4, 4), bool)) == [0.0, 0.0, 0.0, 0.0]


def test_oos_hand_computed_boxes():
    # Two 10x10 boxes overlapping in a 5x10 strip: union 150, sum 200 -> 1 - 150/200 = 0.25.
    assert oos_bbox([[0, 0, 10, 10], [5, 0, 10, 10]], (20, 20)) == pytest.approx(0.25)
    # Disjoint boxes and a single box give 0; no boxes give 0 (Eq. 1, n = 0).
    assert oos_bbox([[0, 0, 4, 4], [10, 10, 4, 4]], (20, 20)) == 0.0
    assert oos_bbox([[0, 0, 4, 4]], (20, 20)) == 0.0
    assert oos_bbox([], (20, 20)) == 0.0
    # Three identical boxes: union = a, sum = 3a -> 2/3 (the bound 1 - 1/n).
    assert oos_bbox([[1, 1, 5, 5]] * 3, (20, 20)) == pytest.approx(2 / 3)


def test_oos_regions_and_convex():
    shape = (20, 20)
    a, b = box(shape, 0, 0, 10, 10), box(shape, 0, 5, 10, 15)
    assert oos_from_regions([a, b]) == pytest.approx(0.25)
    # An L shape's hull fills the missing corner triangle, so convex OoS sees more overlap.
    ell = box(shape, 0, 0, 10, 2) | box(shape, 8, 0, 10, 10)
    hull = convex_hull_mask(ell)
    assert hull.sum() > ell.sum() and (hull >= ell).all()
    visible = [ell, box(shape, 2, 4, 6, 8)]  # disjoint visible masks
    result = oos_all(visible, visible)
    assert result["amodal"] == 0.0
    assert result["bbox"] > 0.0 and result["convex"] > 0.0


def test_occlusion_patches_normal_and_complex():
    shape = (30, 30)
    bottom = box(shape, 0, 0, 10, 10)
    top = box(shape, 5, 5, 15, 15)
    # Normal: one instance hidden under another.
    vis_bottom = bottom & ~top
    assert occlusion_patches([vis_bottom, top], [bottom, top]) == (1, 0)
    assert occlusion_level([vis_bottom, top], [bottom, top]) == "normal"
    # Complex: a third instance on top hides parts of both lower ones in one patch.
    cover = box(shape, 4, 4, 12, 12)
    vis = [bottom & ~top & ~cover, top & ~cover, cover]
    assert occlusion_patches(vis, [bottom, top, cover])[1] == 1
    assert occlusion_level(vis, [bottom, top, cover]) == "complex"
    # Nothing hidden: none.
    far = box(shape, 20, 20, 25, 25)
    assert occlusion_level([bottom, far], [bottom, far]) == "none"


def test_two_separate_normal_patches():
    shape = (40, 40)
    a, b = box(shape, 0, 0, 5, 5), box(shape, 30, 30, 35, 35)
    top_a, top_b = box(shape, 2, 2, 8, 8), box(shape, 32, 32, 38, 38)
    vis = [a & ~top_a, b & ~top_b, top_a, top_b]
    assert occlusion_patches(vis, [a, b, top_a, top_b]) == (2, 0)


def test_rle_counts_parse_to_the_runs_pycocotools_decodes():
    from pycocotools import mask as mask_utils

    from clutterkit.masks import parse_rle_counts, rle_problems

    rng = np.random.default_rng(3)
    rles, masks = [], []
    for k in range(60):
        h, w = (int(v) for v in rng.integers(1, 90, 2))
        mask = rng.random((h, w)) < rng.random()
        if k % 4 == 0:  # long runs: numbers of several characters
            mask = np.zeros((h, w), bool)
            mask[h // 3:, w // 4:] = True
        rle = encode_rle(mask)
        runs = parse_rle_counts(rle["counts"])
        flat = np.repeat(np.arange(runs.size) % 2, runs).astype(np.uint8)
        assert np.array_equal(flat.reshape(w, h).T, mask)
        assert np.array_equal(flat.reshape(w, h).T,
                              mask_utils.decode({"size": [h, w], "counts": rle["counts"].encode()}))
        rles.append(rle)
        masks.append(mask)
    assert all(rle_problems([r], tuple(r["size"])) == [None] for r in rles)


def test_malformed_rle_counts_are_named_not_hung_on():
    from clutterkit.masks import rle_problem, rle_problems

    good = encode_rle(box((30, 20), 3, 4, 20, 15))
    cases = [
        ({"size": [30, 20], "counts": "!!!!"}, "counts are malformed: character b'!' at 0 is "
                                               "not an RLE character ('0'..'o')"),
        ({"size": [30, 20], "counts": "0P"}, "counts are malformed: the last number is cut off "
                                             "(its last character continues it)"),
        ({"size": [30, 20], "counts": "051J"}, "counts are malformed: a run is negative"),
        ({"size": [30, 20], "counts": "0" + "P" * 8 + "0"}, "counts are malformed: a number of "
                                                            "more than 7 characters (at most 7 "
                                                            "fit a run)"),
        ({"size": [30, 20], "counts": "40"}, "counts cover 4 pixels, not 30x20 = 600"),
        ({"size": [30, 20], "counts": ""}, "counts cover 0 pixels, not 30x20 = 600"),
        ({"size": [30, 20], "counts": b"x"}, "is not compressed RLE with str counts"),
        ({"size": [20, 30], "counts": good["counts"]}, "mask size [20, 30] != image [30, 20]"),
        ({"counts": good["counts"]}, "size None is not [height, width]"),
        (5, "is not an RLE object (int)"),
    ]
    # one batch: good ones between bad ones keep their verdict
    batch = [good] + [rle for rle, _ in cases] + [good]
    assert rle_problems(batch, (30, 20)) == [None] + [want for _, want in cases] + [None]
    assert rle_problem(cases[0][0], (30, 20)) == cases[0][1]
