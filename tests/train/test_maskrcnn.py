"""train/models/maskrcnn.py: backbones, 4-channel input, output contract, --weights loading."""

from __future__ import annotations

import pytest
import torch
import torchvision

from clutterkit.errors import UserError
from clutterkit.train.models import BUILDERS, model_module
from clutterkit.train.models.maskrcnn import Config, load_weights


def test_eval_output_follows_the_contract_at_input_size(tiny_model):
    torch.manual_seed(0)
    model = BUILDERS["maskrcnn"](3, 4, {**tiny_model, "box_score_thresh": 0.0}).eval()
    assert model.backbone.body.conv1.in_channels == 4
    with torch.no_grad():
        out = model([torch.rand(4, 48, 64), torch.rand(4, 64, 64)])
    assert len(out) == 2
    for det, (h, w) in zip(out, [(48, 64), (64, 64)], strict=True):
        n = len(det["scores"])
        assert n > 0 and det["boxes"].shape == (n, 4) and det["masks"].shape == (n, 1, h, w)
        assert float(det["boxes"][:, 2].max()) <= w and float(det["boxes"][:, 3].max()) <= h
        assert set(det["labels"].tolist()) <= {1, 2}


def test_anchor_config_reaches_the_rpn():
    model = BUILDERS["maskrcnn"](2, 3, {"backbone": "resnet18", "anchor_sizes": [48, 96, 192, 384, 768],
                                        "aspect_ratios": [0.333, 0.5, 1.0, 2.0, 3.0]})
    assert model.rpn.anchor_generator.sizes == ((48,), (96,), (192,), (384,), (768,))
    assert model.rpn.head.cls_logits.out_channels == 5  # five ratios per location
    mobile = BUILDERS["maskrcnn"](2, 3, {"backbone": "mobilenet_v3_large"})
    assert len(mobile.rpn.anchor_generator.sizes) == 3  # MobileNet FPN: 3 levels, all sizes


def test_v2_matches_torchvision_layout():
    ours = BUILDERS["maskrcnn"](91, 3, {"variant": "v2"}).state_dict()
    ref = torchvision.models.detection.maskrcnn_resnet50_fpn_v2(
        weights=None, weights_backbone=None).state_dict()
    assert ours.keys() == ref.keys()
    assert all(ours[k].shape == ref[k].shape for k in ref)


def test_weights_file_loads_backbone_and_reinitialises_heads(tmp_path, tiny_model):
    torch.manual_seed(1)
    source = BUILDERS["maskrcnn"](5, 3, tiny_model)  # "COCO" model: other class count
    path = tmp_path / "coco.pth"
    torch.save(source.state_dict(), path)
    torch.manual_seed(2)
    target = BUILDERS["maskrcnn"](3, 4, tiny_model)
    report = load_weights(target, path)
    src, dst = source.state_dict(), target.state_dict()
    assert torch.equal(dst["backbone.body.layer1.0.conv1.weight"], src["backbone.body.layer1.0.conv1.weight"])
    conv = dst["backbone.body.conv1.weight"]
    assert torch.equal(conv[:, :3], src["backbone.body.conv1.weight"])
    assert torch.allclose(conv[:, 3], src["backbone.body.conv1.weight"].mean(1))
    assert "roi_heads.box_predictor.cls_score.weight" in report["reinitialised"]
    assert dst["roi_heads.box_predictor.cls_score.weight"].shape[0] == 3
    bad = tmp_path / "bad.pth"
    torch.save({"model": {"x": torch.zeros(1)}}, bad)
    with pytest.raises(UserError, match="no parameter matches"):
        load_weights(target, bad)


def test_model_module_contract_and_errors():
    assert model_module("maskrcnn").Config is Config
    with pytest.raises(UserError, match="unknown model"):
        model_module("detr")
    with pytest.raises(UserError, match="v2 exists only"):
        BUILDERS["maskrcnn"](2, 3, {"variant": "v2", "backbone": "resnet18"})
    with pytest.raises(UserError, match="model.backbone"):
        BUILDERS["maskrcnn"](2, 3, {"backbone": "vgg"})


def test_shared_heads_give_every_class_one_box_and_one_mask(tiny_model):
    torch.manual_seed(0)
    model = BUILDERS["maskrcnn"](4, 3, {**tiny_model, "shared_heads": True,
                                        "box_score_thresh": 0.0})
    assert model.roi_heads.box_predictor.bbox_pred.out_features == 4
    assert model.roi_heads.mask_predictor.mask_fcn_logits.out_channels == 1
    features = torch.rand(5, 128)
    logits, deltas = model.roi_heads.box_predictor(features)
    assert logits.shape == (5, 4) and deltas.shape == (5, 16)
    assert torch.equal(deltas[:, 4:8], deltas[:, 12:16])
    masks = model.roi_heads.mask_predictor(torch.rand(2, 64, 7, 7))
    assert masks.shape == (2, 4, 14, 14) and torch.equal(masks[:, 1], masks[:, 3])
    model.train()  # torchvision's losses take the expanded outputs as they are
    mask = torch.zeros(1, 64, 64, dtype=torch.uint8)
    mask[0, 10:40, 20:30] = 1
    target = {"boxes": torch.tensor([[20.0, 10.0, 30.0, 40.0]]), "labels": torch.tensor([3]),
              "masks": mask}
    losses = model([torch.rand(3, 64, 64)], [target])
    assert all(torch.isfinite(v) for v in losses.values())
    sum(losses.values()).backward()
    assert model.roi_heads.mask_predictor.mask_fcn_logits.weight.grad.abs().sum() > 0
    with pytest.raises(UserError, match="shared_heads"):
        BUILDERS["maskrcnn"](4, 3, {"variant": "v2", "shared_heads": True})


def test_dice_mask_loss_scores_overlap_and_joins_the_training_loss(tiny_model):
    from clutterkit.train.models.maskrcnn import mask_dice_loss

    gt = torch.zeros(1, 16, 16)
    gt[0, 4:12, 6:8] = 1.0                     # a thin bar, an eighth of the box
    box = [torch.tensor([[0.0, 0.0, 16.0, 16.0]])]
    labels, matched = [torch.tensor([1])], [torch.tensor([0])]
    def loss(pred):  # logits of the bar's shape, ±20
        logits = torch.where(pred[:, None].expand(-1, 2, -1, -1) > 0, 20.0, -20.0)
        return float(mask_dice_loss(logits, box, [gt], labels, matched))

    half = gt.clone()
    half[0, 8:12] = 0
    # torchvision's RoIAlign targets are soft at the bar's edges: the exact bar is not 0
    assert loss(gt) < 0.35 < loss(half) < loss(torch.zeros_like(gt)) == pytest.approx(1, abs=0.1)
    torch.manual_seed(0)
    plain = BUILDERS["maskrcnn"](2, 3, dict(tiny_model)).train()
    torch.manual_seed(0)
    dice = BUILDERS["maskrcnn"](2, 3, {**tiny_model, "mask_dice_weight": 1.0}).train()
    mask = torch.zeros(1, 64, 64, dtype=torch.uint8)
    mask[0, 10:40, 20:24] = 1
    target = {"boxes": torch.tensor([[20.0, 10.0, 24.0, 40.0]]), "labels": torch.tensor([1]),
              "masks": mask}
    image = torch.rand(3, 64, 64)
    torch.manual_seed(1)
    without = plain([image], [target])["loss_mask"]
    torch.manual_seed(1)
    with_dice = dice([image], [target])["loss_mask"]
    assert with_dice.detach().item() > without.detach().item() + 0.3   # the Dice term of an untrained head
    from torchvision.models.detection import roi_heads

    assert roi_heads.maskrcnn_loss.__name__ == "maskrcnn_loss"  # restored after the call


def test_mask_roi_levels_pick_the_feature_maps_the_mask_head_reads(tiny_model):
    fine = BUILDERS["maskrcnn"](2, 3, {**tiny_model, "mask_roi_levels": [2]})
    assert fine.roi_heads.mask_roi_pool.featmap_names == ["0"]          # P2 only
    assert fine.roi_heads.box_roi_pool.featmap_names == ["0", "1", "2", "3"]
    default = BUILDERS["maskrcnn"](2, 3, tiny_model)
    assert default.roi_heads.mask_roi_pool.featmap_names == ["0", "1", "2", "3"]
    mask = torch.zeros(1, 64, 64, dtype=torch.uint8)
    mask[0, 8:56, 30:34] = 1
    target = {"boxes": torch.tensor([[30.0, 8.0, 34.0, 56.0]]), "labels": torch.tensor([1]),
              "masks": mask}
    losses = fine.train()([torch.rand(3, 64, 64)], [target])
    assert torch.isfinite(losses["loss_mask"])
    for bad in ([], [1, 2], [2, 2]):
        with pytest.raises(UserError, match="mask_roi_levels"):
            BUILDERS["maskrcnn"](2, 3, {**tiny_model, "mask_roi_levels": bad})
