"""``clutterkit evaluate compare E1 E2 …``: several evaluations side by side.

The seeds' tables have one row per model/dataset combination (YRGBD, YRGB, MRGBD, MRGB):
:func:`compare_evaluations` reads the ``metrics.json`` of each evaluation folder and puts
one row per folder under the same headers the single report uses
(:mod:`clutterkit.evaluate.sections`), with overlaid figures.
"""

from __future__ import annotations

from pathlib import Path

from clutterkit import __version__
from clutterkit.dataset import utc_now
from clutterkit.errors import UserError
from clutterkit.evaluate.coco import IOU_THRESHOLDS
from clutterkit.evaluate.figures import figure_ap_vs_iou, figure_histogram, figure_iou_distribution
from clutterkit.evaluate.records import read_evaluation
from clutterkit.evaluate.render import Figure, Report, Section, Table
from clutterkit.evaluate.sections import (
    AP_HEADER,
    GRAB_HEADER,
    QUALITY_HEADER,
    ap_row,
    grab_row,
    pq_cells,
    quality_row,
)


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


def _ap_section(names: list[str], loaded: list[dict], dpi: int) -> Section:
    """Mask and box AP per folder: tables and AP-vs-IoU curves."""
    ap_section_ = Section("Mask and box AP (seed 000 Table 1, Fig. 7b)")
    for iou_type, label in (("segm", "Mask"), ("bbox", "Box")):
        rows, series = [], {}
        for name, m in zip(names, loaded, strict=True):
            result = m["ap"].get(iou_type)
            if result and "overall" in result:
                rows.append([name] + ap_row(result["overall"]))
                series[name] = [result["overall"]["ap"].get(f"{t:.2f}") for t in IOU_THRESHOLDS]
        if rows:
            ap_section_.tables.append(Table(f"table-ap-{iou_type}",
                                            f"{label} AP at specific IoU threshold",
                                            ["Combination"] + AP_HEADER, rows))
            ap_section_.figures.append(Figure(f"fig-ap-vs-iou-{iou_type}",
                                              f"{label} AP against IoU threshold (Fig. 7b)",
                                              figure_ap_vs_iou(series, f"{label} AP", dpi)))
    return ap_section_


def _quality_section(names: list[str], loaded: list[dict], dpi: int) -> Section:
    """Mask IoU key parameters and per-GT IoU distributions."""
    q = Section("Mask quality (seed 000 Table 2, Fig. 8)")
    qualities = [(n, m["quality"]) for n, m in zip(names, loaded, strict=True)
                 if m["quality"].get("applicable", True)]
    if qualities:
        q.tables.append(Table("table-quality", "Key parameters of the predicted masks' IoU",
                              ["Combination"] + QUALITY_HEADER[1:],
                              [quality_row(n, qu) for n, qu in qualities]))
        q.figures.append(Figure(
            "fig-iou-distribution", "Distribution of per-GT mask IoU (Fig. 8)",
            figure_iou_distribution({n: [r["iou"] for r in qu["per_gt"] if r["matched"]]
                                     for n, qu in qualities}, dpi)))
    else:
        q.text = "Not applicable: no evaluation holds instance predictions."
    return q


def _grab_section(names: list[str], loaded: list[dict], dpi: int) -> Section:
    """Grab-line errors against the annotation, with histograms."""
    grab = [(n, m["grab_lines"]) for n, m in zip(names, loaded, strict=True)
            if m["grab_lines"].get("applicable")]
    g = Section("Grab-line accuracy (seed 000 Table 3, Figs. 11–12)")
    if grab:
        g.tables.append(Table("table-grab-lines", "Accuracy evaluation of grab line "
                              "(reference: annotation)", ["Combination"] + GRAB_HEADER[1:],
                              [grab_row(n, gl["references"]["annotation"]) for n, gl in grab]))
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
    return g


def _panoptic_section(names: list[str], loaded: list[dict], dpi: int) -> Section:
    """Things PQ/SQ/RQ on normal, complex and all test images."""
    pq_rows = []
    for n, m in zip(names, loaded, strict=True):
        pq = m["panoptic"]
        if pq.get("applicable"):
            levels = pq["by_occlusion"]
            pq_rows.append([n] + pq_cells(levels.get("normal", {}).get("things"))
                           + pq_cells(levels.get("complex", {}).get("things"))
                           + pq_cells(pq["overall"]["things"]))
    p = Section("Panoptic quality (seed 002 Table 2)")
    if pq_rows:
        p.tables.append(Table("table-panoptic", "Things averages ×100",
                              ["Combination"] + [f"{g} {k}" for g in ("normal", "complex", "all")
                                                 for k in ("PQ", "SQ", "RQ")], pq_rows))
    else:
        p.text = "Not applicable: no evaluation holds panoptic results."
    return p


def _grasp_section(names: list[str], loaded: list[dict], dpi: int) -> Section:
    """The grasp rectangle metric grid per folder."""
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
    return gs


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
    loaded = [read_evaluation(Path(d)) for d in dirs]
    sections = [build(names, loaded, dpi) for build in (
        _ap_section, _quality_section, _grab_section, _panoptic_section, _grasp_section)]
    metrics = {"kind": "compare", "clutterkit_version": __version__, "created": utc_now(),
               "inputs": [str(d) for d in dirs], "names": names,
               "summary": {n: _compare_summary(m) for n, m in zip(names, loaded, strict=True)}}
    return Report("clutterkit comparison: " + ", ".join(names), metrics, sections)
