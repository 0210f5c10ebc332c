"""``clutterkit evaluate run R``: training curves from a run's ``log.jsonl`` (seed 000 Fig. 7a)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from clutterkit import __version__
from clutterkit.config import load_yaml
from clutterkit.dataset import utc_now
from clutterkit.errors import UserError
from clutterkit.evaluate.figures import figure_training
from clutterkit.evaluate.records import read_log, read_text
from clutterkit.evaluate.render import Figure, Report, Section, Table, fmt


def read_run_config(run_dir: Path | None) -> dict | None:
    """``R/config.yaml`` of a training run as a dict (None for no run); UserError when the
    run has no config.yaml or it is not UTF-8 YAML."""
    if run_dir is None:
        return None
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise UserError(f"--run {run_dir}: no config.yaml (expected a `clutterkit train` run)")
    return load_yaml(read_text(path), str(path))


def _flatten(record: dict, prefix: str = "") -> dict[str, Any]:
    flat = {}
    for key, value in record.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}/"))
        else:
            flat[name] = value
    return flat


_VAL_AP = re.compile(r"(val|valid).*(ap|map)|(ap|map).*val", re.IGNORECASE)


def read_training_log(run_dir: Path) -> dict:
    """Training curves from ``R/log.jsonl``: ``{"val": {key: [(step, AP)]}, "losses": {key:
    [(step, value)]}, "lr": [(step, lr)], "num_records"}``.

    Each line is one JSON object with ``step``; nested objects are flattened with ``/``, and
    the keys of a ``"kind": "val"`` record (the training engine's validation lines) get a
    ``val/`` prefix. Numeric keys containing ``loss`` (and not ``val``) are losses; numeric
    keys that name validation AP (``val`` and ``ap``/``map``, e.g. ``val/segm/mAP``) are val
    curves (per-class and per-IoU entries are left out).
    """
    path = Path(run_dir) / "log.jsonl"
    if not path.is_file():
        raise UserError(f"{run_dir}: no log.jsonl (expected a `clutterkit train` run folder)")
    val: dict[str, list] = {}
    losses: dict[str, list] = {}
    lr: list = []
    count = 0
    for record in read_log(path):
        if not isinstance(record, dict) or "step" not in record:
            continue
        count += 1
        step = record["step"]
        # The engine writes {"kind": "val", "step", "segm": {"mAP", …}, "bbox": {…}} lines.
        prefix = "val/" if record.get("kind") == "val" else ""
        for key, value in _flatten(record, prefix).items():
            if key in ("step", "val/step"):
                continue
            if key == "step" or isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            if value != value or value in (float("inf"), float("-inf")):
                continue
            if _VAL_AP.search(key) and "per_class" not in key and "by_iou" not in key.lower():
                val.setdefault(key, []).append((step, float(value)))
            elif "loss" in key.lower() and "val" not in key.lower():
                losses.setdefault(key, []).append((step, float(value)))
            elif key == "lr":
                lr.append((step, float(value)))
    return {"val": val, "losses": losses, "lr": lr, "num_records": count}


def training_report(run_dir: Path, dpi: int = 100) -> Report:
    """Seed 000 Fig. 7a from a run directory: val AP and losses against iteration, the run's
    config, and a table of the best val AP and the last losses."""
    run_dir = Path(run_dir)
    curves = read_training_log(run_dir)
    if not curves["num_records"]:
        raise UserError(f"{run_dir / 'log.jsonl'}: no record with a 'step' field")
    config = read_run_config(run_dir) if (run_dir / "config.yaml").is_file() else None
    rows = []
    for key, points in curves["val"].items():
        best = max(points, key=lambda p: p[1])
        rows.append([key, fmt(best[1]), str(best[0]), fmt(points[-1][1]), str(points[-1][0])])
    val_table = Table("table-val-ap", "Validation AP over training",
                      ["Metric", "best", "at step", "last", "at step"], rows,
                      "" if rows else "The log holds no validation AP entries.")
    loss_rows = [[k, fmt(p[0][1]), fmt(p[-1][1]), str(p[-1][0])]
                 for k, p in curves["losses"].items()]
    loss_table = Table("table-losses", "Training losses", ["Loss", "first", "last", "at step"],
                       loss_rows)
    section = Section("Training curves (seed 000 Fig. 7a)",
                      f"{curves['num_records']} log records from {run_dir / 'log.jsonl'}.",
                      [val_table, loss_table],
                      [Figure("fig-training", "Validation AP and losses against iteration",
                              figure_training(curves, dpi))])
    metrics = {"kind": "run", "clutterkit_version": __version__, "created": utc_now(),
               "inputs": {"run": str(run_dir)}, "curves": curves, "run_config": config}
    return Report(f"clutterkit training run: {run_dir.name}", metrics,
                  [section, Section("Configuration", preformatted=yaml.safe_dump(
                      config, sort_keys=False) if config else "(no config.yaml)")])
