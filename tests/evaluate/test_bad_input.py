"""``clutterkit evaluate`` with hostile inputs: nothing it did not write is deleted or
overwritten, every check runs before anything is touched, and each case ends in one
``error:`` line with exit code 2 (issue 14). Also the ``show`` panel command."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import Instance, Sample

CATS = [{"id": 1, "name": "cucumber", "supercategory": "x", "isthing": 1},
        {"id": 2, "name": "background", "supercategory": "x", "isthing": 0}]
runner = CliRunner()
FAST = ["--set", "figure_dpi=30", "--quiet"]


def tree(root: Path) -> dict[str, str]:
    """Every file under ``root`` (relative path → sha1), folders as ``/``-ended names."""
    out = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        out[rel + ("/" if path.is_dir() else "")] = (
            "" if path.is_dir() else hashlib.sha1(path.read_bytes()).hexdigest())
    return out


@pytest.fixture()
def world(tmp_path, write_dataset, box_mask):
    """D (dataset), P (predictions), E (an evaluation of P) and U (a user's folder)."""
    samples = [Sample(np.full((40, 40, 3), 60, np.uint8),
                      [Instance(1, box_mask(4, 16, 4, 30, (40, 40))),
                       Instance(1, box_mask(22, 36, 6 + 2 * i, 24, (40, 40)))],
                      stuff_category_id=2) for i in range(3)]
    write_dataset(tmp_path / "D", samples, CATS, config={})
    gt = json.loads((tmp_path / "D" / "annotations" / "instances_test.json").read_text())
    (tmp_path / "P").mkdir()
    results = [{"image_id": a["image_id"], "category_id": 1, "score": 0.9,
                "bbox": a["bbox"], "segmentation": a["segmentation"]}
               for k, a in enumerate(gt["annotations"]) if k != 3]
    (tmp_path / "P" / "results.json").write_text(json.dumps(results))
    ok = invoke(tmp_path / "P", "--data", tmp_path / "D", "--out", tmp_path / "E", *FAST)
    assert ok.exit_code == 0, ok.output
    (tmp_path / "U").mkdir()
    (tmp_path / "U" / "thesis.tex").write_text("years of work")
    return tmp_path


def invoke(*args):
    return runner.invoke(app, ["evaluate", *map(str, args)])


def refused(root: Path, args: list, text: str) -> None:
    """Run ``evaluate *args``: exit 2, one error line holding ``text``, tree unchanged."""
    before = tree(root)
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and text in lines[0], result.output
    assert tree(root) == before


def test_out_equal_to_or_holding_an_input_is_refused(world):
    for out in ("D", "P", "."):
        refused(world, [world / "P", "--data", world / "D", "--out", world / out, "--overwrite",
                        *FAST], "is or holds the input")
    refused(world, ["compare", world / "E", world / "E", "--out", world / "E", "--overwrite"],
            f"is or holds the input {world / 'E'}")
    refused(world, ["run", world / "D", "--out", world / "D", "--overwrite"], "is or holds")


def test_overwrite_of_a_foreign_folder_is_refused(world):
    refused(world, [world / "P", "--data", world / "D", "--out", world / "U", "--overwrite",
                    *FAST], "not a folder clutterkit wrote")
    assert (world / "U" / "thesis.tex").read_text() == "years of work"
    (world / "E" / "notes.txt").write_text("mine")
    refused(world, [world / "P", "--data", world / "D", "--out", world / "E", "--overwrite",
                    *FAST], "also holds files clutterkit did not write there (notes.txt)")


def test_existing_evaluation_needs_overwrite_and_is_then_replaced(world):
    refused(world, [world / "P", "--data", world / "D", "--out", world / "E", *FAST],
            "folder exists and is not empty; pass --overwrite")
    stale = world / "E" / "figures" / "fig-old.png"
    stale.write_bytes(b"old figure")
    again = invoke(world / "P", "--data", world / "D", "--out", world / "E", "--overwrite", *FAST)
    assert again.exit_code == 0, again.output
    assert not stale.exists()
    assert sorted(p.name for p in (world / "E").iterdir()) == [
        ".clutterkit.json", "figures", "metrics.json", "report.html", "report.md"]


def test_bad_results_are_refused_before_out_is_made(world):
    bad = world / "P2"
    shutil.copytree(world / "P", bad)
    results = json.loads((bad / "results.json").read_text())
    cases = {"score": (float("nan"), "score nan"),
             "segmentation": ({"size": [40, 40], "counts": "!!!!"}, "not an RLE character")}
    for field, (value, text) in cases.items():
        broken = [dict(r) for r in results]
        broken[1][field] = value
        (bad / "results.json").write_text(json.dumps(broken))
        refused(world, [bad, "--data", world / "D", "--out", world / "new"], text)
        assert not (world / "new").exists()


def test_show_draws_the_panel_and_refuses_to_overwrite(world):
    out = world / "panel.png"
    result = invoke("show", world / "P", "--data", world / "D", "--out", out, "--dpi", "30")
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # image 2 lost its second GT (entry 3 left out of P): IoU 1.0, 1.0, then (1 + 0) / 2
    assert "best 1 (1.00), median 3 (1.00), worst 2 (0.50)" in result.output
    refused(world, ["show", world / "P", "--data", world / "D", "--out", out],
            "file exists; pass --overwrite")
    refused(world, ["show", world / "P", "--data", world / "D", "--out",
                    world / "D" / "images" / "000000.png", "--overwrite"], "inside the clutterkit")
    assert invoke("show", world / "P", "--data", world / "D", "--out", out, "--overwrite",
                  "--num", "1", "--dpi", "30").exit_code == 0


def test_report_embeds_the_predictions_panel(world):
    metrics = json.loads((world / "E" / "metrics.json").read_text())
    assert "fig-predictions" in metrics["report"]["figures"]
    assert (world / "E" / "figures" / "fig-predictions.png").is_file()
    assert "worst: image 2, 0.500" in (world / "E" / "report.md").read_text()


def test_malformed_side_files_are_one_line_errors(world):
    bad = world / "P3"
    shutil.copytree(world / "P", bad)
    (bad / "timing.json").write_text('{"mean_ms": "fast"}')
    refused(world, [bad, "--data", world / "D", "--out", world / "new", *FAST],
            "'mean_ms' is 'fast'; expected a finite number >= 0")
    (bad / "timing.json").unlink()
    (bad / "results.json").write_bytes(b"\xff\xfe[")
    refused(world, [bad, "--data", world / "D", "--out", world / "new", *FAST], "not UTF-8")
    run = world / "R"
    run.mkdir()
    (run / "log.jsonl").write_bytes(b"\xff\xfe")
    refused(world, ["run", run, "--out", world / "new"], "log.jsonl: not UTF-8 text")
    (run / "log.jsonl").write_text('{"step": 1, "loss": 1.0}\n')
    (run / "config.yaml").write_bytes(b"\xff: [")
    refused(world, ["run", run, "--out", world / "new"], "config.yaml: not UTF-8 text")
    assert not (world / "new").exists()


def test_compare_refuses_foreign_or_damaged_metrics(world):
    (world / "U" / "metrics.json").write_text('{"kind": "run"}')
    refused(world, ["compare", world / "E", world / "U", "--out", world / "new"],
            "metrics.json is not from `clutterkit evaluate P` (kind 'run')")
    (world / "U" / "metrics.json").write_text('{"kind": "predictions", "ap": {}}')
    refused(world, ["compare", world / "E", world / "U", "--out", world / "new"],
            "no 'quality' object; re-run")
    assert not (world / "new").exists()
