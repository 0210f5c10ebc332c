"""train/predict.py: results load with COCO.loadRes, panoptic never overlaps, timing, empty."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import Dataset, read_png, rgb_to_ids
from clutterkit.evaluate.coco import coco_eval
from clutterkit.train.predict import panoptic_segments


def _predict(run, data, out, *extra):
    result = CliRunner().invoke(app, ["predict", str(run), "--data", str(data), "--split",
                                      "test", "--out", str(out), "--device", "cpu", *extra])
    assert result.exit_code == 0, result.output
    return result


def test_predictions_load_with_loadres_and_panoptic_is_consistent(tiny_run, shapes_dataset,
                                                                   tmp_path):
    out = tmp_path / "pred"
    result = _predict(tiny_run, shapes_dataset, out, "--score-threshold", "0.0",
                      "--panoptic-threshold", "0.0", "--ap")
    assert "predicted 2 images" in result.output
    assert "segm AP" in result.output and "0.95" in result.output and "disc" in result.output
    results = json.loads((out / "results.json").read_text())
    assert results, "the tiny model with box_score_thresh 0 returns detections"
    gt = Dataset(shapes_dataset).coco("test")
    dt = gt.loadRes(str(out / "results.json"))
    assert len(dt.getAnnIds()) == len(results)
    for r in results:
        assert r["category_id"] in (1, 2) and isinstance(r["segmentation"]["counts"], str)
        assert r["segmentation"]["size"] == [80, 80] and len(r["bbox"]) == 4
    metrics = coco_eval(gt, results, "segm")
    # COCO mAP is the mean over the ten IoU thresholds, and --ap printed this very value
    assert metrics["mAP"] == pytest.approx(np.mean(list(metrics["AP_by_iou"].values())))
    assert any(line.startswith("AP ") and line.endswith(f" {metrics['mAP']:.4f}")
               for line in result.output.splitlines())
    pan = json.loads((out / "panoptic.json").read_text())
    assert [a["image_id"] for a in pan["annotations"]] == [11, 12]
    for record in pan["annotations"]:
        ids = rgb_to_ids(read_png(out / "panoptic" / record["file_name"]))
        listed = {s["id"] for s in record["segments_info"]}
        assert set(np.unique(ids).tolist()) - {0} == listed
        stuff = [s for s in record["segments_info"] if s["category_id"] == 3]
        assert len(stuff) <= 1  # one background segment from the dataset's stuff class
    timing = json.loads((out / "timing.json").read_text())
    assert timing["images"] == 2 and timing["batch"] == 1 and timing["device"] == "cpu"
    assert timing["p50_ms"] > 0 and timing["fps"] > 0 and timing["input_size"] == 64


def test_no_detections_is_a_valid_result(tiny_run, shapes_dataset, tmp_path):
    out = tmp_path / "none"
    _predict(tiny_run, shapes_dataset, out, "--score-threshold", "1.1", "--checkpoint", "last")
    assert json.loads((out / "results.json").read_text()) == []
    gt = Dataset(shapes_dataset).coco("test")
    assert coco_eval(gt, [], "segm")["mAP"] == 0.0
    again = CliRunner().invoke(app, ["predict", str(tiny_run), "--out", str(out)])
    assert again.exit_code == 2 and "--overwrite" in again.output
    missing = CliRunner().invoke(app, ["predict", str(tiny_run), "--out", str(tmp_path / "x"),
                                       "--checkpoint", str(tmp_path / "nope.pt")])
    assert missing.exit_code == 2 and "no such file" in missing.output


def test_panoptic_segments_paint_by_score_without_overlap():
    a = np.zeros((10, 10), bool)
    a[2:8, 2:8] = True
    b = np.zeros((10, 10), bool)
    b[5:10, 5:10] = True
    dets = {"scores": np.array([0.9, 0.6, 0.2]), "category_ids": np.array([1, 2, 1]),
            "masks": np.stack([a, b, a])}
    ids, segments = panoptic_segments(dets, (10, 10), threshold=0.5, stuff_category_id=7)
    assert [s["category_id"] for s in segments] == [1, 2, 7]
    assert segments[0]["area"] == 36 and segments[1]["area"] == 25 - 9
    assert (ids[a] == 1).all() and int((ids == 2).sum()) == 16 and (ids > 0).all()


@pytest.fixture(scope="module")
def fitted_run(tmp_path_factory, dataset_builder, test_threads,
               learning_seed) -> tuple[Path, Path]:
    """(run, data): configs/train/tiny.yaml's Mask R-CNN fitted for 60 cosine-scheduled steps at
    64 px to 3 images and validated on them (``val_split=train``), so its logged AP is well
    above 0 on every kernel path (segm AP50 0.53–1.0 over 3 seeds × 2 paths; the earlier 20
    constant-lr steps gave 0.0–0.25)."""
    torch.set_num_threads(test_threads)
    root = tmp_path_factory.mktemp("fitted")
    data = dataset_builder(root / "data", num_train=3, num_val=1, num_test=1, seed=3)
    repo = Path(__file__).resolve().parents[2]
    args = ["train", "maskrcnn", "--data", str(data), "--out", str(root / "run"), "--quiet",
            "--config", str(repo / "configs/train/tiny.yaml"), "--device", "cpu",
            "--workers", "0", "--seed", str(learning_seed)]
    for key, value in {"input_size": 64, "max_steps": 60, "log_every": 10, "warmup_steps": 3,
                       "schedule": "cosine", "lr": 0.03, "val_every": 60, "val_split": "train",
                       "ckpt_every": 60, "model.rpn_batch_size_per_image": 64,
                       "model.box_batch_size_per_image": 32,
                       "model.anchor_sizes": [8, 16, 32, 64, 128],
                       "model.box_score_thresh": 0.0}.items():
        args += ["--set", f"{key}={json.dumps(value)}"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return root / "run", data


@pytest.mark.learning
def test_predict_ap_reproduces_the_ap_train_logged(fitted_run, tmp_path, expect):
    """One scoring rule: `predict --ap` on a split and the checkpoint of a validation gives
    exactly the AP `train` logged there, with predict's default threshold."""
    from clutterkit.train.engine import load_checkpoint, read_log
    from clutterkit.train.predict import predict_run

    run, data = fitted_run
    logged = [r for r in read_log(run / "log.jsonl") if r["kind"] == "val"][-1]
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == logged["step"] == 60
    expect("logged segm AP50", logged["segm"]["AP50"], above=0.2)  # a test that can fail
    expect("logged bbox AP50", logged["bbox"]["AP50"], above=0.2)
    summary = predict_run(run, data, "train", tmp_path / "p", checkpoint="last", device="cpu",
                          ap=True)
    for iou_type in ("segm", "bbox"):
        for key in ("mAP", "AP50", "AP75", "AP_by_iou", "AR", "num_results"):
            assert summary["metrics"][iou_type][key] == logged[iou_type][key], (iou_type, key)
    assert summary["score_threshold"] == 0.0 and summary["detections"] > 0
    cli = CliRunner().invoke(app, ["predict", str(run), "--data", str(data), "--split", "train",
                                   "--checkpoint", "last", "--out", str(tmp_path / "q"),
                                   "--device", "cpu", "--ap", "--quiet"])
    assert cli.exit_code == 0, cli.output
    assert f"{logged['segm']['mAP']:.4f}" in cli.output
    assert f"bbox AP {logged['bbox']['mAP']:.4f}" in cli.output


def test_num_and_max_images_limit_the_images(tiny_run, shapes_dataset, tmp_path):
    for flag in ("--num", "--max-images"):
        result = _predict(tiny_run, shapes_dataset, tmp_path / flag.strip("-"), flag, "1",
                          "--quiet")
        assert "predicted 1 images" in result.output
        timing = json.loads((tmp_path / flag.strip("-") / "timing.json").read_text())
        assert timing["images"] == 1


def test_a_yolact_run_that_validates_with_detections_predicts_them_by_default(shapes_dataset,
                                                                             tmp_path):
    """Issue 20: a trained YOLACT++'s re-scored scores (class score × predicted mask IoU) can
    all sit below a fixed threshold; predict's default is the run's own, so every detection
    validation scored is one predict writes (this 2-step model's scores are 0.28–0.44, so it
    checks the rule, not that low-score regime)."""
    from clutterkit.train.engine import read_log

    run = tmp_path / "run"
    args = ["train", "yolact", "--data", str(shapes_dataset), "--out", str(run), "--device",
            "cpu", "--workers", "0", "--quiet"]
    for assignment in ("max_steps=2", "batch_size=2", "input_size=64", "val_every=2",
                       "ckpt_every=2", "warmup_steps=0", "model.backbone=resnet18",
                       "model.fpn_channels=32", "model.num_prototypes=4", "model.input_size=64",
                       "model.anchor_sizes=[8,16,32,64,128]", "model.dcn=false"):
        args += ["--set", assignment]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    logged = [r for r in read_log(run / "log.jsonl") if r["kind"] == "val"][-1]
    assert logged["segm"]["num_results"] > 0
    out = tmp_path / "pred"
    result = CliRunner().invoke(app, ["predict", str(run), "--split", "val", "--checkpoint",
                                      "last", "--out", str(out), "--device", "cpu", "--quiet"])
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    assert len(results) == logged["segm"]["num_results"]
