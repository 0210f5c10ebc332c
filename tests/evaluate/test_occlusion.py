"""Dataset OoS statistics (seed 002 Table 1) on hand-made scenes with known overlap."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from clutterkit.dataset import Dataset, Instance, Sample
from clutterkit.evaluate.occlusion import SEED_TABLE1, occlusion_statistics

CATS = [{"id": 1, "name": "cutting", "supercategory": "x", "isthing": 1}]


@pytest.fixture()
def box(box_mask):
    """``box(y0, y1, x0, x1)`` → a bool 64 x 64 mask of that rectangle."""
    return functools.partial(box_mask, shape=(64, 64))


def make_split(write_dataset, box, root):
    """Three 64 x 64 'test' images: two overlapping squares, one square, none; their split."""
    top = box(10, 30, 10, 30)  # 20 x 20, on top
    under = box(20, 40, 20, 40)  # 20 x 20 amodal, a 10 x 10 corner hidden by `top`
    scenes = [
        ([Instance(1, top, top), Instance(1, under & ~top, under)], "normal"),
        ([Instance(1, box(0, 10, 0, 10), box(0, 10, 0, 10))], "none"),
        ([], "none"),
    ]
    samples = [Sample(np.zeros((64, 64, 3), np.uint8), instances, fields={"occlusion": level})
               for instances, level in scenes]
    return Dataset(write_dataset(root, samples, CATS, config={})).load("test")


def test_oos_by_hand(tmp_path, write_dataset, box):
    stats = occlusion_statistics(make_split(write_dataset, box, tmp_path))
    first = stats["per_image"][0]
    # Both boxes are 20 x 20 (the L-shaped visible part of `under` spans its full box) and
    # overlap on 10 x 10: OoS = 1 - (400 + 400 - 100) / 800 = 0.125, the same for amodal.
    assert first["bbox"] == pytest.approx(0.125)
    assert first["amodal"] == pytest.approx(0.125)
    # Hulls: the top square and the hull of the L (its box minus a triangle) overlap less.
    assert 0 < first["convex"] < first["bbox"]
    assert stats["per_image"][1]["bbox"] == 0.0  # one object
    assert stats["all_images"]["images"] == 3
    assert stats["all_images"]["bbox"] == pytest.approx(0.125 / 3)
    assert stats["multi_instance_images"]["images"] == 1
    assert stats["multi_instance_images"]["bbox"] == pytest.approx(0.125)
    assert stats["by_occlusion"]["normal"]["all_images"]["amodal"] == pytest.approx(0.125)
    assert stats["by_occlusion"]["none"]["all_images"]["bbox"] == 0.0
    assert stats["instances_per_image"] == {"mean": 1.0, "max": 2}
    assert stats["visible_fraction"]["mean"] == pytest.approx((1 + 0.75 + 1) / 3)
    assert [r["dataset"] for r in stats["seed_table1"]][:3] == [
        "COCO [28,29]", "Cityscapes [28,30]", "OC Human [15,28]"]
    assert SEED_TABLE1[-1]["bbox"] == 0.28


def test_without_amodal_masks_amodal_is_none(tmp_path, write_dataset, box):
    write_dataset(tmp_path, [Sample(
        np.zeros((64, 64, 3), np.uint8),
        [Instance(1, box(0, 10, 0, 10)), Instance(1, box(5, 20, 10, 20))])], CATS, config={})
    stats = occlusion_statistics(Dataset(tmp_path).load("test"))
    assert stats["all_images"]["amodal"] is None
    assert stats["per_image"][0]["occlusion"] == "unspecified"
