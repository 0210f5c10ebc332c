"""``clutterkit evaluate P --data D``: every metric that applies, as one :class:`Report`.

:func:`evaluate_predictions` scores a prediction directory P against a dataset split: mask
and box AP (seed 000 Table 1, Fig. 7b, PR curves), mask quality (000 Table 2, Fig. 8, plus
Boundary IoU), a panel of predictions beside the GT (best, median and worst image by mask
IoU), grab-line accuracy on cucumber data (000 Table 3, Figs. 11–12), panoptic quality by
occlusion level (002 Table 2), the grasp rectangle metric grid for a grasps file (002
Table 3) and dataset occlusion statistics (002 Table 1). The other two report kinds live
beside it: :mod:`clutterkit.evaluate.compare` (several evaluations side by side) and
:mod:`clutterkit.evaluate.training` (training curves). :mod:`clutterkit.evaluate.render`
writes any of them as ``metrics.json``, ``report.md`` and ``report.html``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from clutterkit import __version__
from clutterkit.config import to_dict
from clutterkit.dataset import Dataset, read_json, utc_now
from clutterkit.errors import UserError
from clutterkit.evaluate.grablines import GrabLineConfig, grab_line_accuracy
from clutterkit.evaluate.grasps import ground_truth_rects, rectangle_metric_grid
from clutterkit.evaluate.occlusion import occlusion_statistics
from clutterkit.evaluate.panel import draw_panel, image_mean_iou, pick_images
from clutterkit.evaluate.panoptic import panoptic_quality
from clutterkit.evaluate.quality import (
    APConfig,
    QualityConfig,
    ap_tables,
    load_timing,
    mask_quality,
)
from clutterkit.evaluate.render import Figure, Report, Section
from clutterkit.evaluate.sections import (
    ap_section,
    card_summary,
    grab_section,
    grasp_section,
    occlusion_section,
    panoptic_section,
    quality_section,
)
from clutterkit.evaluate.training import read_run_config
from clutterkit.results import read_results

STAGES = ("results", "AP", "mask quality", "panel", "grab lines", "panoptic quality",
          "grasps", "occlusion", "figures")
"""The steps :func:`evaluate_predictions` reports to its ``progress`` callback, in order."""


@dataclass
class EvaluateConfig:
    """Settings of ``clutterkit evaluate`` (``--config FILE``, ``--set key.sub=value``)."""

    ap: APConfig = field(default_factory=APConfig)
    """COCO AP tables (seed 000 Table 1)."""
    quality: QualityConfig = field(default_factory=QualityConfig)
    """Per-GT mask IoU, continuity and Boundary IoU (seed 000 Table 2)."""
    grab_lines: GrabLineConfig = field(default_factory=GrabLineConfig)
    """Grab-line accuracy (seed 000 Table 3)."""
    figure_dpi: int = field(default=100, metadata={"min": 10, "max": 600})
    """Resolution of the PNG figures."""
    card_summary_lines: int = field(default=40, metadata={"min": 0})
    """At most this many lines of the dataset card's summary go into the report."""
    panel_images: int = field(default=3, metadata={"min": 0, "max": 12})
    """Images in the predictions panel, spread over the ranking by mean mask IoU (3: the
    best, the median and the worst; 0: no panel)."""


def _read_predict_record(pred_dir: Path) -> dict | None:
    """``P/predict.json`` (what `clutterkit predict` ran: checkpoint, step, split, …) or None."""
    path = pred_dir / "predict.json"
    if not path.is_file():
        return None
    data = read_json(path)
    return data if isinstance(data, dict) else None


def _find_run_dir(record: dict | None) -> Path | None:
    """The run a prediction folder came from: ``predict.json``'s ``run``, or the run folder
    holding its ``checkpoint`` (``R/checkpoints/best.pt``), when that run has a config.yaml."""
    if not record:
        return None
    candidates = [record.get("run")]
    if record.get("checkpoint"):
        ckpt = Path(record["checkpoint"])
        candidates += [ckpt.parent.parent, ckpt.parent]
    for run in candidates:
        if run and (Path(run) / "config.yaml").is_file():
            return Path(run)
    return None


def load_grasps(path: Path) -> list[dict]:
    """Predicted grasps from ``G/grasps.json`` (or a folder holding it), the list
    ``clutterkit grasp plants`` writes: entries with ``annotation_id`` (int or null),
    ``rect`` ``[cx, cy, w, h, theta_deg]`` (5 finite numbers) or null, optional finite
    ``score``. Raises :class:`UserError` naming the file, the entry and the field."""
    path = Path(path)
    if path.is_dir():
        path = path / "grasps.json"
    if not path.is_file():
        raise UserError(f"--grasps {path}: no such file (expected G/grasps.json from "
                        "`clutterkit grasp plants`)")
    data = read_json(path)
    if not isinstance(data, list):
        raise UserError(f"{path}: expected a JSON list of grasps, got {type(data).__name__}")

    def finite(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    for k, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise UserError(f"{path}: entry {k} is not an object")
        ann = entry.get("annotation_id")
        if ann is not None and (not isinstance(ann, int) or isinstance(ann, bool)):
            raise UserError(f"{path}: entry {k} annotation_id {ann!r} is not an id or null")
        rect = entry.get("rect")
        if rect is not None and (not isinstance(rect, list) or len(rect) != 5
                                 or not all(finite(v) for v in rect)):
            raise UserError(f"{path}: entry {k} rect {str(rect)[:60]} is not [cx, cy, w, h, "
                            "theta_deg] of 5 finite numbers or null")
        if "score" in entry and not finite(entry["score"]):
            raise UserError(f"{path}: entry {k} score {entry['score']!r} is not a finite number")
    return data


def check_inputs(pred_dir: Path, data_dir: Path, split: str = "test") -> Dataset:
    """Check what :func:`evaluate_predictions` reads, before anything is written: the
    prediction folder, the dataset and its split, and that the predictions are for that
    split. Returns the :class:`~clutterkit.dataset.Dataset`; raises :class:`UserError`."""
    pred_dir, data_dir = Path(pred_dir), Path(data_dir)
    if not pred_dir.is_dir():
        raise UserError(f"{pred_dir}: no such prediction folder (write one with "
                        "`clutterkit predict R --data D --out P`)")
    dataset = Dataset(data_dir)
    if not dataset.manifest["splits"].get(split) or not dataset.instances_path(split).is_file():
        raise UserError(f"--split {split!r}: {data_dir} has no such split "
                        f"(it has {', '.join(dataset.splits()) or 'none'})")
    record = _read_predict_record(pred_dir)
    if record and record.get("split") not in (None, split):
        raise UserError(f"{pred_dir / 'predict.json'}: the predictions are for split "
                        f"{record['split']!r}; pass --split {record['split']}")
    if not (pred_dir / "results.json").is_file() and not (pred_dir / "panoptic.json").is_file():
        raise UserError(f"{pred_dir}: holds neither results.json nor panoptic.json (write them "
                        "with `clutterkit predict R --data D --out P`)")
    return dataset


def panel_section(dataset: Dataset, gt: dict, results: list[dict], quality: dict,
                  config: EvaluateConfig) -> Section:
    """The predictions panel (:mod:`clutterkit.evaluate.panel`): predicted masks and scores
    beside the GT for the best, median and worst images by mean per-GT mask IoU."""
    section = Section("Predictions beside the ground truth")
    if not quality.get("applicable", True):
        section.text = f"Not applicable: {quality['reason']}."
        return section
    picks = pick_images(image_mean_iou(quality["per_gt"]), config.panel_images)
    if not picks:
        section.text = ("Not applicable: no image of the split has GT instances"
                        if config.panel_images else "Turned off (panel_images = 0).")
        return section
    threshold = config.quality.score_threshold
    section.text = (f"{len(picks)} images ranked by their mean per-GT mask IoU ("
                    + ", ".join(f"{p.label}: image {p.image_id}, {p.mean_iou:.3f}" for p in picks)
                    + f"). Left the GT masks, right the predictions scoring at least "
                    f"{threshold:g} with their scores; a prediction matched to a GT (IoU > "
                    f"{config.quality.match_iou:g}) has that GT's colour, the others are red.")
    section.figures.append(Figure("fig-predictions", "Predicted masks and scores beside the GT",
                                  draw_panel(dataset, gt, results, quality["per_gt"], picks,
                                             score_threshold=threshold,
                                             dpi=config.figure_dpi)))
    return section


def _instance_metrics(dataset, gt: dict, pred_dir: Path, timing: dict | None,
                      config: EvaluateConfig, step: Callable[[str], None]) -> tuple:
    """``(results, ap, quality, panel, grab)`` of ``pred_dir/results.json`` on ``gt``: AP
    tables, mask quality, the predictions panel and grab lines. A panoptic-only prediction
    (no results.json) gets each marked not applicable, and an empty panel."""
    if (pred_dir / "results.json").is_file():
        results = read_results(pred_dir / "results.json", gt)
        step("AP")
        ap = ap_tables(gt, results, config.ap)
        step("mask quality")
        quality = mask_quality(gt, results, config.quality, timing)
        step("panel")
        panel = panel_section(dataset, gt, results, quality, config)
        step("grab lines")
        # per_gt holds the best matches (ann_id, pred_index, iou) grab lines are scored on
        grab = grab_line_accuracy(dataset.manifest, gt, results, quality["per_gt"],
                                  config.grab_lines)
        return results, ap, quality, panel, grab
    for skipped in ("AP", "mask quality", "panel", "grab lines"):
        step(skipped)
    reason = f"no {pred_dir / 'results.json'} (instance predictions)"
    quality = {"applicable": False, "reason": reason, "fps": (timing or {}).get("fps")}
    return ([], {"skipped": reason}, quality, panel_section(dataset, gt, [], quality, config),
            {"applicable": False, "reason": reason})


def _grasp_grid(records: list[dict], gt: dict, grasps: Path) -> dict:
    """The rectangle metric grid of grasp ``records`` on ``gt``'s rectangles, with the CIP
    timing beside the grasps file (``grasps``: the file or its folder)."""
    grid = rectangle_metric_grid(records, ground_truth_rects(gt))
    grid["applicable"] = True
    grid["timing"] = load_timing((grasps if grasps.is_dir() else grasps.parent) / "timing.json")
    return grid


def evaluate_predictions(pred_dir: Path, data_dir: Path, split: str = "test",
                         config: EvaluateConfig | None = None, run_dir: Path | None = None,
                         grasps: Path | None = None,
                         progress: Callable[[str], None] | None = None) -> Report:
    """Every metric that applies to prediction directory ``pred_dir`` on ``data_dir``/``split``.

    ``pred_dir`` holds ``results.json`` (COCO results, for AP, mask quality, the panel and
    grab lines), ``panoptic.json`` + ``panoptic/`` (for PQ) — at least one of the two — and
    ``timing.json`` (optional). ``grasps``: a grasps file for the rectangle metric grid.
    ``run_dir``: the training run whose config the report shows (found from P's records
    when not given). ``progress``: called with each name of :data:`STAGES` as it starts.
    Returns the :class:`Report`.
    """
    config = config or EvaluateConfig()
    pred_dir, data_dir = Path(pred_dir), Path(data_dir)
    step = progress or (lambda name: None)
    dataset = check_inputs(pred_dir, data_dir, split)
    predict_record = _read_predict_record(pred_dir)
    grid_input = None if grasps is None else load_grasps(grasps)
    run_dir = run_dir or _find_run_dir(predict_record)
    run_config = read_run_config(run_dir)
    step("results")
    gt = dataset.load(split)
    names = {c["id"]: c["name"] for c in dataset.categories}
    timing = load_timing(pred_dir / "timing.json")
    dpi = config.figure_dpi
    results, ap, quality, panel, grab = _instance_metrics(dataset, gt, pred_dir, timing,
                                                          config, step)
    step("panoptic quality")
    if (pred_dir / "panoptic.json").is_file():
        pq = panoptic_quality(dataset, split, pred_dir)
        pq["applicable"] = True
    else:
        pq = {"applicable": False, "reason": f"no {pred_dir / 'panoptic.json'}"}
    step("grasps")
    grid = None if grid_input is None else _grasp_grid(grid_input, gt, Path(grasps))
    step("occlusion")
    occlusion = occlusion_statistics(gt)
    summary = card_summary(data_dir, dataset.manifest, config.card_summary_lines)

    metrics = {
        "kind": "predictions", "clutterkit_version": __version__, "created": utc_now(),
        "inputs": {"predictions": str(pred_dir), "data": str(data_dir), "split": split,
                   "generator": dataset.manifest.get("generator"),
                   "num_images": len(gt["images"]), "num_gt": len(gt["annotations"]),
                   "num_detections": len(results), "predict": predict_record,
                   "run": None if run_dir is None
                   else str(run_dir), "grasps": None if grasps is None else str(grasps)},
        "categories": dataset.categories, "config": to_dict(config),
        "ap": ap, "quality": quality, "grab_lines": grab, "panoptic": pq,
        "grasps": grid if grid is not None else {"applicable": False,
                                                 "reason": "no grasps file given"},
        "occlusion": occlusion, "dataset_card": summary, "run_config": run_config,
    }
    step("figures")
    sections = [
        Section("Inputs", f"Predictions {pred_dir} on {data_dir} split '{split}' "
                f"({len(gt['images'])} images, {len(gt['annotations'])} GT instances, "
                f"{len(results)} detections), generator '{dataset.manifest.get('generator')}'."),
        ap_section(ap, names, dpi), quality_section(quality, names, dpi), panel,
        grab_section(grab, dpi), panoptic_section(pq), grasp_section(grid),
        occlusion_section(occlusion, dpi),
        Section("Dataset card (summary)", preformatted=summary),
        Section("Configuration", preformatted=yaml.safe_dump(
            {"evaluate": to_dict(config), "run": run_config}, sort_keys=False)),
    ]
    return Report(f"clutterkit evaluation: {pred_dir.name} on {data_dir.name}/{split}",
                  metrics, sections)
