"""The report's sections: the source works' tables and figures, filled from the metrics.

Each ``*_section`` function turns one metrics block of :func:`clutterkit.evaluate.report.
evaluate_predictions` into a :class:`~clutterkit.evaluate.render.Section` (tables with
our numbers, the seed's table for reference, figures), or a "Not applicable" note. The
``*_row`` helpers and ``*_HEADER`` lists are shared with the comparison report, which puts
one row per evaluation under the same headers.
"""

from __future__ import annotations

from pathlib import Path

from clutterkit.evaluate.coco import IOU_THRESHOLDS
from clutterkit.evaluate.figures import (
    figure_ap_vs_iou,
    figure_histogram,
    figure_iou_distribution,
    figure_oos,
    figure_pr_curves,
)
from clutterkit.evaluate.grasps import SEED_TABLE_3
from clutterkit.evaluate.occlusion import SEED_TABLE1
from clutterkit.evaluate.reference import (
    SEED_000_TABLE1,
    SEED_000_TABLE2,
    SEED_000_TABLE3,
    SEED_002_TABLE2,
)
from clutterkit.evaluate.render import Figure, Section, Table, fmt
from clutterkit.evaluate.training import read_text


def ap_row(row: dict) -> list[str]:
    """The cells of one Table 1 row: AP at each IoU threshold, Mean@0.50, Mean@0.80."""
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
        rows = [["all classes"] + ap_row(result["overall"])]
        rows += [[names.get(c, str(c))] + ap_row(r) for c, r in result["per_class"].items()]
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


def quality_row(name: str, q: dict) -> list[str]:
    """The cells of one Table 2 row (under :data:`QUALITY_HEADER`) of a mask-quality block."""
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
    rows = [quality_row("all classes", quality)]
    rows += [quality_row(names.get(int(c), str(c)), q) for c, q in quality["per_class"].items()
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


def grab_row(name: str, ref: dict) -> list[str]:
    """The cells of one Table 3 row (under :data:`GRAB_HEADER`) of one grab-line reference."""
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
                                GRAB_HEADER, [grab_row(n, r) for n, r in refs.items()]))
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


def pq_cells(entry: dict | None) -> list[str]:
    """PQ, SQ, RQ ×100 with one decimal (``-`` each when ``entry`` is None)."""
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
        rows.append([label] + [c for _, g in groups for c in pq_cells(g["per_class"].get(cat_id))])
    for key, label in (("things", "Average (things)"), ("stuff", "Average (stuff)"),
                       ("all", "Average (all)")):
        rows.append([label] + [c for _, g in groups for c in pq_cells(g[key])])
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
        text = read_text(card)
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
