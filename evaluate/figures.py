"""The report's figures, drawn with matplotlib's Agg canvas (no display) into PNG bytes.

Each function takes plain numbers (lists, dicts of the metrics) and a resolution in dpi and
returns the PNG's bytes; :mod:`clutterkit.evaluate.panel` draws the predictions panel.
"""

from __future__ import annotations

import io
import math

import numpy as np

from clutterkit.evaluate.coco import IOU_THRESHOLDS


def new_figure(width: float = 6.4, height: float = 4.0):
    """A matplotlib Figure of ``width`` × ``height`` inches on an Agg canvas (no display)."""
    # start-up: defers numpy, matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure  # start-up: defers numpy, matplotlib

    fig = MplFigure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _legend(ax, **kwargs) -> None:
    """A legend only when something is labelled (matplotlib warns on an empty one)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kwargs)


def png_bytes(fig, dpi: int) -> bytes:
    """PNG bytes of a matplotlib Figure at ``dpi`` (tight layout)."""
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def figure_pr_curves(curves: dict, title: str, dpi: int) -> bytes:
    """Precision–recall curves, one per IoU threshold (class-averaged)."""
    fig = new_figure()
    ax = fig.add_subplot()
    for t, prec in curves["precision"].items():
        if prec is not None:
            ax.plot(curves["recall"], prec, label=f"IoU {t}")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02), title=title)
    _legend(ax, fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return png_bytes(fig, dpi)


def figure_ap_vs_iou(series: dict[str, list[float | None]], title: str, dpi: int) -> bytes:
    """AP against IoU threshold, one line per named series (seed 000 Fig. 7b)."""
    fig = new_figure()
    ax = fig.add_subplot()
    for name, values in series.items():
        ys = [np.nan if v is None else v for v in values]
        ax.plot(IOU_THRESHOLDS, ys, marker="o", label=name)
    ax.set(xlabel="IoU threshold", ylabel="AP", ylim=(0, 1.02), title=title)
    _legend(ax, fontsize=8)
    ax.grid(alpha=0.3)
    return png_bytes(fig, dpi)


def figure_iou_distribution(samples: dict[str, list[float]], dpi: int) -> bytes:
    """Box plot and histogram with a normal curve of per-GT mask IoU (seed 000 Fig. 8)."""
    fig = new_figure(9.0, 3.8)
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
    return png_bytes(fig, dpi)


def figure_histogram(samples: dict[str, dict], xlabel: str, title: str, dpi: int) -> bytes:
    """Bar histograms from precomputed ``{"edges", "counts"}`` per series (Figs. 11–12)."""
    fig = new_figure()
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
    return png_bytes(fig, dpi)


def figure_oos(per_image: list[dict], dpi: int) -> bytes:
    """Histograms of per-image OoS (bbox, convex, amodal)."""
    fig = new_figure()
    ax = fig.add_subplot()
    for variant in ("bbox", "convex", "amodal"):
        values = [r[variant] for r in per_image if r[variant] is not None]
        if values:
            ax.hist(values, bins=20, range=(0, 1), alpha=0.45, label=variant)
    ax.set(xlabel="OoS", ylabel="images", title="Overlap of sum per image (seed 002 Eq. 1)")
    _legend(ax, fontsize=8)
    return png_bytes(fig, dpi)


def figure_training(curves: dict, dpi: int) -> bytes:
    """Val mask AP and losses against iteration (seed 000 Fig. 7a)."""
    fig = new_figure(9.0, 3.8)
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
    return png_bytes(fig, dpi)
