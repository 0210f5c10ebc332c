"""Evaluation reports: ``metrics.json``, ``report.md`` and one self-contained ``report.html``.

Three entry points, one per ``clutterkit evaluate`` form:

* :func:`evaluate_predictions` — a prediction directory P against a dataset split: mask and
  box AP (seed 000 Table 1, Fig. 7b, PR curves), mask quality (000 Table 2, Fig. 8, plus
  Boundary IoU), grab-line accuracy on cucumber data (000 Table 3, Figs. 11–12), panoptic
  quality by occlusion level (002 Table 2), the grasp rectangle metric grid for a grasps file
  (002 Table 3), dataset occlusion statistics (002 Table 1);
* :func:`compare_evaluations` — several evaluation directories side by side (the seeds'
  tables have one row per model/dataset combination: YRGBD, YRGB, MRGBD, MRGB);
* :func:`training_report` — training curves from a run directory's ``log.jsonl`` (000 Fig. 7a).

Each builds a :class:`Report` (sections of tables and figures) that is written three ways
from the same content: ``metrics.json`` (every number), ``report.md`` (tables in markdown,
figures as ``figures/*.png``) and ``report.html`` (tables plus the same PNGs embedded as
base64, no external file). Figures are drawn with matplotlib's Agg canvas (no display).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from clutterkit import __version__
from clutterkit.config import to_dict
from clutterkit.dataset import Dataset, read_json, utc_now
from clutterkit.errors import UserError
from clutterkit.evaluate.grablines import GrabLineConfig, grab_line_accuracy
from clutterkit.evaluate.occlusion import SEED_TABLE1, occlusion_statistics
from clutterkit.evaluate.panoptic import panoptic_quality
from clutterkit.evaluate.quality import (
    IOU_THRESHOLDS,
    APConfig,
    QualityConfig,
    ap_tables,
    load_results,
    load_timing,
    mask_quality,
)
from clutterkit.outdir import atomic_write_bytes, atomic_write_json, atomic_write_text

SEED_000_TABLE1 = {
    "YRGBD": [0.7407, 0.7407, 0.7407, 0.7321, 0.7321, 0.7321, 0.7219, 0.6566, 0.3150, 0.00,
              0.6092, 0.4621],
    "YRGB": [0.7168, 0.7088, 0.7088, 0.7088, 0.7002, 0.7002, 0.6792, 0.5571, 0.2319, 0.00,
             0.5712, 0.3671],
    "MRGBD": [0.8855, 0.8855, 0.8855, 0.8855, 0.8642, 0.8258, 0.7772, 0.5255, 0.1365, 0.00,
              0.6671, 0.3598],
    "MRGB": [0.8864, 0.8835, 0.8835, 0.8835, 0.8378, 0.7902, 0.7172, 0.5675, 0.1504, 0.00,
             0.6600, 0.3588],
}
"""Seed 000 Table 1 (mask AP at IoU 0.50…0.95, Mean@0.50, Mean@0.80), quoted for reference."""

SEED_000_TABLE2 = {
    "YRGBD": ["0.8895", "0.0894", "93.62%", "11.62"],
    "YRGB": ["0.8677", "0.1500", "92.63%", "12.04"],
    "MRGBD": ["0.8526", "0.1449", "80.17%", "3.06"],
    "MRGB": ["0.8480", "0.1634", "78.33%", "3.83"],
}
"""Seed 000 Table 2 (mask IoU mean, STD, ratio of continuity, FPS), quoted for reference."""

SEED_000_TABLE3 = {
    "YRGBD": ["3.7941", "5.1552", "0.7357", "0.8860", "93.75%"],
    "YRGB": ["6.3814", "14.7962", "1.9502", "7.1231", "86.25%"],
    "MRGBD": ["7.8367", "15.3753", "1.7870", "5.1424", "83.75%"],
    "MRGB": ["9.2062", "17.6933", "2.1865", "6.5587", "91.25%"],
}
"""Seed 000 Table 3 (position error mean/STD px, angle error mean/STD °) and the text's share
of position errors under 10 px (section 3.3.2), quoted for reference."""

SEED_002_TABLE2 = {
    "Singularized Cutting": [85.8, 93.6, 91.7, 89.1, 94.5, 94.4],
    "Remains": [91.0, 94.0, 96.9, 86.0, 94.1, 91.4],
    "Occluded Cutting": [76.5, 88.5, 86.5, 72.0, 83.2, 86.5],
    "Target Cutting": [78.2, 89.9, 87.1, 86.8, 91.4, 95.0],
    "Average": [82.9, 91.5, 90.6, 83.5, 90.8, 91.8],
}
"""Seed 002 Table 2 (AdaptIS; PQ, SQ, RQ of thing classes ×100, normal then complex
occlusion), quoted for reference."""


@dataclass
class EvaluateConfig:
    """Settings of ``clutterkit evaluate`` (``--config FILE``, ``--set key.sub=value``)."""

    ap: APConfig = field(default_factory=APConfig)
    """COCO AP tables (seed 000 Table 1)."""
    quality: QualityConfig = field(default_factory=QualityConfig)
    """Per-GT mask IoU, continuity and Boundary IoU (seed 000 Table 2)."""
    grab_lines: GrabLineConfig = field(default_factory=GrabLineConfig)
    """Grab-line accuracy (seed 000 Table 3)."""
    figure_dpi: int = 100
    """Resolution of the PNG figures."""
    card_summary_lines: int = 40
    """At most this many lines of the dataset card's summary go into the report."""


# ----------------------------------------------------------------------------- report model


@dataclass
class Table:
    """One table: ``rows`` of cells (str or number) under ``header``."""

    id: str
    caption: str
    header: list[str]
    rows: list[list[Any]]
    note: str = ""


@dataclass
class Figure:
    """One PNG figure (bytes) with a caption."""

    id: str
    caption: str
    png: bytes


@dataclass
class Section:
    """A titled part of a report: text, tables and figures in that order."""

    title: str
    text: str = ""
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    preformatted: str = ""


@dataclass
class Report:
    """Everything a report shows; ``metrics`` is written verbatim as ``metrics.json``."""

    title: str
    metrics: dict
    sections: list[Section] = field(default_factory=list)


def fmt(value: Any, digits: int = 4, percent: bool = False) -> str:
    """A table cell: ``-`` for None/NaN, ``x.xxxx`` for floats, ``xx.x`` with ``percent``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)) and not percent:
        return str(int(value))
    if isinstance(value, (float, int, np.floating, np.integer)):
        return f"{100 * float(value):.{digits}f}" if percent else f"{float(value):.{digits}f}"
    return str(value)


def _markdown_table(table: Table) -> str:
    lines = [f"**{table.caption}**", "",
             "| " + " | ".join(table.header) + " |",
             "|" + "---|" * len(table.header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in table.rows]
    if table.note:
        lines += ["", f"*{table.note}*"]
    return "\n".join(lines)


def render_markdown(report: Report) -> str:
    """``report.md``: tables in markdown, figures as links to ``figures/<id>.png``."""
    out = [f"# {report.title}", ""]
    for section in report.sections:
        out += [f"## {section.title}", ""]
        if section.text:
            out += [section.text, ""]
        for table in section.tables:
            out += [_markdown_table(table), ""]
        for figure in section.figures:
            out += [f"![{figure.caption}](figures/{figure.id}.png)", "", f"*{figure.caption}*",
                    ""]
        if section.preformatted:
            out += ["```", section.preformatted.rstrip(), "```", ""]
    return "\n".join(out)


_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em}th,td{border:1px solid #bbb;
padding:3px 8px;text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}
caption{font-weight:bold;text-align:left;padding:4px 0}figure{margin:1em 0}
img{max-width:100%}figcaption{font-style:italic}pre{background:#f6f6f6;padding:8px;
overflow:auto}.note{font-size:90%;color:#555}"""


def render_html(report: Report) -> str:
    """``report.html``: one self-contained page (CSS inline, figures as base64 PNG)."""
    esc = html.escape
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           f"<title>{esc(report.title)}</title><style>{_CSS}</style></head><body>",
           f"<h1>{esc(report.title)}</h1>"]
    for section in report.sections:
        out.append(f"<section><h2>{esc(section.title)}</h2>")
        if section.text:
            out += [f"<p>{esc(p)}</p>" for p in section.text.split("\n\n")]
        for table in section.tables:
            out.append(f'<table id="{esc(table.id)}"><caption>{esc(table.caption)}</caption>')
            out.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in table.header)
                       + "</tr></thead><tbody>")
            for row in table.rows:
                out.append("<tr>" + "".join(f"<td>{esc(str(c))}</td>" for c in row) + "</tr>")
            out.append("</tbody></table>")
            if table.note:
                out.append(f'<p class="note">{esc(table.note)}</p>')
        for figure in section.figures:
            data = base64.b64encode(figure.png).decode("ascii")
            out.append(f'<figure id="{esc(figure.id)}"><img alt="{esc(figure.caption)}" '
                       f'src="data:image/png;base64,{data}"><figcaption>{esc(figure.caption)}'
                       "</figcaption></figure>")
        if section.preformatted:
            out.append(f"<pre>{esc(section.preformatted)}</pre>")
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out)


def write_report(report: Report, out: Path) -> None:
    """Write ``metrics.json``, ``report.md``, ``report.html`` and ``figures/*.png`` to ``out``.

    ``metrics["report"]`` lists the ids of every table and figure, so a reader (or a test)
    can check the HTML holds them all.
    """
    out = Path(out)
    report.metrics["report"] = {
        "tables": [t.id for s in report.sections for t in s.tables],
        "figures": [f.id for s in report.sections for f in s.figures]}
    for section in report.sections:
        for figure in section.figures:
            atomic_write_bytes(out / "figures" / f"{figure.id}.png", figure.png)
    atomic_write_json(out / "metrics.json", _jsonable(report.metrics))
    atomic_write_text(out / "report.md", render_markdown(report))
    atomic_write_text(out / "report.html", render_html(report))


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def check_out(out: Path, overwrite: bool) -> None:
    """Refuse (:class:`UserError`) an existing non-empty ``out`` unless ``overwrite``; touch
    nothing (call it before long work, :func:`prepare_out` after)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise UserError(f"--out {out}: folder is not empty; pass --overwrite to replace it")


def prepare_out(out: Path, overwrite: bool) -> Path:
    """Make ``out``; an existing non-empty folder is refused unless ``overwrite``, in which
    case it is emptied."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise UserError(f"--out {out}: folder is not empty; pass --overwrite to replace it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


# ----------------------------------------------------------------------------- figures


def _new_figure(width: float = 6.4, height: float = 4.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure

    fig = MplFigure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _legend(ax, **kwargs) -> None:
    """A legend only when something is labelled (matplotlib warns on an empty one)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kwargs)


def _png(fig, dpi: int) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def figure_pr_curves(curves: dict, title: str, dpi: int) -> bytes:
    """Precision–recall curves, one per IoU threshold (class-averaged)."""
    fig = _new_figure()
    ax = fig.add_subplot()
    for t, prec in curves["precision"].items():
        if prec is not None:
            ax.plot(curves["recall"], prec, label=f"IoU {t}")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02), title=title)
    _legend(ax, fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return _png(fig, dpi)


def figure_ap_vs_iou(series: dict[str, list[float | None]], title: str, dpi: int) -> bytes:
    """AP against IoU threshold, one line per named series (seed 000 Fig. 7b)."""
    fig = _new_figure()
    ax = fig.add_subplot()
    for name, values in series.items():
        ys = [np.nan if v is None else v for v in values]
        ax.plot(IOU_THRESHOLDS, ys, marker="o", label=name)
    ax.set(xlabel="IoU threshold", ylabel="AP", ylim=(0, 1.02), title=title)
    _legend(ax, fontsize=8)
    ax.grid(alpha=0.3)
    return _png(fig, dpi)


def figure_iou_distribution(samples: dict[str, list[float]], dpi: int) -> bytes:
    """Box plot and histogram with a normal curve of per-GT mask IoU (seed 000 Fig. 8)."""
    fig = _new_figure(9.0, 3.8)
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    names = list(samples)
    data = [np.asarray(samples[n], float) for n in names]
    if any(d.size for d in data):
        left.boxplot([d if d.size else [np.nan] for d in data], tick_labels=names)
    left.set(ylabel="mask IoU", ylim=(0, 1.02), title="Box plot")
    xs = np.linspace(0, 1, 200)
    for name, d in zip(names, data, strict=True):
        if not d.size:
            continue
        right.hist(d, bins=20, range=(0, 1), alpha=0.45, density=True, label=name)
        if d.std() > 0:
            right.plot(xs, np.exp(-0.5 * ((xs - d.mean()) / d.std()) ** 2)
                       / (d.std() * math.sqrt(2 * math.pi)))
    right.set(xlabel="mask IoU", ylabel="density", title="Histogram and normal curve")
    _legend(right, fontsize=8)
    return _png(fig, dpi)


def figure_histogram(samples: dict[str, dict], xlabel: str, title: str, dpi: int) -> bytes:
    """Bar histograms from precomputed ``{"edges", "counts"}`` per series (Figs. 11–12)."""
    fig = _new_figure()
    ax = fig.add_subplot()
    n = max(len(samples), 1)
    for k, (name, hist) in enumerate(samples.items()):
        edges = np.asarray(hist["edges"], float)
        counts = np.asarray(hist["counts"], float)
        total = counts.sum()
        width = (edges[1] - edges[0]) / n if len(edges) > 1 else 1.0
        ax.bar(edges[:-1] + k * width, counts / total if total else counts, width=width,
               align="edge", label=name)
    ax.set(xlabel=xlabel, ylabel="share of grab lines", title=title)
    _legend(ax, fontsize=8)
    return _png(fig, dpi)


def figure_oos(per_image: list[dict], dpi: int) -> bytes:
    """Histograms of per-image OoS (bbox, convex, amodal)."""
    fig = _new_figure()
    ax = fig.add_subplot()
    for variant in ("bbox", "convex", "amodal"):
        values = [r[variant] for r in per_image if r[variant] is not None]
        if values:
            ax.hist(values, bins=20, range=(0, 1), alpha=0.45, label=variant)
    ax.set(xlabel="OoS", ylabel="images", title="Overlap of sum per image (seed 002 Eq. 1)")
    _legend(ax, fontsize=8)
    return _png(fig, dpi)


def figure_training(curves: dict, dpi: int) -> bytes:
    """Val mask AP and losses against iteration (seed 000 Fig. 7a)."""
    fig = _new_figure(9.0, 3.8)
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for name, points in curves["val"].items():
        if points:
            left.plot([p[0] for p in points], [p[1] for p in points], marker="o", label=name)
    left.set(xlabel="iteration", ylabel="AP", ylim=(0, 1.02), title="Validation AP")
    _legend(left, fontsize=7)
    for name, points in curves["losses"].items():
        if points:
            right.plot([p[0] for p in points], [p[1] for p in points], label=name)
    right.set(xlabel="iteration", ylabel="loss", title="Training losses")
    _legend(right, fontsize=7)
    return _png(fig, dpi)


# ----------------------------------------------------------------------------- sections


def _ap_row(row: dict) -> list[str]:
    return ([fmt(row["ap"].get(f"{t:.2f}")) for t in IOU_THRESHOLDS]
            + [fmt(row["mean_050"]), fmt(row["mean_080"])])


AP_HEADER = [f"{t:.2f}" for t in IOU_THRESHOLDS] + ["Mean@0.50", "Mean@0.80"]


def ap_section(ap: dict, names: dict[int, str], dpi: int) -> Section:
    """Seed 000 Table 1 (mask and box AP), Fig. 7b and the PR curves."""
    if "skipped" in ap:
        return Section("Mask and box AP (seed 000 Table 1, Fig. 7b)",
                       f"Not applicable: {ap['skipped']}.")
    max_dets = next((v["max_detections"] for v in ap.values() if "max_detections" in v), 100)
    section = Section("Mask and box AP (seed 000 Table 1, Fig. 7b)",
                      "AP at each IoU threshold from pycocotools' COCOeval precision array "
                      f"(area 'all', maxDets {max_dets}); Mean@0.50 is the mean over 0.50–0.95 "
                      "(COCO AP), Mean@0.80 over 0.80–0.95. '-' = no GT of that class.")
    series = {}
    for iou_type, label in (("segm", "Mask"), ("bbox", "Box")):
        result = ap.get(iou_type)
        if result is None:
            continue
        if "skipped" in result:
            section.text += f"\n\n{label} AP skipped: {result['skipped']}."
            continue
        rows = [["all classes"] + _ap_row(result["overall"])]
        rows += [[names.get(c, str(c))] + _ap_row(r) for c, r in result["per_class"].items()]
        section.tables.append(Table(f"table-ap-{iou_type}",
                                    f"{label} AP at specific IoU threshold "
                                    f"({result['num_detections']} detections)",
                                    ["Class"] + AP_HEADER, rows))
        series[label] = [result["overall"]["ap"].get(f"{t:.2f}") for t in IOU_THRESHOLDS]
        section.figures.append(Figure(f"fig-pr-{iou_type}",
                                      f"{label} precision–recall curves per IoU threshold",
                                      figure_pr_curves(result["pr_curves"],
                                                       f"{label} PR curves", dpi)))
    if series:
        section.tables.append(Table(
            "table-ap-seed", "Seed 000 Table 1 (mask AP, cucumbers) for reference",
            ["Combination"] + AP_HEADER,
            [[k] + [f"{v:.4f}" for v in vals] for k, vals in SEED_000_TABLE1.items()]))
        section.figures.insert(0, Figure("fig-ap-vs-iou", "AP against IoU threshold (Fig. 7b)",
                                         figure_ap_vs_iou(series, "AP vs IoU threshold", dpi)))
    return section


def _quality_row(name: str, q: dict) -> list[str]:
    cont = q["continuity"]
    fps = q.get("fps")
    return [name, fmt(q["iou_matched"]["mean"]), fmt(q["iou_matched"]["std"]),
            "-" if cont["pred_ratio"] is None else f"{100 * cont['pred_ratio']:.2f}%",
            "-" if fps is None else f"{fps:.2f}",
            fmt(q["iou_all"]["mean"]), fmt(q["iou_all"]["std"]),
            fmt(q["boundary_iou_matched"]["mean"]),
            "-" if cont["gt_ratio"] is None else f"{100 * cont['gt_ratio']:.2f}%",
            f"{q['num_matched']}/{q['num_gt']}"]


QUALITY_HEADER = ["", "Mean", "STD", "Ratio of continuity", "FPS", "Mean (all GT)",
                  "STD (all GT)", "Boundary IoU", "GT continuity", "matched/GT"]


def quality_section(quality: dict, names: dict[int, str], dpi: int) -> Section:
    """Seed 000 Table 2, Fig. 8, plus Boundary IoU and per-class rows."""
    if not quality.get("applicable", True):
        return Section("Mask quality (seed 000 Table 2, Fig. 8)",
                       f"Not applicable: {quality['reason']}.")
    s = quality["settings"]
    section = Section(
        "Mask quality (seed 000 Table 2, Fig. 8)",
        f"Per GT the best-match mask IoU with a same-class prediction scoring ≥ "
        f"{s['score_threshold']}. Mean/STD over matched GT (IoU > {s['match_iou']}) as the "
        "seed; 'all GT' counts unmatched GT as 0. Ratio of continuity: share of matched "
        "predicted masks with one 8-connected component (GT continuity: the same for the GT "
        "masks, which occluders can split). Boundary IoU: Cheng et al. 2021, band "
        f"{s['boundary_dilation_ratio']} of the image diagonal.")
    rows = [_quality_row("all classes", quality)]
    rows += [_quality_row(names.get(int(c), str(c)), q) for c, q in quality["per_class"].items()
             if q["num_gt"]]
    section.tables.append(Table("table-quality", "Key parameters of the predicted masks' IoU",
                                QUALITY_HEADER, rows))
    section.tables.append(Table("table-quality-seed", "Seed 000 Table 2 (cucumbers) for "
                                "reference", ["Combination", "Mean", "STD",
                                              "Ratio of continuity", "FPS"],
                                [[k, *v] for k, v in SEED_000_TABLE2.items()]))
    t = quality.get("timing")
    if t:
        device = t.get("device_name") or t.get("device", "?")
        section.text += (f"\n\nTiming ({device}, input {t.get('input_size', '?')}, "
                         f"{t.get('images', '?')} images): mean {fmt(t.get('mean_ms'), 1)} ms, "
                         f"p50 {fmt(t.get('p50_ms'), 1)} ms, p90 {fmt(t.get('p90_ms'), 1)} ms.")
    section.figures.append(Figure(
        "fig-iou-distribution", "Distribution of per-GT mask IoU (Fig. 8; matched GT)",
        figure_iou_distribution({"matched": [r["iou"] for r in quality["per_gt"]
                                             if r["matched"]]}, dpi)))
    return section


def _grab_rows(name: str, ref: dict) -> list[str]:
    share = ref["share_position_below_px"]["share"]
    return [name, fmt(ref["position_px"]["mean"]), fmt(ref["position_px"]["std"]),
            fmt(ref["angle_deg"]["mean"]), fmt(ref["angle_deg"]["std"]),
            "-" if share is None else f"{100 * share:.2f}%", str(ref["position_px"]["count"])]


GRAB_HEADER = ["", "Mean position error/px", "STD position error/px", "Mean angle error/°",
               "STD angle error/°", "position < 10 px", "lines"]


def grab_section(grab: dict, dpi: int) -> Section:
    """Seed 000 Table 3 and Figs. 11–12, or a 'not applicable' note."""
    section = Section("Grab-line accuracy (seed 000 Table 3, Figs. 11–12)")
    if not grab.get("applicable"):
        section.text = f"Not applicable: {grab.get('reason')}."
        return section
    section.text = (f"{grab['num_priority']} GT priority cucumbers, {grab['num_matched']} "
                    f"matched (IoU > 0.5), {grab['num_without_line']} predicted masks without a "
                    "grab line. Reference 'annotation': the GT grab line of the annotation; "
                    "'gt_mask': the same method applied to the GT mask.")
    refs = grab["references"]
    section.tables.append(Table("table-grab-lines", "Accuracy evaluation of grab line",
                                GRAB_HEADER, [_grab_rows(n, r) for n, r in refs.items()]))
    section.tables.append(Table("table-grab-lines-seed", "Seed 000 Table 3 for reference",
                                ["Combination"] + GRAB_HEADER[1:-1],
                                [[k, *v] for k, v in SEED_000_TABLE3.items()]))
    section.figures.append(Figure("fig-grab-position", "Position errors (Fig. 11, 5 px bins)",
                                  figure_histogram({n: r["position_px"]["histogram"]
                                                    for n, r in refs.items()},
                                                   "position error (px)", "Position error",
                                                   dpi)))
    section.figures.append(Figure("fig-grab-angle", "Angle errors (Fig. 12, 2.5° bins)",
                                  figure_histogram({n: r["angle_deg"]["histogram"]
                                                    for n, r in refs.items()},
                                                   "angle error (°)", "Angle error", dpi)))
    return section


def _pq_cells(entry: dict | None) -> list[str]:
    if entry is None:
        return ["-", "-", "-"]
    return [fmt(entry.get(k), 1, percent=True) for k in ("pq", "sq", "rq")]


def panoptic_section(pq: dict) -> Section:
    """Seed 002 Table 2: PQ/SQ/RQ per class by occlusion level, things (and stuff) means."""
    section = Section("Panoptic quality (seed 002 Table 2)")
    if not pq.get("applicable", True):
        section.text = f"Not applicable: {pq.get('reason')}."
        return section
    levels = [lv for lv in ("normal", "complex") if lv in pq["by_occlusion"]]
    levels += [lv for lv in pq["by_occlusion"] if lv not in levels]
    groups = [(lv, pq["by_occlusion"][lv]) for lv in levels] + [("all images", pq["overall"])]
    header = ["Class"] + [f"{g} {m}" for g, _ in groups for m in ("PQ", "SQ", "RQ")]
    rows = []
    for cat_id, entry in pq["overall"]["per_class"].items():
        label = entry["name"] + ("" if entry["isthing"] else " (stuff)")
        rows.append([label] + [c for _, g in groups for c in _pq_cells(g["per_class"].get(cat_id))])
    for key, label in (("things", "Average (things)"), ("stuff", "Average (stuff)"),
                       ("all", "Average (all)")):
        rows.append([label] + [c for _, g in groups for c in _pq_cells(g[key])])
    section.text = (f"COCO panoptic definition (IoU > 0.5, void and crowd rules), values ×100. "
                    f"{pq['num_images']} images, {pq['images_without_prediction']} without a "
                    "prediction (scored as empty). Occlusion level from each image's "
                    "'occlusion' field.")
    section.tables.append(Table("table-panoptic", "Panoptic segmentation results", header, rows))
    section.tables.append(Table(
        "table-panoptic-seed", "Seed 002 Table 2 (AdaptIS on occluded plants) for reference",
        ["Class"] + [f"{g} {m}" for g in ("normal", "complex") for m in ("PQ", "SQ", "RQ")],
        [[k] + [f"{v:.1f}" for v in vals] for k, vals in SEED_002_TABLE2.items()]))
    return section


def grasp_section(grid: dict | None) -> Section:
    """Seed 002 Table 3: the rectangle metric grid, or 'not applicable'."""
    section = Section("Grasp rectangle metric (seed 002 Table 3)")
    if not grid or not grid.get("applicable", True):
        section.text = ("Not applicable: " + (grid or {}).get(
            "reason", "no grasps file given (--grasps G/grasps.json)") + ".")
        return section
    from clutterkit.evaluate.grasps import SEED_TABLE_3

    angles = grid["angle_thresholds_deg"]
    rows = []
    for t, row in zip(grid["iou_thresholds"], grid["accuracy"], strict=True):
        cells = []
        for a, v in zip(angles, row, strict=True):
            ref = SEED_TABLE_3.get(t, {}).get(a)
            ours = "-" if v is None else f"{100 * v:.0f}"
            cells.append(ours if ref is None else f"{ours} ({100 * ref:.0f})")
        rows.append([f"{t:.2f}"] + cells)
    section.text = (f"{grid['num_instances']} scoreable GT instances, {grid['num_predicted']} "
                    f"with a predicted rectangle, {grid['num_no_grasp']} 'no grasp', "
                    f"{grid['num_unmatched']} without a prediction. Exact polygon IoU, angles "
                    "modulo 180°. In brackets: the seed's Table 3.")
    timing = grid.get("timing") or {}
    if timing.get("ms_per_image") is not None:
        section.text += (f" Grasp detection runtime {timing['ms_per_image']:.1f} ms per image "
                         "(the seed: 15 ms on a Xeon Silver 4216).")
    section.tables.append(Table("table-grasps", "Rectangle metric [%]",
                                ["IoU"] + [f"Angle {a:g}°" for a in angles], rows))
    return section


def occlusion_section(occ: dict, dpi: int) -> Section:
    """Seed 002 Table 1: mean OoS of the split beside the seed's reference rows."""
    rows = [[r["dataset"], f"{r['bbox']:.2f}", f"{r['convex']:.2f}", "-", "-"]
            for r in SEED_TABLE1]
    for label, block in [("this split", occ)] + [(f"this split ({lv} occlusion)", b)
                                                  for lv, b in occ["by_occlusion"].items()]:
        m = block["all_images"]
        rows.append([f"{label}, all images", fmt(m["bbox"], 2), fmt(m["convex"], 2),
                     fmt(m["amodal"], 2), str(m["images"])])
        m = block["multi_instance_images"]
        rows.append([f"{label}, ≥ 2 instances", fmt(m["bbox"], 2), fmt(m["convex"], 2),
                     fmt(m["amodal"], 2), str(m["images"])])
    vf = occ["visible_fraction"]["mean"]
    section = Section("Dataset occlusion statistics (seed 002 Table 1)",
                      "Average OoS (Eq. 1) over the split's images: bbox and convex hull of the "
                      "visible masks (the seed's columns) and the amodal masks (exact). "
                      f"Instances per image: mean {fmt(occ['instances_per_image']['mean'], 2)}, "
                      f"max {occ['instances_per_image']['max']}; mean visible fraction "
                      f"{fmt(vf, 3)}.")
    section.tables.append(Table("table-oos", "Comparison of the OoS measure",
                                ["Dataset", "Bbox", "Convex", "Amodal", "images"], rows))
    section.figures.append(Figure("fig-oos", "OoS per image", figure_oos(occ["per_image"], dpi)))
    return section


def card_summary(root: Path, manifest: dict, max_lines: int) -> str:
    """The dataset card's summary: its text after the YAML front matter up to the second
    ``##`` heading (at most ``max_lines`` lines), or a few manifest facts when ``card.md`` is
    absent."""
    card = Path(root) / "card.md"
    if card.is_file():
        lines, headings = [], 0
        text = card.read_text()
        if text.startswith("---\n"):  # YAML front matter (Hugging Face card metadata)
            end = text.find("\n---", 4)
            text = text[end + 4:] if end > 0 else text
        for line in text.splitlines():
            if line.startswith("## "):
                headings += 1
                if headings > 1:
                    break
            lines.append(line)
        return "\n".join(lines[:max_lines]).strip()
    cats = ", ".join(f"{c['id']} {c['name']}" for c in manifest.get("categories", []))
    return (f"generator: {manifest.get('generator')}\nimages: {manifest.get('num_images')}\n"
            f"splits: {manifest.get('splits')}\nseed: {manifest.get('seed')}\n"
            f"categories: {cats}\n(no card.md in {root})")


def _read_run_config(run_dir: Path | None) -> dict | None:
    if run_dir is None:
        return None
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise UserError(f"--run {run_dir}: no config.yaml (expected a `clutterkit train` run)")
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise UserError(f"{path}: not valid YAML ({err})") from None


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


# ----------------------------------------------------------------------------- entry points


def load_grasps(path: Path) -> list[dict]:
    """Predicted grasps from ``G/grasps.json`` (or a folder holding it): a list of entries
    with ``annotation_id``, ``rect`` ``[cx, cy, w, h, theta_deg]`` or None, optional ``score``;
    also accepted wrapped as ``{"grasps": [...]}``."""
    path = Path(path)
    if path.is_dir():
        path = path / "grasps.json"
    if not path.is_file():
        raise UserError(f"--grasps {path}: no such file (expected G/grasps.json from "
                        "`clutterkit grasp plants`)")
    data = read_json(path)
    if isinstance(data, dict):
        data = data.get("grasps", data.get("predictions"))
    if not isinstance(data, list):
        raise UserError(f"{path}: expected a list of grasps or {{'grasps': [...]}}")
    return data


def evaluate_predictions(pred_dir: Path, data_dir: Path, split: str = "test",
                         config: EvaluateConfig | None = None, run_dir: Path | None = None,
                         grasps: Path | None = None) -> Report:
    """Every metric that applies to prediction directory ``pred_dir`` on ``data_dir``/``split``.

    ``pred_dir`` holds ``results.json`` (COCO results, for AP, mask quality and grab lines),
    ``panoptic.json`` + ``panoptic/`` (for PQ) — at least one of the two — and
    ``timing.json`` (optional). ``grasps``: a grasps
    file for the rectangle metric grid. ``run_dir``: the training run whose config the
    report shows (found from P's records when not given). Returns the :class:`Report`.
    """
    config = config or EvaluateConfig()
    pred_dir, data_dir = Path(pred_dir), Path(data_dir)
    if not pred_dir.is_dir():
        raise UserError(f"{pred_dir}: no such prediction folder (write one with "
                        "`clutterkit predict R --data D --out P`)")
    dataset = Dataset(data_dir)
    if not dataset.manifest["splits"].get(split) or not dataset.instances_path(split).is_file():
        raise UserError(f"--split {split!r}: {data_dir} has no such split "
                        f"(it has {', '.join(dataset.splits()) or 'none'})")
    predict_record = _read_predict_record(pred_dir)
    if predict_record and predict_record.get("split") not in (None, split):
        raise UserError(f"{pred_dir / 'predict.json'}: the predictions are for split "
                        f"{predict_record['split']!r}; pass --split {predict_record['split']}")
    has_results = (pred_dir / "results.json").is_file()
    if not has_results and not (pred_dir / "panoptic.json").is_file():
        raise UserError(f"{pred_dir}: holds neither results.json nor panoptic.json (write them "
                        "with `clutterkit predict R --data D --out P`)")
    gt = dataset.load(split)
    names = {c["id"]: c["name"] for c in dataset.categories}
    timing = load_timing(pred_dir / "timing.json")
    if has_results:
        results = load_results(pred_dir / "results.json", gt)
        ap = ap_tables(gt, results, config.ap)
        quality = mask_quality(gt, results, config.quality, timing)
        # per_gt holds the best matches (ann_id, pred_index, iou) grab lines are scored on
        grab = grab_line_accuracy(dataset.manifest, gt, results, quality["per_gt"],
                                  config.grab_lines)
    else:  # a panoptic-only prediction: PQ, grasps and OoS still apply
        results = []
        reason = f"no {pred_dir / 'results.json'} (instance predictions)"
        ap = {"skipped": reason}
        quality = {"applicable": False, "reason": reason, "fps": (timing or {}).get("fps")}
        grab = {"applicable": False, "reason": reason}
    if (pred_dir / "panoptic.json").is_file():
        pq = panoptic_quality(dataset, split, pred_dir)
        pq["applicable"] = True
    else:
        pq = {"applicable": False, "reason": f"no {pred_dir / 'panoptic.json'}"}
    grid = None
    if grasps is not None:
        from clutterkit.evaluate.grasps import ground_truth_rects, rectangle_metric_grid

        grid = rectangle_metric_grid(load_grasps(grasps), ground_truth_rects(gt))
        grid["applicable"] = True
        timing_file = (Path(grasps) if Path(grasps).is_dir() else Path(grasps).parent) / \
            "timing.json"
        grid["timing"] = load_timing(timing_file)
    occlusion = occlusion_statistics(gt)
    run_dir = run_dir or _find_run_dir(predict_record)
    run_config = _read_run_config(run_dir)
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
    dpi = config.figure_dpi
    sections = [
        Section("Inputs", f"Predictions {pred_dir} on {data_dir} split '{split}' "
                f"({len(gt['images'])} images, {len(gt['annotations'])} GT instances, "
                f"{len(results)} detections), generator '{dataset.manifest.get('generator')}'."),
        ap_section(ap, names, dpi), quality_section(quality, names, dpi), grab_section(grab, dpi),
        panoptic_section(pq), grasp_section(grid), occlusion_section(occlusion, dpi),
        Section("Dataset card (summary)", preformatted=summary),
        Section("Configuration", preformatted=yaml.safe_dump(
            {"evaluate": to_dict(config), "run": run_config}, sort_keys=False)),
    ]
    return Report(f"clutterkit evaluation: {pred_dir.name} on {data_dir.name}/{split}",
                  metrics, sections)


def _load_metrics(path: Path) -> dict:
    path = Path(path)
    file = path / "metrics.json" if path.is_dir() else path
    if not file.is_file():
        raise UserError(f"{path}: no metrics.json (write one with `clutterkit evaluate P --data D "
                        "--out E`)")
    return read_json(file)


def _compare_summary(m: dict) -> dict:
    segm = (m["ap"].get("segm") or {}).get("overall", {})
    quality = m["quality"]
    applicable = quality.get("applicable", True)
    pq = m["panoptic"]
    return {"mask_mean_050": segm.get("mean_050"), "mask_mean_080": segm.get("mean_080"),
            "iou_mean": quality["iou_matched"]["mean"] if applicable else None,
            "continuity": quality["continuity"]["pred_ratio"] if applicable else None,
            "fps": quality.get("fps"),
            "pq_things": pq["overall"]["things"]["pq"] if pq.get("applicable") else None}


def compare_evaluations(dirs: list[Path], names: list[str] | None = None,
                        dpi: int = 100) -> Report:
    """Side-by-side tables and overlaid figures of several evaluation directories.

    ``dirs``: folders holding ``metrics.json`` from :func:`evaluate_predictions`; ``names``:
    one row label per folder (default: the folder names), e.g. ``YRGBD,YRGB,MRGBD,MRGB``.
    """
    if not dirs:
        raise UserError("evaluate compare: give at least one evaluation folder")
    names = names or [Path(d).name for d in dirs]
    if len(names) != len(dirs):
        raise UserError(f"--names: {len(names)} names for {len(dirs)} folders; give one per folder")
    loaded = [_load_metrics(Path(d)) for d in dirs]
    for d, m in zip(dirs, loaded, strict=True):
        if m.get("kind") != "predictions":
            raise UserError(f"{d}: metrics.json is not from `clutterkit evaluate P` "
                            f"(kind {m.get('kind')!r})")
    sections = []
    ap_section_ = Section("Mask and box AP (seed 000 Table 1, Fig. 7b)")
    for iou_type, label in (("segm", "Mask"), ("bbox", "Box")):
        rows, series = [], {}
        for name, m in zip(names, loaded, strict=True):
            result = m["ap"].get(iou_type)
            if result and "overall" in result:
                rows.append([name] + _ap_row(result["overall"]))
                series[name] = [result["overall"]["ap"].get(f"{t:.2f}") for t in IOU_THRESHOLDS]
        if rows:
            ap_section_.tables.append(Table(f"table-ap-{iou_type}",
                                            f"{label} AP at specific IoU threshold",
                                            ["Combination"] + AP_HEADER, rows))
            ap_section_.figures.append(Figure(f"fig-ap-vs-iou-{iou_type}",
                                              f"{label} AP against IoU threshold (Fig. 7b)",
                                              figure_ap_vs_iou(series, f"{label} AP", dpi)))
    sections.append(ap_section_)
    q = Section("Mask quality (seed 000 Table 2, Fig. 8)")
    qualities = [(n, m["quality"]) for n, m in zip(names, loaded, strict=True)
                 if m["quality"].get("applicable", True)]
    if qualities:
        q.tables.append(Table("table-quality", "Key parameters of the predicted masks' IoU",
                              ["Combination"] + QUALITY_HEADER[1:],
                              [_quality_row(n, qu) for n, qu in qualities]))
        q.figures.append(Figure(
            "fig-iou-distribution", "Distribution of per-GT mask IoU (Fig. 8)",
            figure_iou_distribution({n: [r["iou"] for r in qu["per_gt"] if r["matched"]]
                                     for n, qu in qualities}, dpi)))
    else:
        q.text = "Not applicable: no evaluation holds instance predictions."
    sections.append(q)
    grab = [(n, m["grab_lines"]) for n, m in zip(names, loaded, strict=True)
            if m["grab_lines"].get("applicable")]
    g = Section("Grab-line accuracy (seed 000 Table 3, Figs. 11–12)")
    if grab:
        g.tables.append(Table("table-grab-lines", "Accuracy evaluation of grab line "
                              "(reference: annotation)", ["Combination"] + GRAB_HEADER[1:],
                              [_grab_rows(n, gl["references"]["annotation"]) for n, gl in grab]))
        g.figures.append(Figure("fig-grab-position", "Position errors (Fig. 11)",
                                figure_histogram({n: gl["references"]["annotation"]
                                                  ["position_px"]["histogram"]
                                                  for n, gl in grab},
                                                 "position error (px)", "Position error", dpi)))
        g.figures.append(Figure("fig-grab-angle", "Angle errors (Fig. 12)",
                                figure_histogram({n: gl["references"]["annotation"]
                                                  ["angle_deg"]["histogram"] for n, gl in grab},
                                                 "angle error (°)", "Angle error", dpi)))
    else:
        g.text = "Not applicable: no evaluation holds grab-line results."
    sections.append(g)
    pq_rows = []
    for n, m in zip(names, loaded, strict=True):
        pq = m["panoptic"]
        if pq.get("applicable"):
            levels = pq["by_occlusion"]
            pq_rows.append([n] + _pq_cells(levels.get("normal", {}).get("things"))
                           + _pq_cells(levels.get("complex", {}).get("things"))
                           + _pq_cells(pq["overall"]["things"]))
    p = Section("Panoptic quality (seed 002 Table 2)")
    if pq_rows:
        p.tables.append(Table("table-panoptic", "Things averages ×100",
                              ["Combination"] + [f"{g} {k}" for g in ("normal", "complex", "all")
                                                 for k in ("PQ", "SQ", "RQ")], pq_rows))
    else:
        p.text = "Not applicable: no evaluation holds panoptic results."
    sections.append(p)
    grids = [(n, m["grasps"]) for n, m in zip(names, loaded, strict=True)
             if m.get("grasps", {}).get("applicable")]
    gs = Section("Grasp rectangle metric (seed 002 Table 3)")
    if grids:
        first = grids[0][1]
        header = ["Combination"] + [f"IoU {t:.2f} / {a:g}°" for t in first["iou_thresholds"]
                                    for a in first["angle_thresholds_deg"]]
        gs.tables.append(Table("table-grasps", "Rectangle metric [%]", header, [
            [n] + ["-" if v is None else f"{100 * v:.0f}" for row in g["accuracy"] for v in row]
            for n, g in grids]))
    else:
        gs.text = "Not applicable: no evaluation holds a grasp rectangle grid."
    sections.append(gs)
    metrics = {"kind": "compare", "clutterkit_version": __version__, "created": utc_now(),
               "inputs": [str(d) for d in dirs], "names": names,
               "summary": {n: _compare_summary(m) for n, m in zip(names, loaded, strict=True)}}
    return Report("clutterkit comparison: " + ", ".join(names), metrics, sections)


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
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as err:
            raise UserError(f"{path}: line {lineno} is not valid JSON ({err.msg})") from None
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
    config = _read_run_config(run_dir) if (run_dir / "config.yaml").is_file() else None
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
