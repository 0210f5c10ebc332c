"""train/models/maskrcnn.py: backbones, 4-channel input, output contract, --weights loading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torchvision
from torch import nn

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


@pytest.mark.parametrize("norm", [False, True])
def test_box_head_convs_build_a_conv_box_head_that_trains(tiny_model, norm):
    torch.manual_seed(0)
    model = BUILDERS["maskrcnn"](3, 3, {**tiny_model, "box_head_convs": 2, "head_norm": norm,
                                        "box_representation_size": 32})
    convs = [m for m in model.roi_heads.box_head.modules() if isinstance(m, nn.Conv2d)]
    assert len(convs) == 2 and all(c.out_channels == c.in_channels == 64 for c in convs)
    assert any(isinstance(m, nn.BatchNorm2d)
               for m in model.roi_heads.box_head.modules()) == norm
    assert model.roi_heads.box_predictor.cls_score.in_features == 32
    model.train()
    mask = torch.zeros(1, 64, 64, dtype=torch.uint8)
    mask[0, 10:40, 20:30] = 1
    target = {"boxes": torch.tensor([[20.0, 10.0, 30.0, 40.0]]), "labels": torch.tensor([2]),
              "masks": mask}
    losses = model([torch.rand(3, 64, 64), torch.rand(3, 64, 64)], [target, target])
    sum(losses.values()).backward()
    assert convs[0].weight.grad.abs().sum() > 0  # the classifier and box losses reach it
    plain = BUILDERS["maskrcnn"](3, 3, tiny_model).roi_heads.box_head
    assert not any(isinstance(m, nn.Conv2d) for m in plain.modules())  # default: two FC
    with pytest.raises(UserError, match="box_head_convs"):
        BUILDERS["maskrcnn"](3, 3, {"variant": "v2", "box_head_convs": 4})


@pytest.mark.parametrize("pixels", [False, True])
def test_mask_head_dilation_widens_what_each_mask_cell_sees(tiny_model, pixels):
    torch.manual_seed(0)

    def reach(dilation: int) -> int:
        """How many RoI cells right of a changed feature cell the mask head's convs respond."""
        model = BUILDERS["maskrcnn"](3, 3, {**tiny_model, "mask_pixels": pixels,
                                            "mask_head_dilation": dilation}).eval()
        convs = model.roi_heads.mask_head
        convs = convs.features if pixels else convs
        assert all(m.dilation == (dilation, dilation) and m.padding == (dilation, dilation)
                   for m in convs.modules() if isinstance(m, nn.Conv2d))
        x = torch.rand(1, 64, 14, 14)
        moved = x.clone()
        moved[0, :, 7, 0] += 10.0
        with torch.no_grad():
            changed = (convs(moved) - convs(x)).abs().amax(dim=(0, 1))[7] > 0
        return int(changed.nonzero().max())

    assert reach(1) == 1 * tiny_model["mask_head_convs"]   # each 3x3 conv: 1 cell each way
    assert reach(2) == 2 * tiny_model["mask_head_convs"]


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


def test_neighbour_weight_adds_the_bce_of_other_instances_pixels_in_the_roi(tiny_model):
    from torchvision.models.detection import roi_heads

    from clutterkit.train.models.maskrcnn import neighbour_weighted_mask_loss

    masks = torch.zeros(2, 16, 16, dtype=torch.uint8)
    masks[0, 2:14, 2:8] = 1                    # the RoI's own cutting, left half
    masks[1, 2:14, 8:14] = 1                   # a neighbour inside the same box, right half
    box, labels, matched = [torch.tensor([[0.0, 0.0, 16.0, 16.0]])], [torch.tensor([1, 1])], \
        [torch.tensor([0])]
    args = (box, [masks], labels, matched)
    both = torch.where(masks.amax(0) > 0, 20.0, -20.0)[None, None].expand(1, 2, 16, 16)
    own = torch.where(masks[0] > 0, 20.0, -20.0)[None, None].expand(1, 2, 16, 16)
    for logits in (both, own, torch.zeros(1, 2, 16, 16)):  # weight 0: torchvision's loss
        assert float(neighbour_weighted_mask_loss(logits, *args, 0.0)) == pytest.approx(
            float(roi_heads.maskrcnn_loss(logits, *args)), rel=1e-6)
    plain = float(neighbour_weighted_mask_loss(both, *args, 0.0))
    weighted = float(neighbour_weighted_mask_loss(both, *args, 4.0))
    # nearly all of the error is on the neighbour's 6 x 12 px, which count 1 + 4 times (less
    # at its soft RoIAlign edges)
    assert plain > 5 and 3.5 * plain < weighted < 5 * plain
    # the own mask alone: only the soft edge cells (RoIAlign targets near 0.5) still cost
    assert float(neighbour_weighted_mask_loss(own, *args, 4.0)) < 0.5 * plain
    torch.manual_seed(0)
    model = BUILDERS["maskrcnn"](2, 3, {**tiny_model, "mask_neighbour_weight": 4.0}).train()
    target = {"boxes": torch.tensor([[20.0, 10.0, 30.0, 40.0], [28.0, 10.0, 40.0, 40.0]]),
              "labels": torch.tensor([1, 1]), "masks": torch.zeros(2, 64, 64, dtype=torch.uint8)}
    target["masks"][0, 10:40, 20:28] = 1
    target["masks"][1, 10:40, 28:40] = 1
    losses = model([torch.rand(3, 64, 64)], [target])
    assert torch.isfinite(losses["loss_mask"]) and losses["loss_mask"].item() > 0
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


def test_mask_pixels_head_reads_the_rois_own_pixels(tiny_model):
    torch.manual_seed(0)
    model = BUILDERS["maskrcnn"](3, 3, {**tiny_model, "mask_pixels": True}).eval()
    pool, head = model.roi_heads.mask_roi_pool, model.roi_heads.mask_head
    features = {k: torch.rand(1, 64, 64 // s, 64 // s) for k, s in
                zip(["0", "1", "2", "3"], [4, 8, 16, 32], strict=True)}
    box = [torch.tensor([[16.0, 16.0, 48.0, 48.0]])]

    def logits(batch):
        pool.batch = batch
        with torch.no_grad():
            return head(pool(features, box, [(64, 64)]))

    image = torch.rand(1, 3, 64, 64)
    base = logits(image)
    assert base.shape == (1, 3, 28, 28)                 # K classes at 2 × mask_roi_size
    outside, inside = image.clone(), image.clone()
    outside[..., :10, :] = 0.0
    inside[..., 30:34, 30:34] = 5.0
    assert torch.equal(logits(outside), base)         # pixels outside the RoI: no effect
    assert not torch.allclose(logits(inside), base)   # inside: the mask follows them
    model.train()
    mask = torch.zeros(1, 64, 64, dtype=torch.uint8)
    mask[0, 8:56, 30:34] = 1
    target = {"boxes": torch.tensor([[30.0, 8.0, 34.0, 56.0]]), "labels": torch.tensor([2]),
              "masks": mask}
    losses = model([torch.rand(3, 64, 64)], [target])
    assert 0.6 < losses["loss_mask"].item() < 0.8          # starts near p = 0.5 (BCE 0.69)
    sum(losses.values()).backward()
    assert head.fuse[0].weight.grad[:, -3:].abs().sum() > 0          # the pixel channels learn
    with pytest.raises(UserError, match="mask_pixels"):
        BUILDERS["maskrcnn"](4, 3, {"variant": "v2", "mask_pixels": True})


def test_mask_pixels_head_takes_an_image_without_detections(tiny_model):
    # torch's pixel_unshuffle returns an empty batch's shape unchanged: predicting an image
    # where nothing scored above the threshold crashed the pixel mask head
    model = BUILDERS["maskrcnn"](3, 3, {**tiny_model, "mask_pixels": True}).eval()
    pool, head = model.roi_heads.mask_roi_pool, model.roi_heads.mask_head
    features = {k: torch.rand(1, 64, 64 // s, 64 // s) for k, s in
                zip(["0", "1", "2", "3"], [4, 8, 16, 32], strict=True)}
    pool.batch = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        assert head(pool(features, [torch.zeros(0, 4)], [(64, 64)])).shape == (0, 3, 28, 28)
    model.roi_heads.score_thresh = 1.0                # no detection survives
    with torch.no_grad():
        (out,) = model([torch.rand(3, 64, 64)])
    assert out["masks"].shape == (0, 1, 64, 64)


def test_input_stride_pools_what_the_backbone_sees_and_keeps_input_pixels(tiny_model):
    torch.manual_seed(0)
    model = BUILDERS["maskrcnn"](2, 3, {**tiny_model, "input_stride": 2, "mask_pixels": True,
                                        "box_score_thresh": 0.0}).eval()
    seen = []
    model.backbone.body.register_forward_hook(lambda m, args, out: seen.append(
        (tuple(args[0].shape), tuple(out["0"].shape))))
    with torch.no_grad():
        det = model([torch.rand(3, 80, 96)])[0]
    assert seen == [((1, 3, 64, 64), (1, 64, 16, 16))]  # padded to 128, pooled to 64: stride 8
    assert det["masks"].shape[-2:] == (80, 96) and float(det["boxes"][:, 2].max()) <= 96
    assert model.roi_heads.mask_roi_pool.batch.shape == (1, 3, 128, 128)  # the pixels: native


@pytest.mark.parametrize("pixels", [False, True])
def test_mask_threshold_moves_the_models_half_point_and_leaves_training_alone(tiny_model,
                                                                              pixels):
    image = torch.rand(3, 64, 64)
    target = {"boxes": torch.tensor([[10.0, 8.0, 40.0, 56.0]]), "labels": torch.tensor([1]),
              "masks": torch.zeros(1, 64, 64, dtype=torch.uint8)}
    models = {}
    for t in (0.5, 0.3):
        torch.manual_seed(0)
        models[t] = BUILDERS["maskrcnn"](2, 3, {**tiny_model, "mask_pixels": pixels,
                                                "box_score_thresh": 0.0, "mask_threshold": t})
    assert models[0.5].state_dict().keys() == models[0.3].state_dict().keys()  # a hook, no keys
    for model in models.values():
        model.train()
    torch.manual_seed(1)
    base = models[0.5]([image], [target])
    torch.manual_seed(1)
    shifted = models[0.3]([image], [target])
    assert base["loss_mask"].item() == shifted["loss_mask"].item()       # training unchanged
    outs = {}
    for t, model in models.items():
        with torch.no_grad():
            outs[t] = model.eval()([image])[0]["masks"]
    assert outs[0.5].shape == outs[0.3].shape and len(outs[0.5]) > 0
    # the head's M x M masks: p' > 0.5 exactly where p > 0.3; pasted into the image (the
    # probabilities resampled) the two agree up to edge pixels
    heads = {t: m.roi_heads for t, m in models.items()}
    x = torch.randn(2, 64 + (12 if pixels else 0), 14, 14)
    with torch.no_grad():
        cells = {t: h.mask_predictor(h.mask_head(x)).sigmoid() for t, h in heads.items()}
    assert torch.equal(cells[0.3] > 0.5, cells[0.5] > 0.3)
    assert ((outs[0.3] > 0.5) == (outs[0.5] > 0.3)).float().mean() > 0.99
    assert (outs[0.3] >= outs[0.5]).all() and (outs[0.3] > outs[0.5]).any()
    for bad in (0.0, 1.0):
        with pytest.raises(UserError, match="mask_threshold"):
            BUILDERS["maskrcnn"](2, 3, {**tiny_model, "mask_threshold": bad})


@pytest.fixture(scope="module")
def cutting_images(tmp_path_factory) -> Path:
    """Six 256-px plant composites (train split): cuttings with 2–3 px stems."""
    from typer.testing import CliRunner

    from clutterkit.cli import app

    root = tmp_path_factory.mktemp("cuttings") / "D"
    result = CliRunner().invoke(app, ["synth", "plants", "--out", str(root), "--num", "6",
                                      "--seed", "3", "--set", "size=[256,256]", "--set",
                                      "splits=[1,0,0]", "--workers", "1", "--quiet"])
    assert result.exit_code == 0, result.output
    return root


MASK_HEAD_STEPS = 300
"""Adam steps of the mask head alone in the learning test below (about 10 s at one thread)."""


@pytest.mark.learning
def test_mask_pixels_learn_a_cuttings_thin_mask_where_fpn_features_alone_do_not(
        cutting_images, tiny_model, expect, learning_seed, test_threads):
    """The mask head alone (backbone frozen at its random init, GT boxes as the RoIs) learns
    the cuttings' masks from the RoI's pixels. Median mask IoU on its 6 training images after
    300 steps, measured: 0.53–0.66 with ``mask_pixels`` over 6 cells of
    ``tests/cpu_matrix.py`` (seed 2 lowest: 0.53–0.57), 0.18 with no learning (null cell);
    torchvision's head on the same features 0.34–0.44 (seeds 0–2, 300 or 600 steps). The bound
    0.48 lies between the worst learning cell and the best head without pixels."""
    from torchvision.models.detection.roi_heads import paste_masks_in_image, project_masks_on_boxes

    from clutterkit.train.data import SegmentationDataset

    torch.set_num_threads(test_threads)
    torch.manual_seed(learning_seed)
    data = SegmentationDataset(cutting_images, "train")
    model = BUILDERS["maskrcnn"](data.num_classes, 3, {**tiny_model, "mask_pixels": True,
                                                       "shared_heads": True}).eval()
    rois = []
    with torch.no_grad():
        for sample in (data[i] for i in range(len(data))):
            batch, _ = model.transform([sample["image"]])
            features = model.backbone(batch.tensors)
            rois.append((model.roi_heads.mask_roi_pool(features, [sample["target"]["boxes"]],
                                                       batch.image_sizes), sample["target"]))
    head = nn.Sequential(model.roi_heads.mask_head, model.roi_heads.mask_predictor).train()
    optimizer = torch.optim.Adam(head.parameters(), lr=3e-3)
    for step in range(MASK_HEAD_STEPS):
        pooled, target = rois[step % len(rois)]
        logits = head(pooled)[:, 0]
        wanted = project_masks_on_boxes(target["masks"], target["boxes"],
                                        torch.arange(len(logits)), logits.shape[-1])
        loss = nn.functional.binary_cross_entropy_with_logits(logits, wanted)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    head.eval()
    ious = []
    with torch.no_grad():
        for pooled, target in rois:
            probs = head(pooled)[:, :1].sigmoid()
            masks = paste_masks_in_image(probs, target["boxes"], target["masks"].shape[-2:])[:, 0]
            found, truth = masks > 0.5, target["masks"].bool()
            ious += ((found & truth).flatten(1).sum(1)
                     / (found | truth).flatten(1).sum(1).clamp(min=1)).tolist()
    expect("median mask IoU, GT boxes", float(np.median(ious)), above=0.48)
