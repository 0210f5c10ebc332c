"""The one reader of each record file the toolkit writes and reads back: an evaluation's
``metrics.json`` (:func:`read_evaluation`) and a training run's ``log.jsonl``
(:func:`read_log`). Every package that reads them (compare, training curves, experiments,
the training loop's resume) goes through here, so a missing or broken file is one
:class:`~clutterkit.errors.UserError` line naming it, the same everywhere."""

from __future__ import annotations

import json
from pathlib import Path

from clutterkit.dataset import read_json
from clutterkit.errors import UserError

EVALUATION_SECTIONS = ("ap", "quality", "grab_lines", "panoptic", "grasps")
"""The objects every ``clutterkit evaluate P`` metrics.json holds (each a dict)."""


def read_text(path: Path) -> str:
    """A UTF-8 text file's content; :class:`UserError` naming the file when it cannot be
    read or is not UTF-8."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise UserError(f"{path}: not UTF-8 text (byte at offset {err.start})") from None
    except OSError as err:
        raise UserError(f"{path}: cannot be read ({err.strerror})") from None


def read_evaluation(path: Path | str) -> dict:
    """The ``metrics.json`` of a ``clutterkit evaluate P`` folder (or the file itself): a dict
    with ``kind`` ``"predictions"``, ``inputs``, ``categories`` and the
    :data:`EVALUATION_SECTIONS` (``ap``: per IoU type, ``overall`` AP values as fractions;
    ``quality``, ``grab_lines``, ``panoptic``, ``grasps``: each with ``applicable``).

    Raises :class:`UserError` when it is absent, not JSON, not from ``evaluate P`` (its
    ``kind``), or lacks one of the sections.
    """
    path = Path(path)
    file = path / "metrics.json" if path.is_dir() else path
    if not file.is_file():
        raise UserError(f"{path}: no metrics.json (write one with `clutterkit evaluate P --data D "
                        "--out E`)")
    metrics = read_json(file)
    kind = metrics.get("kind") if isinstance(metrics, dict) else None
    if kind != "predictions":
        raise UserError(f"{path}: metrics.json is not from `clutterkit evaluate P` (kind {kind!r})")
    missing = [k for k in EVALUATION_SECTIONS if not isinstance(metrics.get(k), dict)]
    if missing:
        raise UserError(f"{file}: no {missing[0]!r} object; re-run `clutterkit evaluate P` to "
                        "rewrite it")
    return metrics


def read_log(path: Path | str) -> list[dict]:
    """The records of a training run's ``log.jsonl`` (one JSON object per line, blank lines
    skipped; ``[]`` when the file does not exist yet). The engine writes ``{"kind": "train",
    "step", "loss", "losses": {...}, "lr", "time", ...}`` and ``{"kind": "val", "step",
    ...validator fields}`` lines. :class:`UserError` naming the file and line for a line
    that is not JSON."""
    path = Path(path)
    if not path.is_file():
        return []
    records = []
    for lineno, line in enumerate(read_text(path).splitlines(), 1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            raise UserError(f"{path}: line {lineno} is not valid JSON ({err.msg})") from None
    return records
