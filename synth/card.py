"""The data card: a Markdown file with a Hugging Face style YAML header, made from the data.

Everything in the card is computed from the written annotations (image and annotation
records), not from the config: counts per split and class, instances per image, OoS
histograms and means beside the plant seed's Table 1 (``002_5fee67a01e17e683.txt``),
normal/complex occlusion counts, images that missed their targets. The resolved config is
quoted as provenance. :class:`CardStats` accumulates in one streaming pass, so the runner
fills it while writing the COCO files and ``clutterkit card D`` re-reads a finished dataset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from string import Template

import yaml

from clutterkit.dataset import MANIFEST, SPLITS, iter_parts, read_manifest
from clutterkit.outdir import atomic_write_text


@dataclass
class CardConfig:
    """Data-card settings a generator's config may carry (``--set card.license=…``)."""

    license: str | None = None
    """The card's ``license`` (an SPDX-style id, e.g. ``cc-by-4.0``). None: ``cc-by-4.0``
    for built-in procedural data; for data cut from user sources, ``other``, described as
    inheriting the sources' licences (the user must check them)."""


# Seed 002, Table 1: mean OoS (bbox, convex) of reference datasets.
TABLE1_REFERENCE = [
    ("COCO", 0.14, 0.07),
    ("Cityscapes", 0.15, 0.09),
    ("OCHuman", 0.25, 0.20),
    ("Occluded plants (normal occlusion)", 0.19, 0.13),
    ("Occluded plants (complex occlusion)", 0.28, 0.20),
]
OOS_BIN = 0.05
OOS_BINS = 14  # 0.00 … 0.70, the last bin open-ended

SOURCE_WORKS = {
    "plants": ("002_5fee67a01e17e683.txt", "Deep Learning-Based Occlusion Handling of Overlapped "
               "Plants for Robotic Grasping"),
    "cucumbers": ("000_ab76e0d81fdef510.txt", "Detection method for the cucumber robotic grasping "
                  "pose in clutter scenarios via instance segmentation"),
    "ycb": ("001_3a30fc69cbf3b219.txt", "Mak, Target Driven Object Grasping in Highly Cluttered "
            "Scenarios through Domain Randomization and Active Segmentation"),
    "sim": ("001_3a30fc69cbf3b219.txt", "Mak, Target Driven Object Grasping in Highly Cluttered "
            "Scenarios through Domain Randomization and Active Segmentation (section 4, the "
            "grasping simulation's own camera)"),
}

LIMITATIONS = {
    "plants": [
        "Built-in instances are procedural *Vaccinium*-like cuttings drawn with flat colours, "
        "not photographs; a model trained only on them meets a sim-to-real gap. Pass "
        "`--source` to composite real annotated instances instead.",
        "Composites are 2-D: no perspective, lighting interaction or contact between cuttings; "
        "shadows are a soft darkening of the background only.",
        "Ground-truth grasps exist only for procedural cuttings (their stem geometry is known); "
        "instances cut from user images carry `grasp: null`.",
        "Occlusion classes follow the seed's rules exactly on the generated geometry; a human "
        "annotator may judge tiny overlaps differently.",
    ],
    "cucumbers": [
        "Procedural cucumber meshes stand in for real cucumbers; rendering has no cast shadows.",
        "Depth is rendered, then degraded by a D435-like artefact model and filtered (temporal "
        "+ hole filling); real sensor artefacts differ.",
        "F-RGBD (seed 000 Eq. 1): D = 255·clip((z − fusion.near_m)/(fusion.far_m − "
        "fusion.near_m), 0, 1), near dark (255 − D when near_dark is false), no reading → 0; "
        "C_k = α·channel_k + D; F = 255·(C − min C)/(max C − min C) over all pixels and "
        "channels of the image. `alpha: auto` maximises Eq. 2's g subject to mean "
        "|chroma(F) − chroma(RGB)|/255 ≤ fusion.max_distortion.",
        "The grab line from a mask (seed method) and the GT grab line (cross-section at half "
        "the 3-D centreline) differ by a few pixels for cucumbers tilted in the pile, because "
        "of perspective.",
    ],
    "ycb": [
        "Without `objects.root`, objects are procedural stand-ins with the real dimensions and "
        "dominant colours, not the scanned YCB meshes.",
        "The background texture is composited as a 2-D underlay behind the rendered objects "
        "(as in the thesis); there are no cast shadows.",
        "Real YCB meshes collide as their V-HACD pieces (PyBullet layout) or as one convex "
        "hull (official layout); objects whose visual mesh or texture is missing fall back to "
        "the collision mesh and a flat colour (see *Sources and licence*).",
    ],
    "sim": [
        "Frames of the grasping simulation (`clutterkit sim grasp`): its one table, trays, "
        "light and overhead camera, with no randomisation of any of them. A model trained "
        "here is fitted to that simulation, not to real images or to `synth ycb`'s "
        "randomised scenes.",
        "Scenes are the §4.4 scenarios as a trial builds them, before any grasp or push; a "
        "trial's later states (objects removed, pushed) are not in the data.",
        "Without `objects_root`, objects are procedural stand-ins with the real dimensions "
        "and dominant colours, not the scanned YCB meshes.",
    ],
}

SOURCED_PLANT_LIMITATIONS = [
    "Instances cut from the sources' photographs keep their own lighting, camera and "
    "resolution (scaled by `source_scale`); their masks are the sources' annotations, "
    "rasterised as their format prescribes. Remains pieces (when drawn) are procedural, "
    "flat-coloured.",
    "Composites are 2-D: no perspective, lighting interaction or contact between instances; "
    "shadows are a soft darkening of what lies below only.",
    "Instances cut from user images have no stem geometry, so they carry `grasp: null`.",
    "Occlusion classes (with `source_labels: roles`) follow the seed's rules on the composite; "
    "with `source_labels: keep` the categories are the sources' labels.",
]

EXTRA_FIELDS = {
    "image": {
        "oos": "overlap of sum per Eq. 1 of seed 002: `bbox` and `convex` over the visible "
               "regions (comparable with Table 1), `amodal` over the full shapes",
        "occlusion": "`none`, `normal` or `complex` (seed 002, 3.1), from the generated masks",
        "occlusion_planned": "the level the dataset plan asked for",
        "attempts": "compositions tried before the targets were met",
        "flags": "present only when the image missed a target (level or OoS range)",
        "depth_file / fused_file": "paths of the depth (uint16 mm) and F-RGBD images, "
                                   "relative to the dataset folder",
        "camera": "`K` (3×3 intrinsics, pixels) and `cam_to_base` (4×4) where known",
        "scenario": "the scene type the image was made as",
        "background / target_category": "ycb: `plain` or `textured` background (sim: "
                                         "`sim-table`), and the category of the scene's "
                                         "target object",
        "augmented_from / augment_copy": "offline augmentation: the source image id and "
                                         "the copy number",
        "fusion": "cucumbers: the α and depth range used for the F-RGBD image",
        "pile": "cucumbers: cucumbers dropped, in the box, settled, physics steps",
        "distractors": "plants: unannotated objects pasted under the instances (present "
                       "when `distractors.count` is above 0)",
    },
    "annotation": {
        "amodal_segmentation": "compressed RLE of the full shape, hidden parts included",
        "amodal_area / amodal_bbox": "pixel area and xywh box of the amodal mask",
        "visible_fraction": "visible area / amodal area",
        "occluded_by": "ids of the annotations lying on top of this one",
        "depth_rank": "0 = nearest the camera (pasted last)",
        "leaves": "number of leaves of a procedural cutting (null for user instances)",
        "source / source_label": "plants with `--source`: index into `dataset.json` "
                                 "`sources` and the label the instance had there (null for "
                                 "procedural pieces)",
        "blend": "plants, when a blending other than `none` has weight: how the instance "
                 "was pasted (`none`, `gaussian`, `box`, `motion`, `poisson`); pixels only, "
                 "masks are exact",
        "truncation": "plants, when `truncation.rate` is above 0: share of the full shape "
                      "outside the image. COCO masks are image-sized, so "
                      "`amodal_segmentation`, `amodal_area` and `visible_fraction` cover the "
                      "part inside the image; the full area is amodal_area / (1 − truncation)",
        "grasp": "stem grasp: `points` (two fingertips, px), `rect` `[cx, cy, w, h, theta_deg]` "
                 "(w across the stem, theta of the w axis from the x axis, y down), "
                 "`stem_width_px`, `clearance_px`; null when no place qualifies",
        "grasp_alternatives": "further valid grasp rects on the same cutting",
        "grasps": "ycb and sim with `grasps.enabled`: the successful simulated grasps, "
                  "`[[cx, cy, w, h, theta_deg], ...]` in pixels (w the opening, h the jaw "
                  "size, theta of the w axis from the x axis in [0, 180), y down), best first",
        "priority / pose": "priority-grasp flag (cucumbers) and the 4×4 object-to-camera "
                           "pose in metres (ycb, sim)",
        "target": "ycb, sim: whether this object is the scene's target",
        "grasp (cucumbers)": "GT grab line: `points` (u1, v1 the larger v), `center`, "
                             "`angle_deg` [0, 180) counter-clockwise from +u with v up, "
                             "`width_px`, `width_mm`, `gripper_opening_mm`, `points_base`, "
                             "`center_base` (m), `theta_deg` (Eq. 8), `clipped`",
        "length_mm / bend_deg": "cucumbers: the cucumber's centreline length and bend",
    },
}


class CardStats:
    """Streaming statistics of a dataset, fed one part (image with annotations) at a time."""

    def __init__(self, manifest: dict):
        self.manifest = manifest
        self.names = {c["id"]: c["name"] for c in manifest["categories"]}
        self.images = {s: 0 for s in SPLITS}
        self.per_class = {s: {} for s in SPLITS}
        self.instances_hist: dict[int, int] = {}
        self.levels: dict[str, int] = {}
        self.oos_sum: dict[tuple[str, str], float] = {}
        self.oos_count: dict[str, int] = {}
        self.oos_hist = {m: [0] * OOS_BINS for m in ("bbox", "convex", "amodal")}
        self.flagged: list[str] = []
        self.n_flagged = 0
        self.grasps = 0
        self.grasp_candidates = 0
        self.sim_grasped = {"annotations": 0, "with_grasp": 0, "rects": 0}
        self.blends: dict[str, int] = {}
        self.truncated = 0
        self.truncation_sum = 0.0
        self.truncation_seen = False
        self.distractors: int | None = None
        self.sourced = 0
        self.source_seen = False

    def add(self, part: dict) -> None:
        """Add one part (see :func:`clutterkit.dataset.write_sample`)."""
        split, image, anns = part["split"], part["image"], part["annotations"]
        self.images[split] += 1
        for ann in anns:
            cid = ann["category_id"]
            self.per_class[split][cid] = self.per_class[split].get(cid, 0) + 1
            if "grasp" in ann:
                self.grasp_candidates += 1
                self.grasps += ann["grasp"] is not None
            if isinstance(ann.get("grasps"), list):
                self.sim_grasped["annotations"] += 1
                self.sim_grasped["with_grasp"] += bool(ann["grasps"])
                self.sim_grasped["rects"] += len(ann["grasps"])
            if "blend" in ann:
                self.blends[ann["blend"]] = self.blends.get(ann["blend"], 0) + 1
            if "truncation" in ann:
                self.truncation_seen = True
                if ann["truncation"] > 0:
                    self.truncated += 1
                    self.truncation_sum += float(ann["truncation"])
            if "source" in ann:
                self.source_seen = True
                self.sourced += ann["source"] is not None
        if "distractors" in image:
            self.distractors = (self.distractors or 0) + int(image["distractors"])
        self.instances_hist[len(anns)] = self.instances_hist.get(len(anns), 0) + 1
        level = image.get("occlusion", "unknown")
        self.levels[level] = self.levels.get(level, 0) + 1
        oos = image.get("oos")
        if oos:
            for group in ("all", level):
                self.oos_count[group] = self.oos_count.get(group, 0) + 1
                for metric, value in oos.items():
                    key = (group, metric)
                    self.oos_sum[key] = self.oos_sum.get(key, 0.0) + float(value)
            for metric, value in oos.items():
                if metric in self.oos_hist:
                    self.oos_hist[metric][min(int(float(value) / OOS_BIN), OOS_BINS - 1)] += 1
        if image.get("flags"):
            self.n_flagged += 1
            if len(self.flagged) < 20:
                self.flagged.append(f"{image['file_name']}: {'; '.join(image['flags'])}")

    def mean_oos(self, group: str, metric: str) -> float | None:
        """Mean OoS ``metric`` over the images of ``group`` (``all`` or a level), or None."""
        n = self.oos_count.get(group, 0)
        return self.oos_sum.get((group, metric), 0.0) / n if n else None


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _size_category(n: int) -> str:
    for bound, label in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K")):
        if n < bound:
            return label
    return "100K<n<1M"


def source_records(manifest: dict) -> list[dict]:
    """The instance and distractor sources of a dataset: ``dataset.json``'s ``sources``
    list, or (a manifest written without it) one ``{"format", "path", "use"}`` record per
    ``source`` / ``distractors.source`` spec in the resolved config."""
    if manifest.get("sources"):
        return list(manifest["sources"])
    config = manifest.get("config") or {}
    specs = config.get("source") or []
    specs = [specs] if isinstance(specs, str) else list(specs)
    records = [{"use": "instances", "spec": s} for s in specs]
    distractor = (config.get("distractors") or {}).get("source")
    if distractor:
        records.append({"use": "distractors", "spec": distractor})
    for record in records:
        kind, _, path = str(record.pop("spec")).partition(":")
        record.update(format=kind, path=path)
    return records


def card_license(manifest: dict, records: list[dict]) -> tuple[str, str | None]:
    """``(license, license_name)`` of the card header: ``card.license`` from the config
    when set; else ``cc-by-4.0`` for data made from nothing but clutterkit's own procedural
    pieces, and ``other`` with a name saying it inherits the sources' licences otherwise."""
    chosen = ((manifest.get("config") or {}).get("card") or {}).get("license")
    if chosen:
        return str(chosen), None
    if not records:
        return "cc-by-4.0", None
    named = sorted({name for r in records for name in r.get("licenses", [])})
    detail = f" ({'; '.join(named)})" if named else ""
    return "other", f"inherits the sources' licence{detail}"


def _provenance(records: list[dict], stats: CardStats, licence: str,
                licence_name: str | None) -> str:
    n_ann = sum(sum(c.values()) for c in stats.per_class.values())
    if not records:
        return ("Every instance is drawn by clutterkit itself (procedural; no external "
                f"images). Licence: `{licence}`.")
    rows = ["| use | format | path | images | instances read | skipped |",
            "|---|---|---|---|---|---|"]
    for r in records:
        skipped = ", ".join(f"`{k}` {v}" for k, v in (r.get("skipped") or {}).items()) or "–"
        if "instances" not in r:
            skipped = "(counts not recorded in dataset.json)"
        rows.append(f"| {r.get('use', 'instances')} | {r['format']} | `{r['path']}` | "
                    f"{r.get('images', '–')} | {r.get('instances', '–')} | {skipped} |")
    lines = ["Instances are cut from the user's annotated images below; clutterkit adds the "
             "composition (and procedural Remains pieces, when drawn).", "", *rows, ""]
    if stats.source_seen:
        lines.append(f"Of the {n_ann} annotated instances, {stats.sourced} come from the "
                     f"sources and {n_ann - stats.sourced} are procedural Remains pieces.")
    lines.append(f"Licence: `{licence}`" + (f", {licence_name}" if licence_name else "")
                 + ". The images and masks of the sources keep their own licence: check it "
                 "before sharing this dataset (or set `--set card.license=…`).")
    return "\n".join(lines)


def _object_meshes(manifest: dict) -> str:
    """YCB (section owned by synth/ycb_meshes.py): per object, the mesh, texture, collision
    shape and mass used, from ``dataset.json``'s ``objects`` (empty text when absent)."""
    objects = manifest.get("objects")
    if not objects:
        return ""
    rows = ["| object | layout | visual mesh | texture | collision | mass kg |",
            "|---|---|---|---|---|---|"]
    for name, r in objects.items():
        rows.append(f"| {name} | {r.get('layout', '–')} | {r.get('visual', '–')} | "
                    f"{r.get('texture', '–')} | {r.get('collision', '–')} | "
                    f"{r.get('mass_kg', '–')} |")
    real = any(r.get("layout") != "stand-in" for r in objects.values())
    note = ("Real meshes: the YCB models are CC BY 4.0 (Calli et al., \"The YCB object and "
            "model set\"); the PyBullet layout (eleramp/pybullet-object-models) is LGPL-2.1."
            if real else "Every object is a procedural stand-in (no external meshes).")
    return "\n\nObjects (what each one was made from):\n\n" + "\n".join(rows) + "\n\n" + note


def _realism(stats: CardStats) -> str:
    n_ann = sum(sum(c.values()) for c in stats.per_class.values())
    if stats.blends:
        modes = ", ".join(f"{k} {v}" for k, v in sorted(stats.blends.items()))
        blend = f"per-instance blending ({modes} instances); masks are the exact shapes"
    else:
        blend = "hard paste (`none`) for every instance"
    if stats.truncation_seen:
        mean = stats.truncation_sum / stats.truncated if stats.truncated else 0.0
        trunc = (f"{stats.truncated} of {n_ann} instances run across the image border "
                 f"(mean {mean:.2f} of their shape outside)")
    else:
        trunc = "none (every instance lies inside the image)"
    distract = ("none" if stats.distractors is None
                else f"{stats.distractors} unannotated objects under the instances")
    return f"- Blending: {blend}.\n- Truncation: {trunc}.\n- Distractors: {distract}."


def _sim_grasps(manifest: dict, stats: CardStats) -> str:
    """The card's paragraph on the ``grasps`` annotation field (simulated grasp labels)."""
    counts = stats.sim_grasped
    cfg = (manifest.get("config") or {}).get("grasps") or {}
    gripper = cfg.get("gripper") or {}
    how = (f"up to {cfg.get('samples', '?')} sample points among the object's visible pixels × "
           f"{cfg.get('yaws', '?')} closing directions, antipodal within a "
           f"{cfg.get('cone_deg', '?')}° friction cone, at most {cfg.get('tests', '?')} tested "
           f"per object (best score first) with a {gripper.get('max_opening', '?')} m opening, "
           f"{gripper.get('finger_width', '?')} m jaws, lift {cfg.get('lift', '?')} m, shake "
           f"{cfg.get('shake', '?')} m")
    return (f"Simulated grasp labels (`grasps`): {counts['rects']} rectangles on "
            f"{counts['with_grasp']} of {counts['annotations']} instances "
            f"({counts['rects'] / counts['annotations']:.2f} per instance). Each is a top-down "
            "parallel-jaw grasp that held the object, alone on a table at its settled pose, "
            "through close, lift and shake in pybullet (Jacquard's labels from simulated "
            f"trials; `clutterkit.synth.grasp_labels`): {how}. Rectangles `[cx, cy, w, h, theta_deg]` "
            "are in pixels of the image: centre, opening w (contact to contact) and jaw size "
            "h projected at the grasp height, theta of the w axis from the image x axis in "
            "[0, 180) with y down; only centres inside the image are kept. Grasps are not "
            "tested against the other objects' reaction (the object is alone in the test).")


def _card_header(manifest: dict, stats: CardStats, records: list[dict], licence: str,
                 licence_name: str | None) -> dict:
    """The card's YAML header (Hugging Face dataset-card fields)."""
    n_images = sum(stats.images.values())
    generator = manifest["generator"]
    header = {
        "pretty_name": f"clutterkit {generator}",
        "license": licence,
        **({"license_name": licence_name} if licence_name else {}),
        "task_categories": ["image-segmentation", "object-detection"],
        "task_ids": ["instance-segmentation", "panoptic-segmentation"],
        "annotations_creators": (["found", "machine-generated"] if records
                                 else ["machine-generated"]),
        "language_creators": ["machine-generated"],
        "size_categories": [_size_category(n_images)],
        "source_datasets": ([f"extended|{r['format']}:{r['path']}" for r in records]
                            if records else ["original"]),
        "tags": ["synthetic", "robotic-grasping", "occlusion", "amodal", generator],
        "configs": [{"config_name": "default", "data_files": [
            {"split": s, "path": f"annotations/instances_{s}.json"} for s in SPLITS
            if stats.images[s]]}],
    }
    return header


def _class_table(things: list[dict], stats: CardStats) -> str:
    """Instances per thing class and split, with a total row, as a Markdown table."""
    rows = ["| class | id | " + " | ".join(SPLITS) + " | total |", "|---|---|" + "---|" * 4]
    for cat in things:
        counts = [stats.per_class[s].get(cat["id"], 0) for s in SPLITS]
        rows.append(f"| {cat['name']} | {cat['id']} | " + " | ".join(map(str, counts))
                    + f" | {sum(counts)} |")
    totals = [sum(stats.per_class[s].values()) for s in SPLITS]
    rows.append("| **all** | | " + " | ".join(map(str, totals)) + f" | {sum(totals)} |")
    return "\n".join(rows)


def _instance_lines(stats: CardStats, n_images: int) -> list[str]:
    """The instances-per-image summary and histogram, as Markdown lines."""
    hist = stats.instances_hist
    n_inst = sum(k * v for k, v in hist.items())
    inst_lines = [f"Mean {n_inst / max(n_images, 1):.2f} instances per image "
                  f"(min {min(hist, default=0)}, max {max(hist, default=0)}).", "",
                  "| instances | images |", "|---|---|"]
    inst_lines += [f"| {k} | {hist[k]} |" for k in sorted(hist)]
    return inst_lines


def _oos_text(stats: CardStats, n_images: int) -> str:
    """Mean OoS per image beside seed 002's Table 1, and its histogram (Markdown)."""
    has_oos = bool(stats.oos_count.get("all"))
    if has_oos:
        oos_rows = ["| dataset | bbox | convex | amodal |", "|---|---|---|---|"]
        oos_rows.append(f"| **this dataset, all images** | {_fmt(stats.mean_oos('all', 'bbox'))} | "
                        f"{_fmt(stats.mean_oos('all', 'convex'))} | "
                        f"{_fmt(stats.mean_oos('all', 'amodal'))} |")
        for level in ("normal", "complex", "none"):
            if stats.oos_count.get(level):
                oos_rows.append(f"| this dataset, {level} occlusion | "
                                f"{_fmt(stats.mean_oos(level, 'bbox'))} | "
                                f"{_fmt(stats.mean_oos(level, 'convex'))} | "
                                f"{_fmt(stats.mean_oos(level, 'amodal'))} |")
        for name, box, hull in TABLE1_REFERENCE:
            oos_rows.append(f"| {name} (seed 002 Table 1) | {box:.2f} | {hull:.2f} | – |")
        hist_rows = ["| OoS bin | bbox | convex | amodal |", "|---|---|---|---|"]
        for b in range(OOS_BINS):
            lo = b * OOS_BIN
            label = f"{lo:.2f}–{lo + OOS_BIN:.2f}" if b < OOS_BINS - 1 else f"≥ {lo:.2f}"
            cells = []
            for metric in ("bbox", "convex", "amodal"):
                count = stats.oos_hist[metric][b]
                bar = "█" * math.ceil(20 * count / max(n_images, 1)) if count else ""
                cells.append(f"{count} {bar}".strip())
            hist_rows.append(f"| {label} | " + " | ".join(cells) + " |")
        oos_text = ("Mean OoS per image (Eq. 1 of seed 002), averaged over all images (those "
                    "with fewer than two instances count 0):\n\n" + "\n".join(oos_rows)
                    + "\n\nHistogram (images per bin):\n\n" + "\n".join(hist_rows))
    else:
        oos_text = "The images carry no OoS records."
    return oos_text


def render_card(manifest: dict, stats: CardStats) -> str:
    """The card's Markdown text (see the module doc)."""
    generator = manifest["generator"]
    n_images = sum(stats.images.values())
    records = source_records(manifest)
    licence, licence_name = card_license(manifest, records)
    header = _card_header(manifest, stats, records, licence, licence_name)
    things = [c for c in manifest["categories"] if c.get("isthing", 1)]
    stuff = [c for c in manifest["categories"] if not c.get("isthing", 1)]
    class_table = _class_table(things, stats)
    split_line = ", ".join(f"{s} {stats.images[s]}" for s in SPLITS)
    inst_lines = _instance_lines(stats, n_images)
    oos_text = _oos_text(stats, n_images)
    levels = ", ".join(f"{k} {v}" for k, v in sorted(stats.levels.items()))
    flagged = (f"{stats.n_flagged} image(s) missed a target and are kept, flagged in their "
               "record (`flags`):\n\n" + "\n".join(f"- {f}" for f in stats.flagged)
               + ("\n- …" if stats.n_flagged > len(stats.flagged) else "")
               if stats.n_flagged else "None: every image met its occlusion targets.")
    grasps = (f"{stats.grasps} of {stats.grasp_candidates} Target/Singularized instances carry a "
              "ground-truth grasp." if stats.grasp_candidates else "")
    if stats.sim_grasped["annotations"]:
        grasps = (grasps + "\n\n" if grasps else "") + _sim_grasps(manifest, stats)
    fields = ["| record | field | meaning |", "|---|---|---|"]
    for record, entries in EXTRA_FIELDS.items():
        fields += [f"| {record} | `{k}` | {v} |" for k, v in entries.items()]
    seed_file, seed_title = SOURCE_WORKS.get(generator, ("", ""))
    limitations = LIMITATIONS.get(generator, [])
    if generator == "plants" and any(r.get("use", "instances") == "instances" for r in records):
        limitations = SOURCED_PLANT_LIMITATIONS
    config_yaml = yaml.safe_dump(manifest.get("config"), sort_keys=False).strip()
    values = {
        "yaml_header": yaml.safe_dump(header, sort_keys=False).strip(),
        "generator": generator,
        "version": manifest.get("clutterkit_version", "?"),
        "seed": manifest.get("seed"),
        "n_images": n_images,
        "split_line": split_line,
        "categories": ", ".join(f"{c['id']} {c['name']}" for c in things)
                      + ("; stuff: " + ", ".join(f"{c['id']} {c['name']}" for c in stuff)
                         if stuff else ""),
        "class_table": class_table,
        "instances": "\n".join(inst_lines),
        "oos": oos_text,
        "levels": levels or "–",
        "flagged": flagged,
        "grasps": grasps,
        "fields": "\n".join(fields),
        "limitations": "\n".join(f"- {t}" for t in limitations) or "- –",
        "provenance": _provenance(records, stats, licence, licence_name)
                      + _object_meshes(manifest),
        "realism": _realism(stats) if generator == "plants" else "Not a cut-and-paste "
                   "generator: objects are rendered, not pasted.",
        "config_yaml": config_yaml,
        "seed_title": seed_title,
        "seed_file": seed_file,
    }
    template = resources.files("clutterkit.data_cards").joinpath("template.md").read_text()
    return Template(template).substitute(values)


def write_card(root: str | Path, manifest: dict | None = None,
               stats: CardStats | None = None) -> Path:
    """Write ``root/card.md``; recompute the statistics from the data when not given."""
    root = Path(root)
    if manifest is None:
        manifest = read_manifest(root)
    if stats is None:
        stats = CardStats(manifest)
        for part in iter_parts(root):
            stats.add(part)
    path = root / "card.md"
    atomic_write_text(path, render_card(manifest, stats))
    return path


__all__ = ["CardConfig", "CardStats", "card_license", "render_card", "source_records",
           "write_card", "MANIFEST"]
