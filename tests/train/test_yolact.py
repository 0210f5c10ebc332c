"""YOLACT++ (train/models/yolact.py): learning on a tiny synthetic set, Fast NMS, the ++ switches,
COCO results, empty images, and a short run through the shared training engine."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from torchvision.ops import batched_nms

from clutterkit.errors import UserError
from clutterkit.train.models.backbone import first_conv
from clutterkit.train.models.yolact import (
    MaskIoUNet,
    ModulatedDeformConv2d,
    YolactConfig,
    build_yolact,
    decode_boxes,
    encode_boxes,
    fast_nms,
    make_anchors,
)

SIZE = 96
TINY = dict(backbone="resnet18", fpn_channels=64, num_prototypes=8, input_size=SIZE,
            anchor_sizes=(12.0, 24.0, 48.0, 96.0, 192.0), dcn=False)
"""A YOLACT small enough to train on CPU in seconds (ResNet-18, 64-ch FPN, k = 8, 96 px)."""


def shapes(num_images: int, seed: int) -> tuple[list[torch.Tensor], list[dict]]:
    """Images 3×96×96 in [0, 1] of noise with 3 non-overlapping shapes each: red ellipses
    (label 1) and blue rectangles (label 2); targets in torchvision's format."""
    rng = np.random.default_rng(seed)
    images, targets = [], []
    for _ in range(num_images):
        image = rng.uniform(0, 0.3, (SIZE, SIZE, 3)).astype(np.float32)
        taken = np.zeros((SIZE, SIZE), bool)
        masks, labels = [], []
        while len(masks) < 3:
            mask = np.zeros((SIZE, SIZE), np.uint8)
            label = int(rng.integers(1, 3))
            cx, cy = (int(v) for v in rng.integers(19, SIZE - 19, 2))
            a, b = (int(v) for v in rng.integers(8, 19, 2))
            if label == 1:
                cv2.ellipse(mask, (cx, cy), (a, b), float(rng.uniform(0, 180)), 0, 360, 1, -1)
            else:
                cv2.rectangle(mask, (cx - a, cy - b), (cx + a, cy + b), 1, -1)
            if (mask.astype(bool) & taken).any():
                continue
            taken |= mask.astype(bool)
            colour = (0.9, 0.3, 0.2) if label == 1 else (0.2, 0.4, 0.9)
            image[mask.astype(bool)] = colour
            masks.append(mask)
            labels.append(label)
        boxes = []
        for mask in masks:
            ys, xs = np.nonzero(mask)
            boxes.append([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
        images.append(torch.from_numpy(image).permute(2, 0, 1).contiguous())
        targets.append({"boxes": torch.tensor(boxes, dtype=torch.float32),
                        "labels": torch.tensor(labels, dtype=torch.int64),
                        "masks": torch.from_numpy(np.stack(masks))})
    return images, targets


def best_match_iou(outputs: list[dict], targets: list[dict], min_score: float) -> float:
    """Mean over GT instances of the best mask IoU among detections whose class score is
    ≥ min_score (the class confidence alone: re-scoring multiplies in a predicted IoU)."""
    ious = []
    for out, target in zip(outputs, targets, strict=True):
        pred = out["masks"][:, 0][out["class_scores"] >= min_score] > 0.5
        for gt in target["masks"].bool():
            if len(pred) == 0:
                ious.append(0.0)
                continue
            inter = (pred & gt).sum((1, 2)).float()
            union = (pred | gt).sum((1, 2)).float().clamp(min=1)
            ious.append(float((inter / union).max()))
    return float(np.mean(ious))


@pytest.fixture(scope="module")
def trained(test_threads, learning_seed):
    """A tiny YOLACT++ (re-scoring on) trained 45 SGD steps on 4 images; its loss history.

    Our own loop (SGD lr 0.01, momentum 0.9, weight decay 5e-4, clip 10), not the engine's: the
    engine gets its own short run below."""
    torch.set_num_threads(test_threads)
    torch.manual_seed(learning_seed)
    images, targets = shapes(4, seed=1)
    model = build_yolact(3, 3, YolactConfig(**TINY))
    optimizer = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9, weight_decay=5e-4)
    model.train()
    history = []
    for _ in range(45):
        losses = model(images, targets)
        loss = sum(losses.values())
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimizer.step()
        history.append({k: float(v.detach()) for k, v in losses.items()})
    model.eval()
    return model, images, targets, history


@pytest.mark.learning
def test_loss_falls_and_masks_overlap_gt(trained, expect):
    model, images, targets, history = trained
    assert set(history[0]) == {"loss_class", "loss_box", "loss_mask", "loss_semantic",
                               "loss_mask_iou"}
    first = np.mean([sum(h.values()) for h in history[:3]])
    last = np.mean([sum(h.values()) for h in history[-3:]])
    expect("loss last3/first3", last / first, below=0.25)
    expect("mask loss last3/first",
           np.mean([h["loss_mask"] for h in history[-3:]]) / history[0]["loss_mask"], below=0.5)
    with torch.no_grad():
        outputs = model(images)
    # a random box-cropped mask of a detection overlaps an object by IoU ≈ 0.05 at best
    expect("best-match mask IoU", best_match_iou(outputs, targets, min_score=0.3), above=0.5)
    for out, image in zip(outputs, images, strict=True):
        assert out["masks"].shape[1:] == (1, *image.shape[-2:])
        assert out["masks"].min() >= 0 and out["masks"].max() <= 1
        assert set(out["labels"].tolist()) <= {1, 2}
        assert torch.all(out["scores"][:-1] >= out["scores"][1:])


def test_outputs_follow_each_image_size(trained):
    model, images, _, _ = trained
    small = torch.nn.functional.interpolate(images[0][None], size=(60, 130), mode="bilinear")[0]
    with torch.no_grad():
        out = model([small])[0]
    assert out["masks"].shape[1:] == (1, 60, 130)
    assert (out["boxes"][:, 0::2] <= 130).all() and (out["boxes"][:, 1::2] <= 60).all()


def test_rescoring_scales_class_scores_by_predicted_iou(trained):
    model, images, _, _ = trained
    with torch.no_grad():
        out = model(images[:1])[0]
    assert len(out["scores"]) > 0
    ratio = out["scores"] / out["class_scores"]
    assert (ratio >= 0).all() and (ratio <= 1 + 1e-6).all()
    assert not torch.allclose(out["scores"], out["class_scores"])
    # switching the branch off returns the class scores themselves
    model.mask_iou, saved = None, model.mask_iou
    try:
        with torch.no_grad():
            plain = model(images[:1])[0]
    finally:
        model.mask_iou = saved
    assert torch.equal(plain["scores"], plain["class_scores"])


@pytest.mark.learning
def test_predictions_load_with_coco_loadres(trained, expect):
    model, images, targets, _ = trained
    gt = {"images": [], "annotations": [], "categories": [{"id": 7, "name": "ellipse"},
                                                           {"id": 9, "name": "rectangle"}],
          "info": {}, "licenses": []}
    label_to_cat = {1: 7, 2: 9}
    for k, target in enumerate(targets):
        gt["images"].append({"id": k + 1, "width": SIZE, "height": SIZE})
        for j, (mask, label) in enumerate(zip(target["masks"], target["labels"], strict=True)):
            rle = mask_utils.encode(np.asfortranarray(mask.numpy()))
            rle["counts"] = rle["counts"].decode()
            x0, y0, x1, y1 = target["boxes"][j].tolist()
            gt["annotations"].append({"id": len(gt["annotations"]) + 1, "image_id": k + 1,
                                      "category_id": label_to_cat[int(label)],
                                      "segmentation": rle, "area": float(mask.sum()),
                                      "bbox": [x0, y0, x1 - x0, y1 - y0], "iscrowd": 0})
    coco = COCO()
    coco.dataset = gt
    coco.createIndex()
    with torch.no_grad():
        outputs = model(images)
    results = []
    for k, out in enumerate(outputs):
        for box, label, score, mask in zip(out["boxes"], out["labels"], out["scores"],
                                           out["masks"], strict=True):
            rle = mask_utils.encode(np.asfortranarray((mask[0] > 0.5).numpy().astype(np.uint8)))
            rle["counts"] = rle["counts"].decode()
            x0, y0, x1, y1 = box.tolist()
            results.append({"image_id": k + 1, "category_id": label_to_cat[int(label)],
                            "score": float(score), "bbox": [x0, y0, x1 - x0, y1 - y0],
                            "segmentation": rle})
    loaded = coco.loadRes(results)
    assert len(loaded.getAnnIds()) == len(results) > 0
    from clutterkit.evaluate.coco import coco_eval

    metrics = coco_eval(gt, results, "segm")
    expect("segm AP50 (train images)", metrics["AP50"], above=0.3)


def test_empty_images_train_and_predict():
    torch.manual_seed(0)
    model = build_yolact(3, 3, YolactConfig(**TINY))
    images, targets = shapes(1, seed=2)
    empty_image = torch.rand(3, 70, 90)
    empty_target = {"boxes": torch.zeros((0, 4)), "labels": torch.zeros(0, dtype=torch.int64),
                    "masks": torch.zeros((0, 70, 90), dtype=torch.uint8)}
    model.train()
    losses = model([empty_image], [empty_target])  # no positives anywhere
    assert all(torch.isfinite(v) and float(v.detach()) == 0.0 for k, v in losses.items()
               if k not in ("loss_semantic", "loss_mask_iou"))
    # the re-scoring head still learns from the best-scoring anchors: their masks' IoU is 0
    assert float(losses["loss_mask_iou"].detach()) > 0.0
    sum(losses.values()).backward()
    losses = model(images + [empty_image], targets + [empty_target])
    assert all(torch.isfinite(v) for v in losses.values())
    sum(losses.values()).backward()
    model.eval()
    model.cfg.score_threshold = 1.0  # nothing passes: every image is empty
    with torch.no_grad():
        out = model([empty_image])[0]
    assert out["boxes"].shape == (0, 4) and out["masks"].shape == (0, 1, 70, 90)
    assert out["labels"].dtype == torch.int64


# ----------------------------------------------------------------------------- Fast NMS


def random_boxes(generator: torch.Generator, n: int, spread: float = 80.0) -> torch.Tensor:
    """n random xyxy boxes: corner uniform in [0, spread)², sides uniform in [10, 30)."""
    xy = torch.rand(n, 2, generator=generator) * spread
    wh = torch.rand(n, 2, generator=generator) * 20 + 10
    return torch.cat([xy, xy + wh], 1)


@pytest.mark.parametrize("seed", range(5))
def test_fast_nms_keeps_a_subset_of_greedy_nms(seed):
    generator = torch.Generator().manual_seed(seed)
    boxes = random_boxes(generator, 150, spread=40.0)  # crowded: chains of overlaps
    scores = torch.rand(150, generator=generator)
    labels = torch.randint(0, 3, (150,), generator=generator)
    fast = set(fast_nms(boxes, scores, labels, 0.5).tolist())
    greedy = set(batched_nms(boxes, scores, labels, 0.5).tolist())
    assert fast <= greedy
    assert len(fast) < len(greedy)  # some box was suppressed only by a suppressed box


def test_fast_nms_equals_greedy_without_chains():
    generator = torch.Generator().manual_seed(3)
    boxes, scores, labels = [], [], []
    for k in range(12):  # isolated clusters: one box and a shifted duplicate (IoU > 0.5)
        x, y = (k % 4) * 100.0, (k // 4) * 100.0
        boxes += [[x, y, x + 40, y + 40], [x + 3, y + 2, x + 42, y + 41]]
        scores += torch.rand(2, generator=generator).tolist()
        labels += [k % 2, k % 2]
    boxes, scores, labels = torch.tensor(boxes), torch.tensor(scores), torch.tensor(labels)
    fast = fast_nms(boxes, scores, labels, 0.5)
    greedy = batched_nms(boxes, scores, labels, 0.5)
    assert fast.tolist() == greedy.tolist()  # both sorted by descending score
    assert len(fast) == 12


def test_fast_nms_suppressed_boxes_still_suppress():
    # A ⊃ B overlap, B ⊃ C overlap, A and C apart: greedy keeps A and C, Fast NMS only A
    boxes = torch.tensor([[0.0, 0, 10, 10], [4, 0, 14, 10], [8, 0, 18, 10]])
    scores = torch.tensor([0.9, 0.8, 0.7])
    labels = torch.zeros(3, dtype=torch.int64)
    assert batched_nms(boxes, scores, labels, 0.4).tolist() == [0, 2]
    assert fast_nms(boxes, scores, labels, 0.4).tolist() == [0]
    other_class = torch.tensor([0, 1, 0])  # suppression never crosses classes
    assert sorted(fast_nms(boxes, scores, other_class, 0.4).tolist()) == [0, 1, 2]
    assert fast_nms(torch.zeros((0, 4)), torch.zeros(0), torch.zeros(0, dtype=torch.int64),
                    0.5).numel() == 0


def test_model_fast_and_greedy_nms_agree_on_subset(trained):
    model, images, _, _ = trained
    cfg = model.cfg
    with torch.no_grad():
        fast = model(images[:1])[0]
        cfg.nms = "greedy"
        try:
            greedy = model(images[:1])[0]
        finally:
            cfg.nms = "fast"
    assert 0 < len(fast["scores"]) <= len(greedy["scores"])
    # the best box of a class is never suppressed, by either
    assert fast["class_scores"].max() == greedy["class_scores"].max()


# ----------------------------------------------------------------------------- geometry


def test_anchors_three_scales_three_ratios_and_seed_ratios():
    cfg = YolactConfig(**TINY)
    sizes = [(12, 12), (6, 6), (3, 3), (2, 2), (1, 1)]
    anchors = make_anchors(sizes, SIZE, cfg.anchor_sizes, cfg.anchor_scales, cfg.anchor_ratios)
    assert anchors.shape == (sum(h * w for h, w in sizes) * 9, 4)
    first = anchors[:9]  # cell (0, 0) of P3: 3 scales × ratios 1, ½, 2, not all square
    assert torch.allclose(first[:, :2], torch.tensor([4.0, 4.0]).expand(9, 2))
    assert torch.allclose(first[:, 2] * first[:, 3], (12.0 * torch.tensor(
        cfg.anchor_scales)).repeat_interleave(3) ** 2)
    assert (first[:, 2] != first[:, 3]).sum() == 6
    seed = YolactConfig(**{**TINY, "anchor_ratios": (1.0, 0.5, 1 / 3, 2.0, 3.0),
                           "anchor_sizes": (48.0, 96.0, 192.0, 384.0)})
    model = build_yolact(2, 3, seed)
    assert model.head.cls.out_channels == 15 * 2  # 3 scales × 5 ratios, 1 thing + background
    assert len(model.backbone.fpn.extra_blocks.convs) == 1  # P3–P6 for four anchor sizes
    model.train()
    images, targets = shapes(1, seed=4)
    targets[0]["labels"] = torch.ones_like(targets[0]["labels"])
    assert all(torch.isfinite(v) for v in model(images, targets).values())


def test_box_coding_round_trip():
    generator = torch.Generator().manual_seed(0)
    anchors = torch.cat([torch.rand(50, 2, generator=generator) * 90,
                         torch.rand(50, 2, generator=generator) * 40 + 4], 1)
    gt = random_boxes(generator, 50)
    assert torch.allclose(decode_boxes(encode_boxes(gt, anchors), anchors), gt, atol=1e-3)


# ----------------------------------------------------------------------------- ++ switches


def count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_dcn_switch_adds_offset_convs_only():
    plain = build_yolact(3, 3, YolactConfig(**TINY))
    every = build_yolact(3, 3, YolactConfig(**{**TINY, "dcn": True, "dcn_interval": 1}))
    second = build_yolact(3, 3, YolactConfig(**{**TINY, "dcn": True, "dcn_interval": 2}))
    dcns = [m for m in every.modules() if isinstance(m, ModulatedDeformConv2d)]
    assert len(dcns) == 6  # ResNet-18 C3–C5: 2 blocks each
    assert len([m for m in second.modules() if isinstance(m, ModulatedDeformConv2d)]) == 3
    assert not any(isinstance(m, ModulatedDeformConv2d) for m in plain.modules())
    # each DCN adds its 3×3 offset/modulation conv: in·27·9 weights + 27 biases
    extra = sum(d.in_channels * 27 * 9 + 27 for d in dcns)
    assert count(every) - count(plain) == extra
    # zero-initialised offsets: the DCN samples the regular grid, modulated by sigmoid(0) = ½
    dcn = dcns[0]
    x = torch.randn(1, dcn.in_channels, 12, 12)
    plain_conv = torch.nn.functional.conv2d(x, dcn.weight, None, dcn.stride, dcn.padding)
    assert torch.allclose(dcn(x), 0.5 * plain_conv, atol=1e-4)


def test_rescoring_switch_adds_mask_iou_net():
    on = build_yolact(4, 3, YolactConfig(**TINY))
    off = build_yolact(4, 3, YolactConfig(**{**TINY, "rescoring": False}))
    assert off.mask_iou is None and isinstance(on.mask_iou, MaskIoUNet)
    widths = [1, 8, 16, 32, 64, 128]
    expected = sum(a * b * 9 + b for a, b in zip(widths, widths[1:], strict=False)) + 128 * 3 + 3
    assert count(on) - count(off) == expected
    off.train()
    images, targets = shapes(1, seed=5)
    assert "loss_mask_iou" not in off(images, targets)


def test_rgbd_input_and_config_errors():
    model = build_yolact(3, 4, YolactConfig(**TINY))
    assert first_conv(model.backbone).in_channels == 4
    model.eval()
    with torch.no_grad():
        out = model([torch.rand(4, 64, 64)])[0]
    assert out["masks"].shape[-2:] == (64, 64)
    with pytest.raises(UserError, match="anchor_sizes"):
        build_yolact(3, 3, YolactConfig(**{**TINY, "anchor_sizes": (8.0, 16.0)}))
    with pytest.raises(UserError, match="did you mean"):
        build_yolact(3, 3, {"fpn_channel": 64})
    with pytest.raises(UserError, match="thing class"):
        build_yolact(1, 3, YolactConfig(**TINY))


def test_weights_field_loads_a_run_checkpoint(tmp_path):
    torch.manual_seed(0)
    source = build_yolact(3, 3, YolactConfig(**TINY))
    torch.save({"model": source.state_dict(), "step": 5}, tmp_path / "last.pt")
    torch.manual_seed(1)
    loaded = build_yolact(3, 3, YolactConfig(**{**TINY, "weights": str(tmp_path / "last.pt")}))
    assert all(torch.equal(a, b) for a, b in zip(source.state_dict().values(),
                                                 loaded.state_dict().values(), strict=True))
    # another class count: the class-dependent tensors stay fresh, the rest loads
    from clutterkit.train.models.yolact import load_weights

    other = build_yolact(5, 3, YolactConfig(**TINY))
    report = load_weights(other, tmp_path / "last.pt")
    assert "head.cls.weight" in report["reinitialised"] and report["loaded"] > 100
    with pytest.raises(UserError, match="no such file"):
        load_weights(other, tmp_path / "missing.pt")


@pytest.mark.parametrize("preset, backbone, size, prototypes, dcn", [
    ("yolact_plus_r50.yaml", "resnet50", 550, 32, True),
    ("yolact_tiny.yaml", "resnet18", 320, 16, False)])
def test_presets_load_into_the_engine_config(preset, backbone, size, prototypes, dcn):
    from pathlib import Path

    from clutterkit.config import load_config
    from clutterkit.train.engine import train_config_class

    path = Path(__file__).parents[2] / "configs" / "train" / preset
    cfg = load_config(train_config_class("yolact"), path, [])
    assert (cfg.model.backbone, cfg.model.input_size, cfg.model.num_prototypes) == (
        backbone, size, prototypes)
    assert cfg.input_size == cfg.model.input_size  # the data arrive at the model's size
    assert len(cfg.model.anchor_scales) * len(cfg.model.anchor_ratios) == 9
    assert cfg.model.dcn is dcn and cfg.model.rescoring  # the CPU preset has no DCN


# ----------------------------------------------------------------------------- shared engine


def test_cli_trains_and_predicts_through_the_shared_engine(tmp_path, shapes_dataset):
    """``clutterkit train yolact --input fused`` then ``clutterkit predict`` on the engine's
    tiny shapes set (conftest.py): 3 steps, validation, checkpoint, COCO results."""
    import json

    from typer.testing import CliRunner

    import clutterkit.cli
    from clutterkit.evaluate.coco import as_coco
    from clutterkit.train.engine import read_log

    sets = ["max_steps=3", "batch_size=2", "input_size=64", "val_every=3", "ckpt_every=3",
            "log_every=1", "warmup_steps=0", "model.backbone=resnet18", "model.fpn_channels=32",
            "model.num_prototypes=4", "model.input_size=64",
            "model.anchor_sizes=[8,16,32,64,128]", "model.dcn=true", "model.dcn_interval=2"]
    run = tmp_path / "run"
    args = ["train", "yolact", "--data", str(shapes_dataset), "--out", str(run), "--input",
            "fused", "--device", "cpu", "--workers", "0", "--quiet"]
    for assignment in sets:
        args += ["--set", assignment]
    result = CliRunner().invoke(clutterkit.cli.app, args)
    assert result.exit_code == 0, result.output
    log = read_log(run / "log.jsonl")
    train_lines = [r for r in log if r["kind"] == "train"]
    assert len(train_lines) == 3 and "loss_mask_iou" in train_lines[0]["losses"]
    assert all(np.isfinite(r["loss"]) for r in train_lines)
    assert any(r["kind"] == "val" for r in log)
    out = tmp_path / "pred"
    result = CliRunner().invoke(clutterkit.cli.app, [
        "predict", str(run), "--split", "test", "--out", str(out), "--checkpoint", "last",
        "--score-threshold", "0", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    gt = as_coco(shapes_dataset / "annotations" / "instances_test.json")
    assert results and len(gt.loadRes(results).getAnnIds()) == len(results)
    bad = CliRunner().invoke(clutterkit.cli.app, args[:-2] + ["--set", "model.fpn_chanels=8",
                                                              "--overwrite"])
    assert bad.exit_code == 2 and "fpn_channels" in bad.output


# ----------------------------------------------------------------------------- mask re-scoring


def detection_ious(model, images, targets) -> tuple[np.ndarray, np.ndarray]:
    """(predicted IoU, true IoU) of every detection of ``model`` on ``images``: the re-scoring
    head's IoU of its class (score ÷ class score) and the IoU of the returned mask (> 0.5) with
    the GT mask it overlaps most (0 when none)."""
    predicted, true = [], []
    with torch.no_grad():
        outputs = model(images)
    for out, target in zip(outputs, targets, strict=True):
        gt = target["masks"].bool()
        for mask, score, class_score in zip(out["masks"][:, 0] > 0.5, out["scores"],
                                            out["class_scores"], strict=True):
            inter = (mask & gt).sum((1, 2)).float()
            union = (mask | gt).sum((1, 2)).float().clamp(min=1)
            true.append(float((inter / union).max()))
            predicted.append(float(score / class_score))
    return np.array(predicted), np.array(true)


@pytest.mark.learning
def test_mask_iou_head_learns_the_iou_of_the_masks_it_scores(trained, expect):
    """Issue 20: the re-scoring head's loss falls and its IoU follows the true IoU.

    Whole-model training (the fixture) moves the masks under the head; here the masks stay
    fixed and only the head trains, so its target is stationary. YOLACT's ReLU output stuck
    at 0 in training (loss_mask_iou grew with the true IoUs); the sigmoid head must not.

    The head trains for 80 steps and is scored on 8 images the fixture never saw: its masks
    there range from good to junk, and the correlation is taken over ~200-400 detections. On
    the fixture's 4 training images (~50 mostly good masks) it swung from 0.07 to 0.6 with
    the kernel path, and after 40 steps on these 8 from 0.46 to 0.83."""
    import copy

    model, _, _, history = trained
    images, targets = shapes(8, seed=11)
    ious = [h["loss_mask_iou"] for h in history]
    assert np.isfinite(ious).all()
    expect("mask-IoU loss, last 5 of the fixture", np.mean(ious[-5:]), below=25 * 0.5 * 0.5 ** 2)
    model = copy.deepcopy(model)
    optimizer = torch.optim.Adam(model.mask_iou.parameters(), lr=3e-3)
    losses = []
    for _ in range(80):
        model.train()
        loss = model(images, targets)["loss_mask_iou"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    model.eval()
    expect("head loss last5/first5", np.mean(losses[-5:]) / np.mean(losses[:5]), below=0.5)
    predicted, true = detection_ious(model, images, targets)
    assert len(predicted) >= 10 and predicted.std() > 0.01  # not one constant (a dead head)
    expect("corr(predicted IoU, true IoU)", np.corrcoef(predicted, true)[0, 1], above=0.5)
