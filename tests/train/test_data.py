"""train/data.py: channels per --input, missing channels, empty images, aligned augmentation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.errors import UserError
from clutterkit.train.data import SegmentationDataset, collate, normalise_depth


@pytest.mark.parametrize(("kind", "channels"), [("rgb", 3), ("fused", 3), ("depth", 1),
                                                ("rgbd", 4)])
def test_input_kinds_give_their_channels(shapes_dataset, kind, channels):
    ds = SegmentationDataset(shapes_dataset, "train", input_kind=kind, input_size=48)
    sample = ds[0]
    image, target = sample["image"], sample["target"]
    assert image.shape == (channels, 48, 48) and image.dtype == torch.float32
    assert 0.0 <= float(image.min()) and float(image.max()) <= 1.0
    n = len(target["labels"])
    assert n > 0 and target["masks"].shape == (n, 48, 48) and target["masks"].dtype == torch.uint8
    boxes = target["boxes"]
    assert boxes.shape == (n, 4) and bool((boxes[:, 2:] > boxes[:, :2]).all())
    for box, mask in zip(boxes, target["masks"], strict=True):  # boxes are the masks' xyxy
        ys, xs = torch.nonzero(mask, as_tuple=True)
        assert box.tolist() == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
    assert set(target["labels"].tolist()) <= {1, 2} and target["image_id"].item() == 1


def test_depth_channel_is_near_objects_far_table(shapes_dataset):
    ds = SegmentationDataset(shapes_dataset, "train", input_kind="rgbd")
    sample = ds[0]
    depth = sample["image"][3]
    union = sample["target"]["masks"].amax(0).bool()
    assert float(depth[union].max()) == 0.0 and float(depth[~union].min()) == 1.0
    assert normalise_depth(np.zeros((4, 4), np.uint16)).max() == 0.0


@pytest.mark.parametrize("kind", ["fused", "depth", "rgbd"])
def test_missing_channel_is_a_clear_error(rgb_only_dataset, kind):
    with pytest.raises(UserError, match=f"--input {kind}: dataset .* has no"):
        SegmentationDataset(rgb_only_dataset, "train", input_kind=kind)


def test_cli_input_errors_exit_2(rgb_only_dataset, tmp_path):
    runner = CliRunner()
    for kind, text in (("fused", "no 'fused' channel"), ("rgbx", "--input")):
        result = runner.invoke(app, ["train", "maskrcnn", "--data", str(rgb_only_dataset),
                                     "--out", str(tmp_path / kind), "--input", kind,
                                     "--device", "cpu"])
        assert result.exit_code == 2 and text in result.output, result.output
        assert "Traceback" not in result.output


def test_empty_image_gives_empty_targets(shapes_dataset):
    ds = SegmentationDataset(shapes_dataset, "train", input_size=32)
    target = ds[len(ds) - 1]["target"]  # the fixture's last train image has no instances
    assert target["boxes"].shape == (0, 4) and target["masks"].shape == (0, 32, 32)
    images, targets = collate([ds[0], ds[len(ds) - 1]])
    assert len(images) == 2 and len(targets[1]["labels"]) == 0


def test_flip_moves_masks_with_the_image(shapes_dataset):
    plain = SegmentationDataset(shapes_dataset, "train", input_kind="rgbd")
    flipped = SegmentationDataset(shapes_dataset, "train", input_kind="rgbd", augment="flip")
    changed = 0
    for epoch in range(6):
        flipped.set_epoch(epoch)
        a, b = plain[0], flipped[0]
        if torch.equal(a["image"], b["image"]):
            continue
        changed += 1
        assert torch.equal(a["image"].flip(-1), b["image"])
        assert torch.equal(a["target"]["masks"].flip(-1), b["target"]["masks"])
    assert 0 < changed < 6


def test_thesis_augmentation_is_aligned_and_reproducible(shapes_dataset):
    ds = SegmentationDataset(shapes_dataset, "train", input_kind="rgbd", augment="thesis",
                             seed=3)
    plain = SegmentationDataset(shapes_dataset, "train", input_kind="rgbd")
    changed = 0
    for epoch in range(6):
        ds.set_epoch(epoch)
        first, again = ds[1], ds[1]
        assert torch.equal(first["image"], again["image"])  # same (seed, epoch, index)
        if not torch.equal(first["image"], plain[1]["image"]):
            changed += 1
        depth = first["image"][3]
        masks = first["target"]["masks"].bool()
        # depth and masks follow the same geometry: object pixels are the nearest (0)
        for mask in masks:
            assert float(depth[mask].max()) == 0.0
        assert first["target"]["boxes"].shape[0] == masks.shape[0]
    assert changed >= 2  # applied with probability 2/3


def test_input_specs_travel_from_dataset_to_checkpoint_meta(shapes_dataset):
    from clutterkit.train.data import (
        INPUT_SPECS,
        InputSpec,
        as_input_spec,
        checkpoint_input_spec,
    )

    ds = SegmentationDataset(shapes_dataset, "train", input_kind="fused")
    spec = ds.input_spec
    assert spec is INPUT_SPECS["fused"] and spec.num_channels == ds[0]["image"].shape[0] == 3
    assert spec.mean != INPUT_SPECS["rgb"].mean  # F-RGBD is not normalised with ImageNet's
    assert InputSpec.from_dict(spec.to_dict()) == spec
    assert checkpoint_input_spec({"input_spec": spec.to_dict(), "input": "rgb"}) == spec
    assert checkpoint_input_spec({"input": "rgbd"}) is INPUT_SPECS["rgbd"]  # older checkpoints
    assert as_input_spec("depth") is INPUT_SPECS["depth"] and as_input_spec(4).kind == "rgbd"
    with pytest.raises(ValueError, match="channel count"):
        as_input_spec(6)
    with pytest.raises(UserError, match="one entry per channel"):
        InputSpec.from_dict({**spec.to_dict(), "std": [0.2]})
