"""Reports: metrics.json, report.md and a self-contained report.html holding every table and
figure; the grasp grid and grab-line sections; compare and training-curve reports."""

from __future__ import annotations

import base64
import functools
import json
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from clutterkit.dataset import Dataset, Instance, Sample
from clutterkit.errors import UserError
from clutterkit.evaluate.compare import compare_evaluations
from clutterkit.evaluate.render import write_report
from clutterkit.evaluate.report import EvaluateConfig, evaluate_predictions
from clutterkit.evaluate.training import training_report
from clutterkit.grasp.grabline import grab_line_from_mask
from clutterkit.masks import decode_rle, encode_rle, mask_bbox

CATS = [{"id": 1, "name": "Target Cutting", "supercategory": "c", "isthing": 1},
        {"id": 2, "name": "Occluded Cutting", "supercategory": "c", "isthing": 1},
        {"id": 5, "name": "background", "supercategory": "b", "isthing": 0}]


@pytest.fixture()
def make_dataset(write_dataset, box_mask):
    """``make_dataset(root, generator="plants")`` → a :class:`Dataset` of four 64 x 64 'test'
    images (a priority cutting on top of an occluded one, the last image 'complex') with a
    card."""
    return functools.partial(_make_dataset, write_dataset, box_mask)


def _make_dataset(write_dataset, box_mask, root: Path, generator="plants") -> Dataset:
    samples = []
    for i in range(4):
        top = box_mask(8, 28, 8, 40, (64, 64))
        under = box_mask(20, 50, 30 + i, 44 + i, (64, 64))
        grasp = {"points": [[20.0, 10.0], [20.0, 26.0]], "rect": [20.0, 18.0, 16.0, 4.0, 90.0]}
        if generator == "cucumbers":  # the top mask's own grab line, moved by (+3, +4) px
            line = grab_line_from_mask(top).to_dict()
            grasp = {**line, "center": [line["center"][0] + 3, line["center"][1] + 4]}
        instances = [Instance(1, top, top, {"grasp": grasp, "grasp_alternatives": [],
                                             "priority": True}),
                     Instance(2, under & ~top, under, {"grasp": None, "priority": False})]
        samples.append(Sample(
            np.full((64, 64, 3), 40, np.uint8), instances,
            fields={"occlusion": "complex" if i == 3 else "normal"}, stuff_category_id=5))
    card = ("# Toy plants\n\nA tiny set for tests.\n\n## Structure\n\n"
            "images/ ...\n\n## Uses\n\nnone\n")
    return Dataset(write_dataset(root, samples, CATS, generator=generator, config={"num": 4},
                                 seed=7, card=card))


def make_predictions(dataset: Dataset, pred: Path, shift: int = 0) -> None:
    gt = dataset.load("test")
    pred.mkdir(parents=True)
    results = []
    for ann in gt["annotations"]:
        mask = np.roll(decode_rle(ann["segmentation"]), shift, axis=1)
        results.append({"image_id": ann["image_id"], "category_id": ann["category_id"],
                        "score": 0.9, "bbox": mask_bbox(mask), "segmentation": encode_rle(mask)})
    (pred / "results.json").write_text(json.dumps(results))
    pan = dataset.load("test", "panoptic")
    (pred / "panoptic").mkdir()
    for entry in pan["annotations"]:
        shutil.copy(dataset.root / "panoptic" / entry["file_name"], pred / "panoptic")
    (pred / "panoptic.json").write_text(json.dumps({"annotations": pan["annotations"]}))
    (pred / "timing.json").write_text(json.dumps({"images": 4, "mean_ms": 80.0, "p50_ms": 79.0,
                                                  "p90_ms": 90.0, "fps": 12.5, "device": "cpu",
                                                  "input_size": 64}))


def make_run(run: Path) -> None:
    run.mkdir()
    (run / "config.yaml").write_text("model: yolact\nlr: 0.001\n")
    lines = []
    for step in range(1, 21):  # the training engine's log.jsonl lines
        lines.append(json.dumps({"kind": "train", "step": step, "lr": 0.001, "loss": 2.0 / step,
                                 "losses": {"loss_mask": 1.0 / step}, "time": step * 0.1}))
        if step % 5 == 0:
            lines.append(json.dumps({"kind": "val", "step": step, "segm": {
                "mAP": step / 40, "AP_by_iou": {"0.50": step / 30}, "AR": 0.5},
                "bbox": {"mAP": step / 50}}))
    (run / "log.jsonl").write_text("\n".join(lines) + "\n")


class Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tables, self.figures, self.images, self.text = [], [], [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table":
            self.tables.append(attrs.get("id"))
        elif tag == "figure":
            self.figures.append(attrs.get("id"))
        elif tag == "img":
            self.images.append(attrs.get("src", ""))
        elif tag in ("link", "script"):
            raise AssertionError(f"external resource <{tag}> in a self-contained report")

    def handle_data(self, data):
        self.text.append(data)


def parse_html(path: Path) -> Collect:
    parser = Collect()
    parser.feed(path.read_text())
    for src in parser.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    return parser


@pytest.fixture()
def evaluated(tmp_path, make_dataset):
    dataset = make_dataset(tmp_path / "D")
    make_predictions(dataset, tmp_path / "P")
    make_run(tmp_path / "R")
    grasps = [{"annotation_id": a["id"], "rect": a["grasp"]["rect"], "score": 1.0}
              for a in dataset.load("test")["annotations"] if a.get("grasp")]
    (tmp_path / "G").mkdir()
    (tmp_path / "G" / "grasps.json").write_text(json.dumps(grasps))
    report = evaluate_predictions(tmp_path / "P", tmp_path / "D", "test", EvaluateConfig(),
                                  run_dir=tmp_path / "R", grasps=tmp_path / "G")
    out = tmp_path / "E"
    write_report(report, out)
    return tmp_path, json.loads((out / "metrics.json").read_text())


def test_html_holds_every_table_and_figure(evaluated):
    root, metrics = evaluated
    html = parse_html(root / "E" / "report.html")
    expected_tables = {"table-ap-segm", "table-ap-bbox", "table-ap-seed", "table-quality",
                       "table-quality-seed",
                       "table-panoptic", "table-panoptic-seed", "table-grasps", "table-oos"}
    expected_figures = {"fig-ap-vs-iou", "fig-pr-segm", "fig-pr-bbox", "fig-iou-distribution",
                        "fig-predictions", "fig-oos"}
    assert set(metrics["report"]["tables"]) == expected_tables
    assert set(metrics["report"]["figures"]) == expected_figures
    assert html.tables == metrics["report"]["tables"]
    assert html.figures == metrics["report"]["figures"]
    assert len(html.images) == len(expected_figures)
    text = "".join(html.text)
    assert "A tiny set for tests." in text and "Uses" not in text.split("Dataset card")[1][:200]
    assert "model: yolact" in text  # the run's config
    markdown = (root / "E" / "report.md").read_text()
    for figure in expected_figures:
        assert f"figures/{figure}.png" in markdown
        assert (root / "E" / "figures" / f"{figure}.png").is_file()


def test_gt_equal_predictions_score_perfectly(evaluated):
    _, m = evaluated
    assert set(m["ap"]["segm"]["overall"]["ap"].values()) == {1.0}
    assert m["quality"]["iou_matched"]["mean"] == 1.0
    assert m["quality"]["fps"] == 12.5
    assert m["panoptic"]["overall"]["things"]["pq"] == 1.0
    assert set(m["panoptic"]["by_occlusion"]) == {"normal", "complex"}
    assert m["grasps"]["accuracy"] == [[1.0] * 4] * 3  # 100 % rectangle metric
    assert m["grab_lines"]["applicable"] is False  # a plant set
    assert m["occlusion"]["all_images"]["amodal"] > 0
    assert m["run_config"] == {"model": "yolact", "lr": 0.001}
    assert m["inputs"]["num_detections"] == 8


def test_shifted_predictions_lower_the_numbers(tmp_path, make_dataset):
    dataset = make_dataset(tmp_path / "D")
    make_predictions(dataset, tmp_path / "P", shift=4)
    m = evaluate_predictions(tmp_path / "P", tmp_path / "D").metrics
    # the 32-px-wide top cutting shifted by 4 px: IoU = 28·20 / (36·20)
    top = [r for r in m["quality"]["per_gt"] if r["category_id"] == 1]
    assert all(r["iou"] == pytest.approx(28 / 36, abs=1e-6) for r in top)
    target = m["ap"]["segm"]["per_class"][1]  # the report's own dict, int keys
    assert target["ap"]["0.75"] == 1.0 and target["ap"]["0.80"] == 0.0  # IoU 0.778
    assert m["ap"]["segm"]["overall"]["mean_050"] < 1.0


def test_cucumber_set_gets_grab_line_table_and_figures(tmp_path, make_dataset):
    dataset = make_dataset(tmp_path / "D", generator="cucumbers")
    make_predictions(dataset, tmp_path / "P")
    report = evaluate_predictions(tmp_path / "P", tmp_path / "D")
    write_report(report, tmp_path / "E")
    grab = report.metrics["grab_lines"]
    assert grab["applicable"] and grab["num_priority"] == 4
    # the annotation's line is the mask's own line moved by (3, 4): a 5-px position error
    assert grab["references"]["annotation"]["position_px"]["mean"] == pytest.approx(5.0)
    assert grab["references"]["annotation"]["angle_deg"]["mean"] == pytest.approx(0.0)
    assert grab["references"]["gt_mask"]["position_px"]["mean"] == 0.0
    html = parse_html(tmp_path / "E" / "report.html")
    assert {"table-grab-lines", "table-grab-lines-seed"} <= set(html.tables)
    assert {"fig-grab-position", "fig-grab-angle"} <= set(html.figures)


def test_compare_and_training_reports(evaluated, tmp_path):
    root, _ = evaluated
    dataset = Dataset(root / "D")
    make_predictions(dataset, tmp_path / "P2", shift=3)
    write_report(evaluate_predictions(tmp_path / "P2", root / "D"), tmp_path / "E2")
    report = compare_evaluations([root / "E", tmp_path / "E2"], ["YRGBD", "YRGB"])
    write_report(report, tmp_path / "C")
    html = parse_html(tmp_path / "C" / "report.html")
    assert {"table-ap-segm", "table-quality", "table-panoptic", "table-grasps"} <= set(html.tables)
    assert {"fig-ap-vs-iou-segm", "fig-iou-distribution"} <= set(html.figures)
    assert report.metrics["summary"]["YRGBD"]["mask_mean_050"] == 1.0
    assert report.metrics["summary"]["YRGB"]["mask_mean_050"] < 1.0
    with pytest.raises(UserError, match="2 folders"):
        compare_evaluations([root / "E", tmp_path / "E2"], ["only-one"])
    with pytest.raises(UserError, match="metrics.json"):
        compare_evaluations([tmp_path / "nowhere"])

    run = training_report(root / "R")
    curves = run.metrics["curves"]
    assert curves["num_records"] == 24  # 20 train + 4 val lines
    assert curves["val"]["val/segm/mAP"][-1] == (20, 0.5)
    assert set(curves["val"]) == {"val/segm/mAP", "val/bbox/mAP"}
    assert set(curves["losses"]) == {"loss", "losses/loss_mask"}
    write_report(run, tmp_path / "T")
    html = parse_html(tmp_path / "T" / "report.html")
    assert html.tables == ["table-val-ap", "table-losses"] and html.figures == ["fig-training"]


def test_bad_inputs_are_user_errors(tmp_path, make_dataset):
    dataset = make_dataset(tmp_path / "D")
    with pytest.raises(UserError, match="no such prediction folder"):
        evaluate_predictions(tmp_path / "nope", tmp_path / "D")
    make_predictions(dataset, tmp_path / "P")
    with pytest.raises(UserError, match="no such split"):
        evaluate_predictions(tmp_path / "P", tmp_path / "D", "train")
    with pytest.raises(UserError, match="grasps"):
        evaluate_predictions(tmp_path / "P", tmp_path / "D", grasps=tmp_path / "missing")
    (tmp_path / "P" / "results.json").write_text("[]")  # a model with no detections
    m = evaluate_predictions(tmp_path / "P", tmp_path / "D").metrics
    assert m["ap"]["segm"]["overall"]["mean_050"] == 0.0
    assert m["quality"]["num_matched"] == 0


def test_split_without_any_gt_is_a_clear_result(tmp_path, write_dataset, box_mask):
    samples = [Sample(np.zeros((32, 32, 3), np.uint8), [], stuff_category_id=5)
               for _ in range(2)]
    write_dataset(tmp_path / "D", samples, CATS, generator="plants", config={})
    (tmp_path / "P").mkdir()
    square = box_mask(2, 9, 2, 9, (32, 32))
    (tmp_path / "P" / "results.json").write_text(json.dumps([  # one false positive
        {"image_id": 1, "category_id": 1, "score": 0.7, "segmentation": encode_rle(square)}]))
    report = evaluate_predictions(tmp_path / "P", tmp_path / "D")
    m = report.metrics
    assert m["ap"]["segm"]["overall"]["mean_050"] is None  # no GT: undefined, not 0
    assert m["quality"]["num_gt"] == 0 and m["quality"]["iou_all"]["mean"] is None
    assert m["occlusion"]["all_images"]["bbox"] == 0.0
    assert m["panoptic"]["applicable"] is False
    write_report(report, tmp_path / "E")
    assert parse_html(tmp_path / "E" / "report.html").tables


def test_panoptic_only_predictions(tmp_path, make_dataset):
    dataset = make_dataset(tmp_path / "D")
    make_predictions(dataset, tmp_path / "P")
    (tmp_path / "P" / "results.json").unlink()
    report = evaluate_predictions(tmp_path / "P", tmp_path / "D", config=EvaluateConfig(
        figure_dpi=40))
    m = report.metrics
    assert m["panoptic"]["overall"]["things"]["pq"] == 1.0
    assert "skipped" in m["ap"] and m["quality"]["applicable"] is False
    write_report(report, tmp_path / "E")
    assert "table-panoptic" in parse_html(tmp_path / "E" / "report.html").tables
    assert compare_evaluations([tmp_path / "E"]).metrics["summary"]["E"]["pq_things"] == 1.0
    (tmp_path / "P" / "panoptic.json").unlink()
    with pytest.raises(UserError, match="neither results.json nor panoptic.json"):
        evaluate_predictions(tmp_path / "P", tmp_path / "D")


def test_progress_reports_every_stage_once(tmp_path, make_dataset):
    from clutterkit.evaluate.report import STAGES

    dataset = make_dataset(tmp_path / "D")
    make_predictions(dataset, tmp_path / "P")
    for panoptic_only in (False, True):
        if panoptic_only:
            (tmp_path / "P" / "results.json").unlink()
        seen = []
        evaluate_predictions(tmp_path / "P", tmp_path / "D", config=EvaluateConfig(
            figure_dpi=30), progress=seen.append)
        assert tuple(seen) == STAGES


@pytest.mark.parametrize("grasps, message", [
    ({"grasps": []}, "expected a JSON list of grasps, got dict"),
    ([3], "entry 0 is not an object"),
    ([{"annotation_id": "1", "rect": None}], "entry 0 annotation_id '1' is not an id"),
    ([{"annotation_id": 1, "rect": [1, 2, 3, 4]}], "entry 0 rect [1, 2, 3, 4] is not"),
    ([{"annotation_id": 1, "rect": [1, 2, 3, 4, float("nan")]}], "is not [cx, cy"),
    ([{"annotation_id": 1, "rect": None, "score": float("inf")}], "score inf is not"),
])
def test_bad_grasps_files_are_named(tmp_path, grasps, message, make_dataset):
    dataset = make_dataset(tmp_path / "D")
    make_predictions(dataset, tmp_path / "P")
    (tmp_path / "grasps.json").write_text(json.dumps(grasps))
    with pytest.raises(UserError) as err:
        evaluate_predictions(tmp_path / "P", tmp_path / "D", grasps=tmp_path / "grasps.json")
    assert message in str(err.value)
