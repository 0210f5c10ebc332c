"""The engine: loss falls through the CLI, exact resume, the NaN stop, schedules, sampler."""

from __future__ import annotations

import json

import pytest
import torch
from torch import nn
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.config import build
from clutterkit.train.data import SegmentationDataset
from clutterkit.train.engine import (
    StepBatchSampler,
    TrainConfig,
    TrainingDiverged,
    fit,
    load_checkpoint,
    lr_factor,
    read_log,
    train_config_class,
)
from clutterkit.train.loop import WeightAverage
from clutterkit.train.models import BUILDERS


class PixelModel(nn.Module):
    """A toy model on the detection contract: one conv, BCE against the union of GT masks.

    ``nan_after``: from that many forward calls on, the loss is NaN (to test the stop).
    """

    def __init__(self, nan_after: int | None = None):
        super().__init__()
        self.conv = nn.Conv2d(3, 1, 3, padding=1)
        self.calls, self.nan_after = 0, nan_after

    def forward(self, images, targets=None):
        logits = [self.conv(im[None])[0, 0] for im in images]
        if self.training:
            self.calls += 1
            loss = sum(nn.functional.binary_cross_entropy_with_logits(
                lg, t["masks"].amax(0).float() if len(t["masks"]) else torch.zeros_like(lg))
                for lg, t in zip(logits, targets, strict=True)) / len(images)
            if self.nan_after is not None and self.calls > self.nan_after:
                loss = loss * float("nan")
            return {"loss_pixels": loss}
        outs = []
        for lg in logits:
            prob = lg.sigmoid()
            h, w = prob.shape
            outs.append({"boxes": torch.tensor([[0.0, 0.0, w, h]]), "labels": torch.tensor([1]),
                         "scores": prob.max()[None], "masks": prob[None, None]})
        return outs


def _cfg(**overrides) -> TrainConfig:
    base = {"max_steps": 4, "batch_size": 2, "workers": 0, "lr": 0.05, "warmup_steps": 0,
            "input_size": 64, "log_every": 1, "val_every": 0, "ckpt_every": 2, "device": "cpu"}
    return build(TrainConfig, {**base, **overrides})


@pytest.mark.learning
def test_cli_training_loss_falls_and_writes_the_run(tiny_run, shapes_dataset, expect):
    run = tiny_run
    log = read_log(run / "log.jsonl")
    losses = [r["loss"] for r in log if r["kind"] == "train"]
    assert len(losses) == 20
    first, last = sum(losses[:4]) / 4, sum(losses[-4:]) / 4
    expect("loss last4/first4", last / first, below=0.5)
    val = [r for r in log if r["kind"] == "val"]
    assert len(val) == 1 and set(val[0]["segm"]["AP_by_iou"]) >= {"0.50", "0.95"}
    assert {"loss_mask", "loss_classifier", "loss_objectness"} <= set(log[0]["losses"])
    assert {"lr", "time", "data_time", "step_time"} <= set(log[0])
    for name in ("config.yaml", "run.json", "checkpoints/last.pt", "checkpoints/best.pt"):
        assert (run / name).is_file(), name
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["step"] == 20 and ckpt["meta"]["label_to_category"] == {"1": 1, "2": 2}
    assert {"optimizer", "scheduler", "scaler", "rng", "config"} <= set(ckpt)
    # the run refuses to be overwritten silently
    again = CliRunner().invoke(app, ["train", "maskrcnn", "--data", str(shapes_dataset),
                                     "--out", str(run)])
    assert again.exit_code == 2 and "--resume" in again.output


def _maskrcnn(ds: SegmentationDataset, config: dict):
    torch.manual_seed(0)
    return BUILDERS["maskrcnn"](ds.num_classes, ds.channels, config)


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(shapes_dataset, tmp_path,
                                                               tiny_model):
    cls = train_config_class("maskrcnn")
    cfg = build(cls, {"max_steps": 4, "batch_size": 2, "workers": 0, "lr": 0.02,
                      "warmup_steps": 2, "input_size": 64, "val_every": 0, "ckpt_every": 10,
                      "device": "cpu", "augment": "flip", "model": tiny_model})
    ds = SegmentationDataset(shapes_dataset, "train", input_size=64, augment="flip")
    straight = _maskrcnn(ds, tiny_model)
    fit(straight, ds, None, cfg, tmp_path / "a")
    interrupted = _maskrcnn(ds, tiny_model)
    summary = fit(interrupted, ds, None, cfg, tmp_path / "b", stop_after=3)  # mid-epoch
    assert summary["step"] == 3
    resumed = _maskrcnn(ds, tiny_model)  # a fresh process would rebuild the model like this
    fit(resumed, ds, None, cfg, tmp_path / "b", resume=True)
    a, b = straight.state_dict(), resumed.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    steps = [r["step"] for r in read_log(tmp_path / "b" / "log.jsonl")]
    assert steps == [3, 4]  # log_every 10: the stop and the end are logged, nothing twice


def test_weight_average_follows_its_decay_and_copies_integer_buffers():
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(3, 2), nn.BatchNorm1d(2))
    average = WeightAverage(model, decay=0.5)
    weights = []
    for _ in range(4):
        with torch.no_grad():
            model[0].weight.add_(1.0)
        model.train()(torch.randn(5, 3))  # running stats and num_batches_tracked move
        weights.append(model[0].weight.detach().clone())
        average.update_parameters(model)
    expected = weights[0]  # the first update copies; then d = min(0.5, (1 + n) / (10 + n))
    for n, current in enumerate(weights[1:], start=1):
        decay = min(0.5, (1 + n) / (10 + n))
        expected = expected + (current - expected) * (1 - decay)
    assert torch.allclose(average.module[0].weight, expected)
    assert not torch.allclose(average.module[0].weight, model[0].weight)
    assert int(average.module[1].num_batches_tracked) == int(model[1].num_batches_tracked) == 4
    assert not any(p.requires_grad for p in average.module.parameters())


def test_weight_average_is_validated_checkpointed_and_resumed_exactly(shapes_dataset,
                                                                      tmp_path):
    ds = SegmentationDataset(shapes_dataset, "train", input_size=64)
    val = SegmentationDataset(shapes_dataset, "val", input_size=64)
    cfg = _cfg(max_steps=4, ema_decay=0.9, val_every=4, ckpt_every=10)
    torch.manual_seed(0)
    straight = PixelModel()
    fit(straight, ds, val, cfg, tmp_path / "a")
    last = load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")
    assert last["ema"] == {"decay": 0.9, "updates": 4}
    assert torch.equal(last["train_model"]["conv.weight"], straight.conv.weight)
    assert not torch.equal(last["model"]["conv.weight"], straight.conv.weight)
    best = load_checkpoint(tmp_path / "a" / "checkpoints" / "best.pt")  # validated: the average
    assert torch.equal(best["model"]["conv.weight"], last["model"]["conv.weight"])
    torch.manual_seed(0)
    fit(PixelModel(), ds, None, cfg, tmp_path / "b", stop_after=3)
    fit(PixelModel(), ds, None, cfg, tmp_path / "b", resume=True)
    resumed = load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")
    for key in ("model", "train_model"):
        assert torch.equal(resumed[key]["conv.weight"], last[key]["conv.weight"]), key
    assert resumed["ema"] == last["ema"]


def test_nan_loss_stops_with_step_and_last_checkpoint(shapes_dataset, tmp_path):
    ds = SegmentationDataset(shapes_dataset, "train", input_size=64)
    with pytest.raises(TrainingDiverged) as err:
        fit(PixelModel(nan_after=2), ds, None, _cfg(max_steps=6), tmp_path / "r")
    message = str(err.value)
    assert "step 3" in message and "nan" in message
    assert str(tmp_path / "r" / "checkpoints" / "last.pt") in message and "(step 2)" in message
    assert load_checkpoint(tmp_path / "r" / "checkpoints" / "last.pt")["step"] == 2


def test_engine_is_model_agnostic_and_validates(shapes_dataset, tmp_path):
    ds = SegmentationDataset(shapes_dataset, "train", input_size=64)
    val = SegmentationDataset(shapes_dataset, "val", input_size=64)
    summary = fit(PixelModel(), ds, val, _cfg(max_steps=4, val_every=2), tmp_path / "r")
    records = read_log(tmp_path / "r" / "log.jsonl")
    assert [r["step"] for r in records if r["kind"] == "val"] == [2, 4]
    assert summary["best_mAP"] == max(r["segm"]["mAP"] for r in records if r["kind"] == "val")
    assert json.loads(json.dumps(records))  # every record is plain JSON


def test_schedule_warmup_multistep_and_cosine():
    cfg = build(TrainConfig, {"max_steps": 100, "warmup_steps": 10, "warmup_factor": 0.1,
                              "milestones": [0.5, 0.8]})
    assert lr_factor(0, cfg) == pytest.approx(0.1)
    assert lr_factor(5, cfg) == pytest.approx(0.55)
    assert lr_factor(10, cfg) == 1.0 and lr_factor(49, cfg) == 1.0
    assert lr_factor(50, cfg) == pytest.approx(0.1) and lr_factor(80, cfg) == pytest.approx(0.01)
    cos = build(TrainConfig, {"max_steps": 100, "warmup_steps": 0, "schedule": "cosine"})
    assert lr_factor(0, cos) == 1.0 and lr_factor(50, cos) == pytest.approx(0.5)
    assert lr_factor(100, cos) == pytest.approx(0.0, abs=1e-12)


def test_sampler_splits_ranks_and_resumes_mid_epoch():
    full = list(StepBatchSampler(10, 3, seed=7, start_step=0, max_steps=8))
    tail = list(StepBatchSampler(10, 3, seed=7, start_step=5, max_steps=8))
    assert full[5:] == tail
    epoch0 = [i for batch in full[:4] for e, i in batch if e == 0]
    assert sorted(epoch0) == list(range(10))  # 4 steps of ≤3 cover the epoch once
    ranks = [[i for b in StepBatchSampler(10, 2, seed=1, start_step=0, max_steps=3, rank=r,
                                          world_size=2) for _, i in b] for r in (0, 1)]
    assert sorted(ranks[0] + ranks[1]) == list(range(10)) and not set(ranks[0]) & set(ranks[1])


def test_bad_config_values_are_user_errors(shapes_dataset, tmp_path):
    runner = CliRunner()
    for flags, text in ((["--set", "optimizer=adam"], "optimizer"),
                        (["--set", "batch_size=0"], "batch_size"),
                        (["--set", "ema_decay=1"], "ema_decay"),
                        (["--set", "model.backbon=resnet18"], "model.backbone"),
                        (["--device", "tpu"], "device")):
        result = runner.invoke(app, ["train", "maskrcnn", "--data", str(shapes_dataset),
                                     "--out", str(tmp_path / "x"), *flags])
        assert result.exit_code == 2, result.output
        assert text in result.output and "Traceback" not in result.output


def test_cli_resume_continues_a_copied_run(tiny_run, shapes_dataset, tmp_path):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(tiny_run, run)
    result = CliRunner().invoke(app, ["train", "maskrcnn", "--data", str(shapes_dataset),
                                      "--out", str(run), "--resume", "--quiet",
                                      "--set", "max_steps=21", "--set", "val_every=0"])
    assert result.exit_code == 0, result.output
    assert "for 21 steps" in result.output
    steps = [r["step"] for r in read_log(run / "log.jsonl") if r["kind"] == "train"]
    assert steps == list(range(1, 22))  # the saved config (log_every 1) was used
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 21


def test_checkpoints_carry_a_checksum_that_loading_verifies(tmp_path):
    from clutterkit.errors import UserError
    from clutterkit.train.checkpoint import CHECKPOINT_FORMAT, save_checkpoint

    payload = {"format": CHECKPOINT_FORMAT, "step": 3, "model": {"w": torch.arange(64.0)},
               "config": {"lr": 0.1, "milestones": [0.5]}, "best_mAP": float("nan")}
    path = tmp_path / "c.pt"
    save_checkpoint(payload, path)
    loaded = load_checkpoint(path)
    assert loaded["checksum"]["algorithm"] == "sha256" and torch.equal(loaded["model"]["w"],
                                                                       payload["model"]["w"])
    for tamper in ({"model": {"w": torch.arange(64.0) + 1}}, {"step": 4},
                   {"config": {"lr": 0.1, "milestones": [0.6]}}):
        torch.save({**loaded, **tamper}, path)  # a changed value keeps the old checksum
        with pytest.raises(UserError, match="damaged"):
            load_checkpoint(path)
    legacy = {k: v for k, v in payload.items()}  # written before checksums: loads unverified
    torch.save(legacy, path)
    assert load_checkpoint(path)["step"] == 3


def test_unknown_category_annotations_are_counted(shapes_dataset, tmp_path):
    import shutil

    from clutterkit.train.engine import run_training

    data = tmp_path / "data"
    shutil.copytree(shapes_dataset, data)
    path = data / "annotations" / "instances_train.json"
    coco = json.loads(path.read_text())
    coco["annotations"][0]["category_id"] = 99
    coco["annotations"][1]["category_id"] = 3  # the stuff category: not learned either
    path.write_text(json.dumps(coco))
    cfg = _cfg(max_steps=1, val_every=0)
    cls = train_config_class("maskrcnn")
    cfg = build(cls, {**{k: getattr(cfg, k) for k in ("max_steps", "batch_size", "workers",
                                                       "input_size", "val_every", "device")},
                      "model": {"backbone": "resnet18", "fpn_channels": 32}})
    summary = run_training("maskrcnn", data, tmp_path / "r", cfg, progress=False)
    assert summary["skipped_annotations"] == {"train": 2, "val": 0}
    assert json.loads((tmp_path / "r" / "run.json").read_text())["skipped_annotations"] == {
        "train": 2, "val": 0}


def test_typed_flags_reach_the_config_only_when_given(tmp_path, monkeypatch):
    """--seed/--device/--workers/--input override --config and --set when typed, as typed
    values; their defaults never override the config file."""
    import clutterkit.train.engine as engine

    seen = []

    def fake_run_training(model_name, data, out, cfg, **kwargs):
        seen.append(cfg)
        return {"best_mAP": None, "skipped_annotations": {"train": 0, "val": 0}, "step": 0,
                "seconds": 0.0, "world_size": 1, "loss": 0.0}

    monkeypatch.setattr(engine, "run_training", fake_run_training)
    config = tmp_path / "c.yaml"
    config.write_text("seed: 5\nworkers: 1\ndevice: cpu\n")
    base = ["train", "maskrcnn", "--data", str(tmp_path), "--out", str(tmp_path / "r"),
            "--config", str(config)]
    for extra, expected in (([], (5, 1, "cpu", "rgb")),
                            (["--seed", "3", "--workers", "0", "--input", "fused"],
                             (3, 0, "cpu", "fused")),
                            (["--set", "seed=7", "--seed", "0", "--device", "auto"],
                             (0, 1, "auto", "rgb"))):
        result = CliRunner().invoke(app, base + extra)
        assert result.exit_code == 0, result.output
        cfg = seen[-1]
        assert (cfg.seed, cfg.workers, cfg.device, cfg.input) == expected
        assert isinstance(cfg.seed, int) and isinstance(cfg.workers, int)
