"""``clutterkit evaluate``: the three documented forms through CliRunner, and clean errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import Dataset, Instance, Sample

CATS = [{"id": 1, "name": "cucumber", "supercategory": "x", "isthing": 1},
        {"id": 2, "name": "background", "supercategory": "x", "isthing": 0}]
runner = CliRunner()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, write_dataset, box_mask):
    root = tmp_path_factory.mktemp("cli")
    samples = [Sample(np.zeros((48, 48, 3), np.uint8),
                      [Instance(1, box_mask(4, 20, 4, 40, (48, 48))),
                       Instance(1, box_mask(26, 44, 10 + i, 30, (48, 48)))],
                      stuff_category_id=2) for i in range(2)]
    write_dataset(root / "D", samples, CATS, config={})
    dataset = Dataset(root / "D")
    gt, pan = dataset.load("test"), dataset.load("test", "panoptic")
    pred = root / "P"
    (pred / "panoptic").mkdir(parents=True)
    results = [{"image_id": a["image_id"], "category_id": 1, "score": 0.8, "bbox": a["bbox"],
                "segmentation": a["segmentation"]} for a in gt["annotations"]]
    (pred / "results.json").write_text(json.dumps(results))
    for entry in pan["annotations"]:
        shutil.copy(root / "D" / "panoptic" / entry["file_name"], pred / "panoptic")
    (pred / "panoptic.json").write_text(json.dumps({"annotations": pan["annotations"]}))
    run = root / "R"
    run.mkdir()
    (run / "config.yaml").write_text("model: maskrcnn\n")
    (run / "log.jsonl").write_text("\n".join(json.dumps(r) for r in [
        {"kind": "train", "step": 1, "loss": 3.0, "lr": 0.01},
        {"kind": "train", "step": 2, "loss": 2.0, "lr": 0.01},
        {"kind": "val", "step": 2, "segm": {"mAP": 0.25}}]) + "\n")
    return root


def invoke(*args):
    return runner.invoke(app, ["evaluate", *map(str, args)])


def one_error_line(result, text):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and text in lines[0], result.output


def test_short_and_long_forms(inputs, tmp_path):
    dpi = ["--set", "figure_dpi=40"]
    short = invoke(inputs / "P", "--data", inputs / "D", "--out", tmp_path / "E1", *dpi)
    assert short.exit_code == 0, short.output
    assert "mask AP 1.0000" in short.output and "PQ(things) 100.0" in short.output
    long = invoke("predictions", inputs / "P", "--data", inputs / "D", "--split", "test",
                  "--out", tmp_path / "E2", "--run", inputs / "R", *dpi)
    assert long.exit_code == 0, long.output
    options_first = invoke("--data", inputs / "D", inputs / "P", "--out", tmp_path / "E3", *dpi)
    assert options_first.exit_code == 0, options_first.output
    for name in ("E1", "E2", "E3"):
        for file in ("metrics.json", "report.md", "report.html"):
            assert (tmp_path / name / file).is_file()
    m = json.loads((tmp_path / "E2" / "metrics.json").read_text())
    assert m["run_config"] == {"model": "maskrcnn"} and m["config"]["figure_dpi"] == 40

    compare = invoke("compare", tmp_path / "E1", tmp_path / "E2", "--names", "A,B",
                     "--out", tmp_path / "C")
    assert compare.exit_code == 0, compare.output
    assert json.loads((tmp_path / "C" / "metrics.json").read_text())["names"] == ["A", "B"]
    run = invoke("run", inputs / "R", "--out", tmp_path / "T")
    assert run.exit_code == 0, run.output
    curves = json.loads((tmp_path / "T" / "metrics.json").read_text())["curves"]
    assert curves["val"]["val/segm/mAP"] == [[2, 0.25]]

    refused = invoke(inputs / "P", "--data", inputs / "D", "--out", tmp_path / "E1")
    one_error_line(refused, "not empty")
    again = invoke(inputs / "P", "--data", inputs / "D", "--out", tmp_path / "E1",
                   "--overwrite", *dpi)
    assert again.exit_code == 0, again.output
    one_error_line(invoke("compare", tmp_path / "E1", "--names", "A,B", "--out",
                          tmp_path / "C2"), "2 names for 1 folders")


def test_help_lists_the_subcommands():
    result = invoke("--help")
    assert result.exit_code == 0
    for word in ("predictions", "compare", "run"):
        assert word in result.output


def test_bad_input_is_one_line_and_exit_2(inputs, tmp_path):
    bad = tmp_path / "P"
    shutil.copytree(inputs / "P", bad)
    results = json.loads((bad / "results.json").read_text())
    results[0]["image_id"] = 999
    (bad / "results.json").write_text(json.dumps(results))
    one_error_line(invoke(bad, "--data", inputs / "D", "--out", tmp_path / "E"), "image_id 999")
    one_error_line(invoke(inputs / "P", "--data", tmp_path / "nothing", "--out", tmp_path / "E"),
                   "not a clutterkit dataset")
    one_error_line(invoke(inputs / "P", "--data", inputs / "D", "--out", tmp_path / "E",
                          "--set", "quality.score_treshold=0.3"), "score_threshold")
    one_error_line(invoke("run", tmp_path, "--out", tmp_path / "T"), "log.jsonl")
    assert not (tmp_path / "E").exists()
