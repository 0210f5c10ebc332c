"""GR-ConvNet on the shared engine: grasp samples, the loss, training runs, the rectangle metric."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import Instance, Sample, make_manifest, write_annotations, write_sample
from clutterkit.grasp.rects import grasp_maps
from clutterkit.train.grasp_data import GraspDataset, move_rects
from clutterkit.train.models.grconvnet import build, grasp_loss

SIZE = 48
TINY = Path(__file__).resolve().parents[2] / "configs" / "train" / "grconvnet_tiny.yaml"
K = [[60.0, 0.0, (SIZE - 1) / 2], [0.0, 60.0, (SIZE - 1) / 2], [0.0, 0.0, 1.0]]
JAW = 5.0 * 0.7 / 60.0  # metres: 5 px at the bars' 700 mm


def labelled_set(root: Path, counts=(("train", 4), ("val", 1), ("test", 2))) -> Path:
    """Bright bars on a dark table, each with one grasp across its short side."""
    parts, index = [], 0
    for split, count in counts:
        for _ in range(count):
            rng = np.random.default_rng(index)
            image = np.full((SIZE, SIZE, 3), 30, np.uint8)
            depth = np.full((SIZE, SIZE), 750, np.uint16)
            cx, cy = (int(v) for v in rng.integers(14, SIZE - 14, 2))
            mask = np.zeros((SIZE, SIZE), bool)
            mask[cy - 4:cy + 5, cx - 10:cx + 11] = True
            image[mask], depth[mask] = (220, 200, 60), 700
            grasp = [float(cx), float(cy), 12.0, 5.0, 90.0]  # jaws across the bar
            parts.append(write_sample(root, index, split, Sample(
                image=image, instances=[Instance(1, mask, mask, {"grasps": [grasp]})],
                channels={"depth": depth}, fields={"camera": {"K": K}})))
            index += 1
    cats = [{"id": 1, "name": "bar", "supercategory": "thing", "isthing": 1}]
    manifest = make_manifest("test-grasps", {"grasps": {"gripper": {"finger_width": JAW}}},
                             0, cats, dict(counts), created="2026-01-01T00:00:00Z")
    write_annotations(root, manifest, parts)
    return root


@pytest.fixture(scope="module")
def grasp_set(tmp_path_factory) -> Path:
    return labelled_set(tmp_path_factory.mktemp("grasps") / "D")


def test_moved_rectangles_follow_the_pixels():
    """A mirrored and turned window moves a rectangle's centre and axis as numpy moves pixels."""
    rect = [9.0, 4.0, 6.0, 2.0, 30.0]
    t = math.radians(rect[4])
    ends = [(rect[0] + s * 3 * math.cos(t), rect[1] + s * 3 * math.sin(t)) for s in (-1, 1)]
    for flip in (False, True):
        for turns in range(4):
            image = np.zeros((16, 16), np.uint8)
            image[round(rect[1]), round(rect[0])] = 1
            for k, (x, y) in enumerate(ends):
                image[round(y), round(x)] = 2 + k
            moved = image[:, ::-1] if flip else image
            moved = np.rot90(moved, turns)
            new = move_rects([rect], (0, 0), 16, flip, turns)[0]
            v, u = np.argwhere(moved == 1)[0]
            assert (u, v) == (round(new[0]), round(new[1]))
            (v0, u0), (v1, u1) = np.argwhere(moved == 2)[0], np.argwhere(moved == 3)[0]
            seen = math.degrees(math.atan2(v1 - v0, u1 - u0)) % 180
            assert min(abs(seen - new[4]), 180 - abs(seen - new[4])) < 12  # pixel rounding
            assert 0 <= new[4] < 180


def test_grasp_region_loss_keeps_the_width_from_the_background():
    """``map_loss: grasp`` averages width over the labelled pixels: predicting the
    background's 0 there costs the full error, not a fraction of a percent of it."""
    maps = grasp_maps([[20.0, 20.0, 24.0, 6.0, 0.0]], (64, 64), max_width_px=48.0)
    targets = {k: torch.from_numpy(v)[None, None] for k, v in maps.items()}
    zeros = {k: torch.zeros_like(v) for k, v in targets.items()}
    everywhere = grasp_loss(zeros, targets, "all")["loss_width"]
    region = grasp_loss(zeros, targets, "grasp")["loss_width"]
    assert float(region) == pytest.approx(0.5 * 0.5 ** 2)  # smooth-L1 of 0.5 at each pixel
    assert float(everywhere) < 0.05 * float(region)
    assert float(grasp_loss(targets, targets, "grasp")["loss_width"]) == 0.0


def test_samples_are_crops_with_their_maps(grasp_set):
    train = GraspDataset(grasp_set, "train", input_kind="rgbd", crop=32, augment="flip", seed=3)
    train.set_epoch(1)
    sample = train[0]
    assert sample["image"].shape == (4, 32, 32) and sample["target"]["maps"].shape == (4, 32, 32)
    assert float(sample["target"]["maps"][0].max()) == 1.0  # the chosen grasp is in the crop
    again = train[0]
    assert torch.equal(sample["image"], again["image"])
    whole = GraspDataset(grasp_set, "test", input_kind="rgb")
    assert whole[0]["image"].shape == (3, SIZE, SIZE) and whole.jaw_size == pytest.approx(JAW)


@pytest.mark.parametrize("kind", ["rgb", "depth", "rgbd"])
def test_the_engine_trains_grconvnet_and_scores_it(grasp_set, tmp_path, kind):
    from clutterkit.train.grconv import evaluate_run

    run = tmp_path / "R"
    args = ["train", "grconvnet", "--data", str(grasp_set), "--out", str(run), "--config",
            str(TINY), "--input", kind, "--quiet"]
    for s in ("max_steps=3", "batch_size=2", "input_size=24", "val_every=3", "ckpt_every=3",
              "model.channels=4"):
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "rectangle accuracy" in result.output
    assert {p.name for p in run.iterdir()} >= {"config.yaml", "run.json", "log.jsonl",
                                                "checkpoints"}
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    train = [r for r in log if r["kind"] == "train"]
    assert train[-1]["step"] == 3 and set(train[-1]["losses"]) == {
        "loss_quality", "loss_cos", "loss_sin", "loss_width"}
    val = [r for r in log if r["kind"] == "val"]
    assert val and val[-1]["grasp"]["num_instances"] == 1
    meta = json.loads((run / "run.json").read_text())
    assert meta["model_name"] == "grconvnet" and meta["input"] == kind
    scored = evaluate_run(run, split="test")
    assert scored["grid"]["num_instances"] == 2 and scored["step"] == 3
    assert scored["grid"]["num_predicted"] == 2  # one rectangle inside each mask
    assert 0.0 <= scored["rectangle_accuracy"] <= 1.0
    if kind == "rgbd":  # the CLI: predict writes the predictions and the metric
        result = CliRunner().invoke(app, ["predict", str(run), "--split", "test", "--out",
                                          str(tmp_path / "P")])
        assert result.exit_code == 0, result.output
        assert "rectangle metric (IoU > 0.25, angle < 30°, top-1) on 2 labelled" in result.output
        predictions = json.loads((tmp_path / "P" / "grasps.json").read_text())
        assert len(predictions) == 2 and all(len(p["rect"]) == 5 for p in predictions)
        metrics = json.loads((tmp_path / "P" / "metrics.json").read_text())
        assert metrics["rectangle_accuracy"] == scored["rectangle_accuracy"]


def test_an_exact_prediction_scores_one_and_a_collapsed_width_zero(grasp_set):
    """The scorer reads the rectangle at the quality peak: right width → correct; the
    collapsed width map of a paper-loss run (widths near 0) → rectangles too narrow."""
    from clutterkit.train.grconv import score_grasps

    test = GraspDataset(grasp_set, "test", input_kind="rgb", width_scale=24.0)

    class Oracle(torch.nn.Module):
        def __init__(self, width_factor):
            super().__init__()
            self.config = build(1, "rgb", {"channels": 4, "width_scale": 24.0}).config
            self.width_factor = width_factor
            self.index = 0

        def forward(self, images):
            maps = test[self.index]["target"]["maps"]
            self.index += 1
            out = {k: maps[j] for j, k in enumerate(("quality", "cos", "sin", "width"))}
            out["width"] = out["width"] * self.width_factor
            return [out]

    good = score_grasps(Oracle(1.0), test, "cpu")
    assert good["num_instances"] == 2 and good["accuracy"][0][2] == 1.0
    collapsed = score_grasps(Oracle(0.1), test, "cpu")
    assert collapsed["accuracy"][0][2] == 0.0


def test_bad_grasp_settings_are_one_line_errors(grasp_set, tmp_path):
    base = ["train", "grconvnet", "--data", str(grasp_set), "--out", str(tmp_path / "R"),
            "--config", str(TINY)]
    result = CliRunner().invoke(app, [*base, "--set", "augment=thesis"])
    assert result.exit_code == 2 and "grasp training supports none or flip" in result.output
    assert not (tmp_path / "R").exists()
    plain = labelled_set(tmp_path / "P", (("train", 1), ("val", 1)))
    for part in ("train", "val"):
        path = plain / "annotations" / f"instances_{part}.json"
        data = json.loads(path.read_text())
        for ann in data["annotations"]:
            ann.pop("grasps")
        path.write_text(json.dumps(data))
    result = CliRunner().invoke(app, [*base[:3], str(plain), *base[4:]])
    assert result.exit_code == 2 and "grasps.enabled=true" in result.output


def test_a_checkpoint_from_before_the_shared_normaliser_still_loads():
    """Runs saved when GR-ConvNet kept its own mean/std buffers carry them in the state dict;
    the input spec gives them now, so they are dropped on load (strict load passes)."""
    import torch

    from clutterkit.train.models.grconvnet import build

    model = build(1, "rgbd", {"channels": 4})
    state = model.state_dict()
    assert "mean" not in state and "std" not in state
    model.load_state_dict({**state, "mean": torch.zeros(1, 4, 1, 1), "std": torch.ones(1, 4, 1, 1)})
