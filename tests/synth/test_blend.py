"""Blending, truncation and distractors change pixels, never labels."""

import cv2
import numpy as np
import pytest

from clutterkit.dataset import Dataset
from clutterkit.errors import UserError
from clutterkit.synth.blend import (
    BLEND_MODES,
    Blend,
    BlendConfig,
    blend_kernel,
    paste,
    truncated_position,
)
from clutterkit.synth.cuttings import Cutout, clip_cutout
from clutterkit.synth.plants import SINGULARIZED, TARGET, build_generator
from clutterkit.synth.runner import RunOptions, run

BASE = ["size=[160,160]", "instances=[3,5]", "complex_fraction=0.5"]
ONLY = {mode: [f"blend.{m}={1.0 if m == mode else 0.0}" for m in BLEND_MODES]
        for mode in BLEND_MODES}


def sample(sets, index=0):
    gen = build_generator(None, BASE + sets)
    plan = gen.plan(4, 0)
    return gen.generate(index, np.random.default_rng([0, index]), plan[index])


def masks_of(s):
    return [(i.category_id, i.visible, i.amodal, i.fields["occluded_by"]) for i in s.instances]


def near(masks, radius):
    """Pixels within ``radius`` px (a square) of any mask: bool (H, W)."""
    union = np.zeros(masks[0].shape, np.uint8)
    for m in masks:
        union |= m.view(np.uint8)
    size = 2 * radius + 1
    return cv2.dilate(union, np.ones((size, size), np.uint8)).astype(bool)


@pytest.mark.parametrize("mode", BLEND_MODES)
@pytest.mark.parametrize("index", [0, 1])
def test_every_blend_mode_keeps_masks_exact(mode, index):
    hard = sample([], index)
    blended = sample(ONLY[mode], index)
    assert len(blended.instances) == len(hard.instances)
    for (ca, va, aa, oa), (cb, vb, ab, ob) in zip(masks_of(hard), masks_of(blended), strict=True):
        assert ca == cb and oa == ob
        assert np.array_equal(va, vb) and np.array_equal(aa, ab)
    assert all(i.fields.get("blend", "none") == mode for i in blended.instances)
    assert hard.fields == blended.fields
    changed = (hard.image != blended.image).any(axis=2)
    amodal = [i.amodal for i in hard.instances]
    if mode == "none":
        assert not changed.any()
    elif mode == "poisson":  # seamlessClone writes inside the masks and a 4-px ring
        assert changed.any() and not (changed & ~near(amodal, 4)).any()
    else:  # a blur reaches its kernel's radius (motion: up to 9 px at 640 -> 3 px here)
        assert changed.any() and not (changed & ~near(amodal, 5)).any()


def test_blend_weights_are_checked_and_mixed():
    with pytest.raises(UserError, match="at least one mode weight"):
        build_generator(None, ["blend.none=0"])
    s = sample(["blend.gaussian=1", "blend.poisson=1", "blend.none=1", "instances=[8,8]",
                "complex_fraction=0"])
    assert len({i.fields["blend"] for i in s.instances}) >= 2


def test_paste_modes_leave_the_far_image_alone():
    image = np.full((60, 60, 3), 90, np.uint8)
    mask = np.zeros((20, 20), bool)
    mask[4:16, 4:16] = True
    rgb = np.where(mask[..., None], np.uint8(200), np.uint8(0)).repeat(3, axis=2)
    cut = Cutout(rgb=rgb, mask=mask)
    for mode in BLEND_MODES:
        out = image.copy()
        blend = Blend(mode, 7, 30.0)
        paste(out, cut, 20, 20, blend, blend_kernel(blend, BlendConfig(), 1.0))
        placed = np.zeros((60, 60), bool)
        placed[20:40, 20:40] = mask
        assert (out[~near([placed], 4)] == 90).all()
        if mode in ("none", "gaussian", "box"):  # a flat instance: its core is exact
            assert (out[28:32, 28:32] == 200).all()


def test_truncated_position_meets_its_share():
    rng = np.random.default_rng(5)
    mask = np.zeros((30, 40), bool)
    cv2.ellipse(mask.view(np.uint8), (20, 15), (18, 12), 0, 0, 360, 1, -1)
    cut = Cutout(rgb=np.zeros((30, 40, 3), np.uint8), mask=mask)
    shares = []
    for _ in range(50):
        y, x = truncated_position(rng, cut, (100, 100), 0.4)
        clipped, yi, xi = clip_cutout(cut, y, x, (100, 100))
        assert 0 <= yi and 0 <= xi and yi + clipped.mask.shape[0] <= 100
        assert xi + clipped.mask.shape[1] <= 100
        assert clipped.outside_fraction <= 0.4 + 1e-9
        assert clipped.area == round((1 - clipped.outside_fraction) * cut.area)
        shares.append(clipped.outside_fraction)
    assert max(shares) > 0.25


def test_truncation_and_distractors_in_a_dataset(tmp_path):
    sets = BASE + ["truncation.rate=1.0", "truncation.max_fraction=0.5",
                   "distractors.count=[2,4]", "blend.gaussian=1", "blend.motion=1"]
    run(build_generator(None, sets), RunOptions(out=tmp_path / "d", num=6, seed=0,
                                                workers=1, progress=False))  # validates
    ds = Dataset(tmp_path / "d")
    truncated, grasps = 0, 0
    for split in ds.splits():
        data = ds.load(split)
        for image in data["images"]:
            assert 2 <= image["distractors"] <= 4
            assert 0.0 <= image["oos"]["bbox"] < 1.0
        for ann in data["annotations"]:
            assert 0.0 <= ann["truncation"] <= 0.5 + 1e-6
            truncated += ann["truncation"] > 0
            if ann["category_id"] in (TARGET, SINGULARIZED) and ann["grasp"]:
                cx, cy = ann["grasp"]["rect"][:2]
                assert 0 <= cx < 160 and 0 <= cy < 160
                grasps += 1
    assert truncated > 0
    card = (tmp_path / "d" / "card.md").read_text()
    assert "unannotated objects under the instances" in card
    assert "run across the image border" in card and "per-instance blending" in card


def test_distractors_do_not_change_labels():
    plain = sample([])
    cluttered = sample(["distractors.count=[3,3]"])
    for a, b in zip(masks_of(plain), masks_of(cluttered), strict=True):
        assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    assert cluttered.fields["distractors"] >= 1
    changed = (plain.image != cluttered.image).any(axis=2)
    visible = np.zeros(changed.shape, bool)
    for inst in plain.instances:
        visible |= inst.visible
    assert changed.any() and not (changed & visible).any()  # under the instances only
