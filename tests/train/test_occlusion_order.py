"""train/models/occlusion_order.py: touching pairs, the order head, roles from occlusions."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from clutterkit.errors import UserError
from clutterkit.synth.sources import SEED_CLASS_NAMES
from clutterkit.train.data import SegmentationDataset, roles_of
from clutterkit.train.engine import check_occlusion_order
from clutterkit.train.models import BUILDERS
from clutterkit.train.models.occlusion_order import (
    OCCLUDED,
    ORDER_POINTS,
    REMAINS,
    SINGULARIZED,
    TARGET,
    OcclusionOrderHead,
    contact_pairs,
    pair_labels,
)
from clutterkit.train.onnx_export import check_exportable


def _boxes(masks: torch.Tensor) -> torch.Tensor:
    from torchvision.ops import masks_to_boxes

    return masks_to_boxes(masks).float()


def test_contact_pairs_are_the_touching_ones_in_both_orders_with_points_on_the_contact():
    masks = torch.zeros(3, 40, 60, dtype=torch.bool)
    masks[0, 10:20, 10:20] = True
    masks[1, 10:20, 20:30] = True   # shares the edge x = 19 | 20 with 0
    masks[2, 30:38, 50:58] = True   # touches nothing
    pairs, points = contact_pairs(masks)
    assert pairs.tolist() == [[0, 1], [1, 0]]
    assert points.shape == (2, ORDER_POINTS, 2)
    x, y = points[0, :, 0], points[0, :, 1]
    assert bool(((x >= 18) & (x <= 21)).all()) and bool(((y >= 10) & (y < 20)).all())
    assert len(set(y.tolist())) == ORDER_POINTS  # spread along the contact, not one spot
    assert contact_pairs(masks, torch.tensor([False, False, True]))[0].shape == (0, 2)
    holds = torch.zeros(3, 3, dtype=torch.bool)
    holds[1, 0] = True  # 0 lies on 1
    assert pair_labels(pairs, holds).tolist() == [1, 2]


def test_roles_follow_the_seeds_rules_from_the_predicted_occlusions(tiny_model, monkeypatch):
    model = BUILDERS["maskrcnn"](5, 3, {**tiny_model, "shared_heads": True,
                                        "occlusion_order": True}).eval()
    heads = model.roi_heads
    heads.score_thresh = 0.01

    def lower_on_top(image_index, masks, pairs, points):  # sure: the lower index lies on top
        logits = torch.full((len(pairs), 3), -20.0)
        logits[pairs[:, 0] < pairs[:, 1], 1] = 20.0
        logits[pairs[:, 0] > pairs[:, 1], 2] = 20.0
        return logits

    monkeypatch.setattr(heads.order_head, "pair_logits", lower_on_top)
    boxes = torch.tensor([[10, 10, 20, 20], [20, 10, 30, 20],     # 0 lies on 1
                          [50, 50, 60, 60],                        # 2 alone
                          [30, 10, 40, 20],                        # 3 under 1, not confident
                          [70, 10, 80, 20]], dtype=torch.float32)  # 4 alone, a Remains piece
    det = {"boxes": boxes, "masks": torch.ones(len(boxes), 1, 8, 8),
           "scores": torch.tensor([0.9, 0.8, 0.7, 0.3, 0.6]), "labels": torch.ones(5)}
    heads.remains_share = [torch.tensor([0.0, 0.0, 0.0, 0.0, 0.5])]
    out = heads.with_roles(0, det, (100, 100))
    best = {}
    for box, label, score in zip(out["boxes"].tolist(), out["labels"].tolist(),
                                 out["scores"].tolist(), strict=True):
        best.setdefault(tuple(box), (label, score))  # each box's first (best) copy
    assert [best[tuple(b)][0] for b in boxes.tolist()] == [TARGET, OCCLUDED, SINGULARIZED,
                                                           OCCLUDED, SINGULARIZED]
    assert [best[tuple(b)][1] for b in boxes.tolist()] == pytest.approx([0.9, 0.8, 0.7, 0.3,
                                                                         0.3], abs=1e-4)
    remains = [s for b, lab, s in zip(out["boxes"].tolist(), out["labels"].tolist(),
                                      out["scores"].tolist(), strict=True)
               if lab == REMAINS]
    assert remains == pytest.approx([0.3], abs=1e-4)  # piece 4: half Remains, half alone
    assert out["scores"].tolist() == sorted(out["scores"].tolist(), reverse=True)
    assert out["masks"].shape[1:] == (1, 8, 8)


def test_dataset_occlusions_reproduce_the_stored_roles(plant_images):
    names = SEED_CLASS_NAMES
    whole = SegmentationDataset(plant_images, "train")
    cropped = SegmentationDataset(plant_images, "train", crop_size=96)
    checked = 0
    for data in (whole, cropped):
        for k in range(len(data)):
            target = data[k]["target"]
            holds, labels = target["occluded_by"].numpy(), target["labels"].numpy()
            assert holds.shape == (len(labels),) * 2 and holds.dtype == bool
            roles = roles_of(holds, labels == names.index("Remains") + 1)
            assert [names.index(r) + 1 for r in roles] == labels.tolist()
            checked += int(holds.any())
    assert checked >= 4  # the images hold occlusions to check


def test_the_model_trains_the_order_head_and_refuses_what_it_cannot_name(tiny_model,
                                                                         plant_images):
    torch.manual_seed(0)
    model = BUILDERS["maskrcnn"](5, 3, {**tiny_model, "shared_heads": True,
                                        "occlusion_order": True}).train()
    data = SegmentationDataset(plant_images, "train")
    samples = [data[k] for k in range(2)]
    losses = model([s["image"] for s in samples], [s["target"] for s in samples])
    assert 0.3 < float(losses["loss_occlusion_order"].detach()) < 3.0  # about ln 3 at random init
    sum(losses.values()).backward()
    assert model.roi_heads.order_head.logits.weight.grad.abs().sum() > 0
    model.eval()
    with torch.no_grad():
        det = model([samples[0]["image"]])[0]
    assert set(det["labels"].tolist()) <= {TARGET, OCCLUDED, SINGULARIZED, REMAINS}
    with pytest.raises(UserError, match="four roles"):
        BUILDERS["maskrcnn"](3, 3, {"occlusion_order": True})
    with pytest.raises(UserError, match="occlusion_order"):
        check_occlusion_order("maskrcnn", SimpleNamespace(occlusion_order=True),
                              [{"name": "cucumber"}])
    check_occlusion_order("maskrcnn", SimpleNamespace(occlusion_order=True),
                          [{"name": n} for n in SEED_CLASS_NAMES])
    ckpt = {"meta": {"model_name": "maskrcnn"}, "config": {"model": {"occlusion_order": True}}}
    with pytest.raises(UserError, match="ONNX"):
        check_exportable(ckpt, Path("run/last.pt"))


ORDER_HEAD_STEPS = 200
"""AdamW steps of the order head alone in the learning test below."""


@pytest.mark.learning
def test_the_order_head_learns_which_cutting_lies_on_top_in_unseen_images(
        plant_pairs, expect, learning_seed, test_threads):
    """The order head alone, trained on the GT pairs of 30 plant composites, tells which of
    two touching cuttings lies on top in 20 others (63 pairs). Accuracy, both orders
    averaged (chance 0.5), measured before the bound was set: 0.825 / 0.921 / 0.841 at seeds
    0–2 (2 threads, native ATen). The bound 0.7 lies between them and chance. Then
    ``tests/cpu_matrix.py``: 0.825–0.921 over cells 0, 1, 5, 7 (ATen default / avx2 /
    native, oneDNN native / AVX2, 1 thread, seeds 0–2); 0.54 with no learning (null cell)."""
    torch.set_num_threads(test_threads)
    torch.manual_seed(learning_seed)
    train, test = plant_pairs
    head = OcclusionOrderHead(3).train()
    optimizer = torch.optim.AdamW(head.parameters(), lr=1e-3)

    def logits(pair):
        head.batch = pair["batch"]
        return head.pair_logits(0, pair["masks"], pair["pairs"], pair["points"])

    for step in range(ORDER_HEAD_STEPS):
        pair = train[step % len(train)]
        loss = torch.nn.functional.cross_entropy(logits(pair), pair["labels"])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    head.eval()
    right = []
    with torch.no_grad():
        for pair in test:
            probs, half = logits(pair).softmax(1), len(pair["labels"]) // 2
            answer = (probs[:half] + probs[half:][:, [0, 2, 1]]) / 2
            right += (answer.argmax(1) == pair["labels"][:half]).tolist()
    expect("occlusion order accuracy, unseen pairs", float(np.mean(right)), above=0.7)


# ----------------------------------------------------------------------------- fixtures


def _synth_plants(root: Path, num: int, splits: str, size: int) -> Path:
    from typer.testing import CliRunner

    from clutterkit.cli import app

    result = CliRunner().invoke(app, ["synth", "plants", "--out", str(root), "--num", str(num),
                                      "--seed", "3", "--set", f"size=[{size},{size}]", "--set",
                                      f"splits={splits}", "--workers", "1", "--quiet"])
    assert result.exit_code == 0, result.output
    return root


@pytest.fixture(scope="module")
def plant_images(tmp_path_factory) -> Path:
    """Six 256-px plant composites, all in the train split."""
    return _synth_plants(tmp_path_factory.mktemp("plants") / "D", 6, "[1,0,0]", 256)


@pytest.fixture(scope="module")
def plant_pairs(tmp_path_factory) -> tuple[list[dict], list[dict]]:
    """The GT touching pairs of 50 plant composites at the generator's 640 px (30 train, 20
    test): (train, test) lists of one dict per image with its normalised pixels, masks,
    pairs, points and labels. At 256 px the cue (an edge and a shadow of a few pixels) shrinks
    with the cuttings and 30 images no longer teach it (accuracy 0.55–0.77, seeds 0–2)."""
    root = _synth_plants(tmp_path_factory.mktemp("pairs") / "D", 50, "[0.6,0,0.4]", 640)
    mean = torch.tensor([0.485, 0.456, 0.406])[:, None, None]
    std = torch.tensor([0.229, 0.224, 0.225])[:, None, None]
    out = []
    for split in ("train", "test"):
        data, images = SegmentationDataset(root, split), []
        for k in range(len(data)):
            sample = data[k]
            masks = sample["target"]["masks"].bool()
            pairs, points = contact_pairs(masks)
            if len(pairs):
                images.append({"batch": ((sample["image"] - mean) / std)[None], "masks": masks,
                               "pairs": pairs, "points": points,
                               "labels": pair_labels(pairs, sample["target"]["occluded_by"])})
        out.append(images)
    return out[0], out[1]
