"""AdaptIS-like model: both training stages learn, greedy inference, panoptic output, parts.

Tiny synthetic scenes (64 px, 2–4 coloured ellipses of two classes on grey, later ones
occluding earlier ones) made here as tensors; a width-8 U-Net; a few dozen Adam steps.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from clutterkit.dataset import Instance, Sample
from clutterkit.train.models.adaptis import AdaptISConfig, build_adaptis
from clutterkit.train.models.adaptis_greedy import GreedySelector
from clutterkit.train.models.adaptis_layers import (
    AdaIN,
    normalized_focal_loss_sigmoid,
    proposal_labels,
    relative_coord_features,
)
from clutterkit.validate import check

SIZE = 64
NUM_CLASSES = 3  # two thing classes + background
TINY = dict(backbone="unet", unet_width=8, unet_depth=3, feature_channels=16, head_channels=16,
            head_layers=2, controller_channels=32, points_per_image=8, norm_radius=20.0,
            proposal_objects_per_image=2, proposal_points_per_object=8)
COLOURS = {1: (0.85, 0.25, 0.2), 2: (0.2, 0.35, 0.85)}


def make_scene(rng: np.random.Generator) -> tuple[torch.Tensor, dict]:
    """One image (3, 64, 64) float in [0, 1] and its target (visible masks never overlap)."""
    image = 0.45 + rng.normal(0, 0.03, (SIZE, SIZE, 3))
    visible: list[np.ndarray] = []
    labels: list[int] = []
    for _ in range(int(rng.integers(2, 5))):
        mask = np.zeros((SIZE, SIZE), np.uint8)
        centre = rng.integers(10, SIZE - 10, 2)
        axes = rng.integers(6, 14, 2)
        cv2.ellipse(mask, (int(centre[0]), int(centre[1])), (int(axes[0]), int(axes[1])),
                    float(rng.uniform(0, 180)), 0, 360, 1, -1)
        label = int(rng.integers(1, 3))
        image[mask > 0] = np.array(COLOURS[label]) + rng.normal(0, 0.05, 3)
        visible = [v & ~mask.astype(bool) for v in visible]
        visible.append(mask.astype(bool))
        labels.append(label)
    keep = [k for k, v in enumerate(visible) if v.sum() >= 20]
    target = {"masks": torch.from_numpy(np.stack([visible[k] for k in keep]).astype(np.uint8)),
              "labels": torch.tensor([labels[k] for k in keep], dtype=torch.int64)}
    tensor = torch.from_numpy(np.clip(image, 0, 1).astype(np.float32)).permute(2, 0, 1)
    return tensor.contiguous(), target


def train_steps(model, data, steps: int, lr: float) -> dict[str, list[float]]:
    """Adam on the trainable parameters, batches of 2 in order; the loss history per key."""
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    history: dict[str, list[float]] = {}
    for step in range(steps):
        model.train()
        batch = [data[(2 * step + j) % len(data)] for j in range(2)]
        losses = model([b[0] for b in batch], [b[1] for b in batch])
        optimizer.zero_grad()
        sum(losses.values()).backward()
        optimizer.step()
        for key, value in losses.items():
            history.setdefault(key, []).append(float(value.detach()))
    return history


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    return [make_scene(rng) for _ in range(6)]


def fixed_losses(model, data) -> dict[str, float]:
    """The model's training losses on all of ``data`` at once, with any points drawn from one
    fixed seed, measured on a copy (BatchNorm statistics and the global torch RNG stay as
    they were): two calls differ only by the weights."""
    probe = copy.deepcopy(model)
    with torch.random.fork_rng(), torch.no_grad():
        torch.manual_seed(123)
        probe.train()
        losses = probe([d[0] for d in data], [d[1] for d in data])
    return {key: float(value) for key, value in losses.items()}


@pytest.fixture(scope="module")
def stage1(data, test_threads, learning_seed):
    """(model, history): 60 Adam steps; ``history`` holds each step's losses and, under
    ``"fixed"``, :func:`fixed_losses` before and after training."""
    torch.set_num_threads(test_threads)
    torch.manual_seed(learning_seed)
    model = build_adaptis(NUM_CLASSES, 3, TINY)
    before = fixed_losses(model, data)
    history = train_steps(model, data, steps=60, lr=5e-3)
    history["fixed"] = [before, fixed_losses(model, data)]
    return model.eval(), history


@pytest.fixture(scope="module")
def stage1_weights(stage1, tmp_path_factory):
    weights = tmp_path_factory.mktemp("adaptis") / "stage1.pt"
    torch.save({"model": stage1[0].state_dict()}, weights)
    return weights


@pytest.fixture(scope="module")
def stage2(stage1_weights, data, learning_seed):
    weights = stage1_weights
    torch.manual_seed(1 + learning_seed)
    model = build_adaptis(NUM_CLASSES, 3, {**TINY, "stage": "proposals", "weights": str(weights)})
    before = {k: v.clone() for k, v in model.state_dict().items()}
    loss_before = fixed_losses(model, data)["loss_proposal"]
    history = train_steps(model, data, steps=24, lr=5e-3)
    history["fixed_points"] = [loss_before, fixed_losses(model, data)["loss_proposal"]]
    return model.eval(), history, before


@pytest.mark.learning
def test_stage1_losses_fall(stage1, expect):
    """Both losses fall on all 6 images at fixed points, after/before training. The training
    losses of 2-image batches (last 10 steps over first 5) swung from 0.23 to 0.49 of their
    start with the kernel path and seed (semantic loss); on fixed data they do not."""
    _, history = stage1
    assert set(history) == {"loss_mask", "loss_semantic", "fixed"}
    before, after = history["fixed"]
    expect("mask loss after/before (fixed points)",
           after["loss_mask"] / before["loss_mask"], below=0.75)
    expect("semantic loss after/before (fixed points)",
           after["loss_semantic"] / before["loss_semantic"], below=0.5)


@pytest.mark.learning
def test_masks_at_gt_points_overlap_their_objects(stage1, data, expect):
    """Masks predicted at a GT object's central pixel match that object, far better than the
    'all things' mask a point-blind model would give (the chance level of this test)."""
    model, _ = stage1
    ious, blind = [], []
    with torch.no_grad():
        for image, target in data:
            batch, _ = model.prepare([image])
            features = model.backbone(batch)[0]
            gt = target["masks"].bool()
            union = gt.any(dim=0)
            for mask in gt:
                ys, xs = torch.nonzero(mask, as_tuple=True)
                middle = len(ys) // 2
                point = torch.tensor([[float(xs[middle]), float(ys[middle])]])
                pred = torch.sigmoid(model.instance_logits(features, point))[0, :SIZE, :SIZE] > 0.5
                ious.append(float((pred & mask).sum() / (pred | mask).sum()))
                blind.append(float((union & mask).sum() / union.sum()))
    expect("mean IoU at GT points", np.mean(ious), above=0.5)
    expect("mean IoU minus point-blind IoU", np.mean(ious) - np.mean(blind), above=0.15)


@pytest.mark.learning
def test_stage2_trains_only_the_proposal_head(stage2, expect):
    """The proposal loss on fixed points falls. It is measured on all 6 images at points drawn
    from one seed, before and after: the training loss of 2-image batches at fresh random
    points swung from 0.58 to 0.91 of its start with the kernel path and seed. From a start
    near the labels' prior (loss 0.72), the head ends near 0.59 on this toy set."""
    model, history, before = stage2
    assert set(history) == {"loss_proposal", "fixed_points"}
    start, end = history["fixed_points"]
    expect("proposal loss after/before (fixed points)", end / start, below=0.9)
    after = model.state_dict()
    changed = {k for k in after if not torch.equal(after[k], before[k])}
    assert changed, "the proposal head did not move"
    assert all(k.startswith("proposal_head.") or k == "proposals_trained" for k in changed), changed
    assert bool(model.proposals_trained) and model.uses_proposals()


def test_proposal_labels_rank_points():
    scores = torch.tensor([0.1, 0.5, 0.8, 0.9, 0.95])
    labels = proposal_labels(scores, 30.0)  # threshold 0.95 × 0.56 = 0.532
    assert labels[:2].tolist() == [0.0, 0.0] and labels[-1] == pytest.approx(1.0)
    assert torch.all(labels[2:] >= 0.7) and torch.all(labels[2:].diff() > 0)
    flat = proposal_labels(torch.tensor([0.6, 0.62, 0.65]), 30.0)  # spread < 0.1: all positive
    assert torch.all(flat >= 0.7)


def replay_trace(segmentation, height: int, width: int) -> None:
    """Assert no judged point was occupied when judged and accepted masks never overlap."""
    occupied = torch.zeros(height, width, dtype=torch.bool)
    accepted = iter(segmentation.masks)
    seen = set()
    for x, y, was_accepted in segmentation.trace:
        assert not occupied[y, x], f"point {(x, y)} judged although occupied"
        assert (x, y) not in seen, f"point {(x, y)} judged twice"
        seen.add((x, y))
        if was_accepted:
            mask = next(accepted)
            assert not (mask & occupied).any(), "accepted instances overlap"
            occupied |= mask
    assert next(accepted, None) is None
    if len(segmentation.masks):
        assert int(segmentation.masks.sum(dim=0).max()) == 1


@pytest.mark.parametrize("mode", ["random", "proposals"])
def test_greedy_never_overlaps_or_reuses_occupied_points(mode, stage1, stage2, data):
    model = stage1[0] if mode == "random" else stage2[0]
    loose = AdaptISConfig(**{**TINY, "max_overlap": 0.95, "min_area": 1, "peak_window": 3,
                             "peak_threshold": 0.0, "thing_threshold": 0.1, "max_iterations": 30})
    strict = model.cfg
    judged = 0
    for cfg in (strict, loose):
        model.cfg = cfg
        try:
            with torch.no_grad():
                for image, _ in data[:4]:
                    batch, _ = model.prepare([image])
                    features = model.backbone(batch)
                    semantic = torch.softmax(model.semantic_head(features), dim=1)[0]
                    proposals = (torch.sigmoid(model.proposal_head(features))[0, 0]
                                 if mode == "proposals" else None)
                    seg = model.segment_image(features[0], semantic, proposals)
                    replay_trace(seg, SIZE, SIZE)
                    judged += len(seg.trace)
                    assert len(seg.masks) <= cfg.max_instances
        finally:
            model.cfg = strict
    assert judged > len(data)


def test_greedy_selector_rules():
    yy, xx = torch.meshgrid(torch.arange(40), torch.arange(40), indexing="ij")

    def disc(x, y, r):
        return ((xx - x) ** 2 + (yy - y) ** 2 <= r * r).float()

    selector = GreedySelector(40, 40, torch.device("cpu"), mask_threshold=0.4, min_area=10,
                              max_overlap=0.5)
    assert selector.offer(10, 10, disc(10, 10, 6))
    assert not selector.offer(12, 10, disc(20, 10, 6)), "point inside an accepted mask"
    assert not selector.offer(17, 10, disc(14, 10, 6)), "mostly occupied mask"
    assert selector.offer(19, 10, disc(19, 10, 6)), "overlap below half is accepted"
    assert not selector.offer(35, 35, disc(35, 35, 1)), "below the area minimum"
    result = selector.result()
    assert len(result.masks) == 2 and not (result.masks[0] & result.masks[1]).any()
    assert [t[2] for t in result.trace] == [True, False, True, False]  # occupied (12, 10) unjudged
    assert result.points.tolist() == [[10.0, 10.0], [19.0, 10.0]]


def test_eval_outputs_and_panoptic_pass_the_validator(stage2, data, tmp_path, write_dataset):
    model = stage2[0]
    with torch.no_grad():
        outputs = model([image for image, _ in data[:3]])
    categories = [{"id": 1, "name": "red", "supercategory": "blob", "isthing": 1},
                  {"id": 2, "name": "blue", "supercategory": "blob", "isthing": 1},
                  {"id": 3, "name": "background", "supercategory": "stuff", "isthing": 0}]
    samples = []
    total = 0
    for (image, _), out in zip(data[:3], outputs, strict=True):
        n = len(out["labels"])
        total += n
        assert out["masks"].shape == (n, 1, SIZE, SIZE) and out["boxes"].shape == (n, 4)
        assert out["semantic"].shape == (SIZE, SIZE) and out["semantic"].dtype == torch.int64
        masks = out["masks"][:, 0] > 0.5
        assert n == 0 or int(masks.sum(dim=0).max()) == 1
        expected = torch.zeros(SIZE, SIZE, dtype=torch.int64)
        for mask, label in zip(masks, out["labels"], strict=True):
            expected[mask] = label
        assert torch.equal(out["semantic"], expected)
        assert torch.all((out["labels"] >= 1) & (out["labels"] <= 2))
        rgb = (image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        instances = [Instance(category_id=int(label), visible=mask.numpy())
                     for mask, label in zip(masks, out["labels"], strict=True)]
        samples.append(Sample(image=rgb, instances=instances, stuff_category_id=3))
    assert total > 0, "the trained model found no instance at all"
    write_dataset(tmp_path, samples, categories, generator="adaptis-test")
    assert check(tmp_path) == []


def test_adain_zero_style_is_instance_norm():
    torch.manual_seed(3)
    layer = AdaIN(6, 10)
    torch.nn.init.normal_(layer.scale.weight, std=2.0)
    torch.nn.init.normal_(layer.shift.weight, std=2.0)
    x = torch.randn(4, 6, 9, 11) * 3 + 5
    same = layer(x, torch.zeros(4, 10))
    assert torch.allclose(same, F.instance_norm(x), atol=1e-5)
    normed = F.instance_norm(x)
    assert torch.allclose(layer(normed, torch.zeros(4, 10)), normed, atol=1e-4)
    assert not torch.allclose(layer(x, torch.ones(4, 10)), F.instance_norm(x), atol=1e-2)


def test_coordconv_relative_and_clipped():
    points = torch.tensor([[10.0, 20.0], [0.0, 0.0]])  # (x, y)
    coords = relative_coord_features(points, height=32, width=24, stride=1, radius=8.0)
    assert coords.shape == (2, 3, 32, 24)
    assert coords.min() >= -1 and coords.max() <= 1 and coords[:, 2].min() >= 0
    assert coords[0, 0, 24, 10] == pytest.approx(0.5)   # (row 24 − y 20) / 8
    assert coords[0, 1, 20, 13] == pytest.approx(0.375)  # (col 13 − x 10) / 8
    assert coords[0, 2, 23, 14] == pytest.approx(5 / 8)  # norm of (3, 4) / 8
    assert coords[0, 0, 0, 10] == -1 and coords[0, 1, 20, 23] == 1  # clipped far away
    assert coords[0, 2, 0, 0] == 1 and coords[0, :, 20, 10].abs().sum() == 0
    strided = relative_coord_features(points[:1], height=8, width=6, stride=4, radius=8.0)
    assert strided[0, 1, 5, 2] == pytest.approx((2.5 * 4 - 0.5 - 10) / 8)  # cell centres


def test_normalized_focal_loss_keeps_scale():
    targets = torch.zeros(1, 8, 8)
    targets[0, 2:5, 2:5] = 1
    valid = torch.ones(1, 8, 8)
    confident = normalized_focal_loss_sigmoid((targets * 2 - 1) * 4, targets, valid, 2.0, 0.5)
    wrong = normalized_focal_loss_sigmoid((1 - targets * 2) * 4, targets, valid, 2.0, 0.5)
    assert 0 < confident < wrong


TINY_PRESET = Path(__file__).resolve().parents[2] / "configs" / "train" / "adaptis_tiny.yaml"
ENGINE_MODEL = {**TINY, "points_per_image": 4, "proposal_objects_per_image": 1,
                "proposal_points_per_object": 6}


def test_trains_and_predicts_through_the_engine(shapes_dataset, stage1_weights, tmp_path):
    """Both stages through ``run_training`` (stage 1 fine-tunes the blob model above on the
    engine's shapes set; stage 2 starts from its checkpoint via ``model.weights``, as
    ``--weights``), then ``predict_run``: COCO results load and every panoptic PNG's ids
    equal its JSON's."""
    from pycocotools.coco import COCO

    from clutterkit.config import load_config
    from clutterkit.dataset import Dataset, read_png, rgb_to_ids
    from clutterkit.train.engine import read_log, run_training, train_config_class
    cls = train_config_class("adaptis")
    common = ["optimizer=adamw", "lr=0.003", "warmup_steps=0", "schedule=constant",
              "batch_size=2", "workers=0", "val_every=0", "input_size=0", "device=cpu",
              "log_every=1"] + [f"model.{k}={v}" for k, v in ENGINE_MODEL.items()]
    stage1_cfg = load_config(cls, TINY_PRESET, common + [
        "max_steps=6", f"model.weights={stage1_weights}"])
    run1 = tmp_path / "r1"
    run_training("adaptis", shapes_dataset, run1, stage1_cfg, progress=False)
    log1 = [r for r in read_log(run1 / "log.jsonl") if r["kind"] == "train"]
    assert len(log1) == 6 and set(log1[0]["losses"]) == {"loss_mask", "loss_semantic"}

    stage2_cfg = load_config(cls, TINY_PRESET, common + [
        "max_steps=3", "model.stage=proposals", f"model.weights={run1}/checkpoints/last.pt"])
    run2 = tmp_path / "r2"
    run_training("adaptis", shapes_dataset, run2, stage2_cfg, progress=False)
    log2 = [r for r in read_log(run2 / "log.jsonl") if r["kind"] == "train"]
    assert len(log2) == 3 and set(log2[0]["losses"]) == {"loss_proposal"}
    first = torch.load(run1 / "checkpoints" / "last.pt", weights_only=False)["model"]
    second = torch.load(run2 / "checkpoints" / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(first[k], second[k]) for k in first
               if not k.startswith("proposal_head.") and k != "proposals_trained")
    assert bool(second["proposals_trained"])

    from clutterkit.train.predict import predict_run

    out = tmp_path / "pred"
    predict_run(run2, None, "test", out, device="cpu", panoptic_threshold=0.0)
    gt = Dataset(shapes_dataset).coco("test")
    results = json.loads((out / "results.json").read_text())
    assert results, "the fine-tuned model found nothing on the test split"
    COCO.loadRes(gt, results)
    panoptic = json.loads((out / "panoptic.json").read_text())
    assert len(panoptic["annotations"]) == len(gt.imgs)
    for record in panoptic["annotations"]:
        ids = rgb_to_ids(read_png(out / "panoptic" / record["file_name"]))
        assert set(np.unique(ids).tolist()) - {0} == {s["id"] for s in record["segments_info"]}


def test_split_first_conv_equals_conv_of_concatenation():
    """The per-image feature term plus the per-point CoordConv term is the conv of [F, coords]."""
    torch.manual_seed(5)
    model = build_adaptis(NUM_CLASSES, 3, TINY)
    head = model.instance_head
    features = torch.randn(16, 12, 10)
    coords = relative_coord_features(torch.tensor([[3.0, 4.0], [9.0, 1.0]]), 12, 10, 1, 20.0)
    split = head.image_part(features[None])[0][None] + F.conv2d(
        coords, head.first.weight[:, 16:], head.first.bias, padding=1)
    joint = head.first(torch.cat([features[None].expand(2, -1, -1, -1), coords], dim=1))
    assert torch.allclose(split, joint, atol=1e-5)
