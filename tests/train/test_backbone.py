"""train/models/backbone.py: the one backbone builder, first-conv adaptation, torchvision weights
by enum name (from a torch cache the test fills itself: no download) or by file, the offline
error, and every model taking ``backbone_weights``."""

from __future__ import annotations

import os
import urllib.error
from urllib.parse import urlparse

import pytest
import torch
import torchvision

from clutterkit.errors import UserError
from clutterkit.train.data import INPUT_SPECS, InputSpec
from clutterkit.train.models import BUILDERS
from clutterkit.train.models.backbone import (
    adapt_conv_weight,
    build_backbone,
    first_conv,
)

SIX = InputSpec("six", ("r", "g", "b", "fr", "fg", "fb"), (0.5,) * 6, (0.25,) * 6, 3)
"""A 6-channel input (RGB then another image): only the first three are colour for the conv."""


@pytest.fixture
def torch_cache(tmp_path, monkeypatch):
    """An empty TORCH_HOME; returns its checkpoints folder (torch.hub.get_dir()/checkpoints)."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    folder = tmp_path / "torch" / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    return folder


def cache_file(folder, weights) -> str:
    """Where torchvision looks for ``weights`` in the cache: the file name of its URL."""
    return str(folder / os.path.basename(urlparse(weights.url).path))


@pytest.fixture
def resnet18_in_cache(torch_cache):
    """A random resnet18 state dict saved as torchvision's IMAGENET1K_V1 file in the cache."""
    torch.manual_seed(7)
    state = torchvision.models.resnet18(weights=None).state_dict()
    torch.save(state, cache_file(torch_cache, torchvision.models.ResNet18_Weights.IMAGENET1K_V1))
    return state


@pytest.mark.parametrize("kind", ["depth", "rgb", "rgbd", "six"])
def test_first_conv_takes_the_spec_channels_and_runs(kind):
    spec = SIX if kind == "six" else INPUT_SPECS[kind]
    backbone = build_backbone("resnet18", spec, fpn_channels=32, returned_layers=[2, 3, 4])
    assert first_conv(backbone).in_channels == spec.num_channels
    levels = backbone(torch.rand(1, spec.num_channels, 64, 64))
    assert [tuple(v.shape) for v in levels.values()] == [(1, 32, 8, 8), (1, 32, 4, 4),
                                                          (1, 32, 2, 2), (1, 32, 1, 1)]


def test_enum_weights_load_from_the_cache_and_extra_channels_get_the_colour_mean(
        resnet18_in_cache):
    colour = resnet18_in_cache["conv1.weight"]
    for spec in (INPUT_SPECS["rgb"], INPUT_SPECS["rgbd"], SIX, INPUT_SPECS["depth"]):
        backbone = build_backbone("resnet18", spec, weights="IMAGENET1K_V1")
        conv = first_conv(backbone).weight
        assert torch.equal(backbone.body.layer1[0].conv1.weight,
                           resnet18_in_cache["layer1.0.conv1.weight"])
        keep = spec.colour_channels
        assert torch.equal(conv[:, :keep], colour[:, :keep])
        for extra in range(keep, spec.num_channels):
            assert torch.allclose(conv[:, extra], colour.mean(1))
    # the enum may carry its class name
    named = build_backbone("resnet18", INPUT_SPECS["rgb"], weights="ResNet18_Weights.IMAGENET1K_V1")
    assert torch.equal(first_conv(named).weight, colour)


def test_offline_error_names_the_file_and_the_cache_folder(torch_cache, monkeypatch):
    def offline(*args, **kwargs):
        raise urllib.error.URLError("no network")

    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    with pytest.raises(UserError) as err:
        build_backbone("resnet18", INPUT_SPECS["rgb"], weights="IMAGENET1K_V1")
    message = str(err.value)
    assert "\n" not in message and "resnet18-f37072fd.pth" in message
    assert str(torch_cache) in message and "model.backbone_weights" in message
    with pytest.raises(UserError, match="valid: DEFAULT, IMAGENET1K_V1"):
        build_backbone("resnet18", INPUT_SPECS["rgb"], weights="IMAGENET9K")


def test_file_weights_and_bad_files(tmp_path):
    torch.manual_seed(3)
    state = torchvision.models.resnet34(weights=None).state_dict()
    path = tmp_path / "r34.pth"
    torch.save({"model": state}, path)
    backbone = build_backbone("resnet34", INPUT_SPECS["rgb"], weights=str(path))
    assert torch.equal(first_conv(backbone).weight, state["conv1.weight"])
    with pytest.raises(UserError, match="not a resnet18 state dict"):
        build_backbone("resnet18", INPUT_SPECS["rgb"], weights=str(path))
    with pytest.raises(UserError, match="no such file"):
        build_backbone("resnet18", INPUT_SPECS["rgb"], weights=str(tmp_path / "missing.pth"))


def test_trainable_layers_and_mobilenet():
    frozen = build_backbone("resnet18", INPUT_SPECS["rgb"], trainable_layers=2)
    assert not any(p.requires_grad for p in frozen.body.layer2.parameters())
    assert all(p.requires_grad for p in frozen.body.layer3.parameters())
    mobile = build_backbone("mobilenet_v3_large", INPUT_SPECS["rgbd"], fpn_channels=32)
    assert first_conv(mobile).in_channels == 4
    assert len(mobile(torch.rand(1, 4, 64, 64))) == 3  # two stages + the max-pool level


def test_adapt_conv_weight_copies_colour_and_averages_the_rest():
    weight = torch.randn(8, 3, 3, 3)
    out = adapt_conv_weight(weight, 4, 3)
    assert torch.equal(out[:, :3], weight) and torch.allclose(out[:, 3], weight.mean(1))
    assert torch.allclose(adapt_conv_weight(weight, 1, 0)[:, 0], weight.mean(1))


@pytest.mark.parametrize("name, config", [
    ("maskrcnn", {"backbone": "resnet18", "fpn_channels": 32}),
    ("yolact", {"backbone": "resnet18", "fpn_channels": 32, "num_prototypes": 4,
                "input_size": 64, "anchor_sizes": [8, 16, 32, 64, 128], "dcn": False}),
    ("adaptis", {"backbone": "resnet18", "fpn_channels": 32, "feature_channels": 16})])
def test_every_model_takes_backbone_weights(name, config, resnet18_in_cache, tmp_path):
    path = tmp_path / "resnet18.pth"
    torch.save(resnet18_in_cache, path)
    for source in ("IMAGENET1K_V1", str(path)):
        model = BUILDERS[name](2, INPUT_SPECS["rgbd"], {**config, "backbone_weights": source})
        body = model.backbone.fpn.body if name == "adaptis" else model.backbone.body
        assert torch.equal(body.layer4[1].conv2.weight, resnet18_in_cache["layer4.1.conv2.weight"])
        assert torch.equal(body.conv1.weight[:, :3], resnet18_in_cache["conv1.weight"])
        assert model.input_spec == INPUT_SPECS["rgbd"]


def test_maskrcnn_coco_weights_reinitialise_the_class_heads(torch_cache):
    from torchvision.models.detection import MaskRCNN_ResNet50_FPN_Weights

    torch.manual_seed(5)
    coco = torchvision.models.detection.maskrcnn_resnet50_fpn(weights=None,
                                                              weights_backbone=None).state_dict()
    torch.save(coco, cache_file(torch_cache, MaskRCNN_ResNet50_FPN_Weights.COCO_V1))
    model = BUILDERS["maskrcnn"](3, INPUT_SPECS["fused"], {"weights": "COCO_V1"})
    own = model.state_dict()
    assert torch.equal(own["roi_heads.box_head.fc6.weight"], coco["roi_heads.box_head.fc6.weight"])
    assert torch.equal(own["backbone.fpn.layer_blocks.0.0.weight"],
                       coco["backbone.fpn.layer_blocks.0.0.weight"])
    assert own["roi_heads.box_predictor.cls_score.weight"].shape[0] == 3  # dataset classes
    assert own["roi_heads.mask_predictor.mask_fcn_logits.weight"].shape[0] == 3
    assert model.transform.image_mean == list(INPUT_SPECS["fused"].mean)
    with pytest.raises(UserError, match="resnet50 backbone"):
        BUILDERS["maskrcnn"](3, INPUT_SPECS["rgb"], {"weights": "COCO_V1", "backbone": "resnet18"})
