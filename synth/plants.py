"""Occluded plant cuttings: cut-and-paste composites with overlap-of-sum (OoS) control.

Seed ``002_5fee67a01e17e683.txt``, sections 3.1–3.2, Eq. 1 and Table 1. The recipe, top to
bottom, as :meth:`PlantGenerator.generate` runs it:

1. **Plan** (dataset level): exactly ``round(complex_fraction · num)`` images are asked to be
   complex-occlusion images, the rest normal (seed 3.2: "the percentage of complex occlusion
   images can be set in advance"; 30 % in the seed's 5000 synthetic images).
2. **Sources**: procedural *Vaccinium*-like cuttings (stem 2–7 px wide at 640 px, 3–12 leaves
   on short petioles, denser at the tip, front or lighter back side) or the complete
   instances of a user's annotated images (COCO or LabelMe); Remains (a single leaf, a stem
   piece, a cutting with ≤ 2 leaves) at ``remains_rate``.
3. **Populate**: instances rotated 0–360°, scaled, mirrored, placed in random order on a
   background — one paste order = one depth order — until the image's occlusion level is
   the planned one and its OoS lies in ``oos.range`` (bounded attempts; an image that
   cannot is kept, flagged in its record and reported in the card and summary).
4. **Label**: visible masks are the exact partition of the paste order, amodal masks the
   full shapes; classes by the seed's rules (3.1); per instance ``visible_fraction``,
   ``occluded_by``, ``depth_rank`` and, for Target and Singularized cuttings, a stem grasp
   from the generator's own geometry meeting the three criteria of seed 3.4.

Sizes in this module are pixels at the 640 px reference resolution of the seed (4.2) and are
scaled by ``min(height, width) / 640``.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from clutterkit.config import load_config
from clutterkit.dataset import Instance, Sample, read_json
from clutterkit.errors import UserError
from clutterkit.masks import (
    OOS_METRICS,
    decode_rle,
    level_from_patches,
    occlusion_patches_from_owner,
    oos_crops,
    oos_from_areas,
)
from clutterkit.rng import assign_exact

CATEGORIES = [
    {"id": 1, "name": "Target Cutting", "supercategory": "cutting", "isthing": 1},
    {"id": 2, "name": "Occluded Cutting", "supercategory": "cutting", "isthing": 1},
    {"id": 3, "name": "Singularized Cutting", "supercategory": "cutting", "isthing": 1},
    {"id": 4, "name": "Remains", "supercategory": "cutting", "isthing": 1},
    {"id": 5, "name": "background", "supercategory": "background", "isthing": 0},
]
TARGET, OCCLUDED, SINGULARIZED, REMAINS, BACKGROUND = 1, 2, 3, 4, 5
REFERENCE_PX = 640.0


@dataclass
class OosConfig:
    """Per-image occlusion target (seed 002 Eq. 1)."""

    metric: Literal["bbox", "convex", "amodal"] = "bbox"
    """Which OoS variant the range applies to: visible boxes, visible hulls, amodal masks."""
    range: tuple[float, float] | None = None
    """Accepted ``[lo, hi]`` per image, e.g. ``[0.15, 0.30]``; None = any."""


@dataclass
class GraspConfig:
    """Ground-truth stem grasps (seed 002 section 3.4), pixels at 640 px."""

    finger_height_px: float = 10.0
    """Finger thickness h of the oriented rectangle (constant, seed Eq. 2)."""
    clearance_px: float = 6.0
    """Free space beside the stem on each side for the open gripper."""
    margin: float = 0.1
    """Stem ends excluded from grasps, as a fraction of the stem length at each end."""
    max_alternatives: int = 64
    """Most other valid grasp rectangles stored per cutting (``grasp_alternatives``)."""
    alternative_spacing: float = 0.33
    """Spacing of the alternatives along the stem, in finger heights. Every valid place then
    lies within a sixth of a finger height of a stored rect, so a correct grasp anywhere on a
    valid stretch can reach IoU ≥ 0.7 with one (Cornell-style: many GT rects per object)."""


@dataclass
class PlantsConfig:
    """Parameters of the plant-cutting compositor (seed 002, sections 3.1–3.2)."""

    size: tuple[int, int] = (640, 640)
    """Image ``[height, width]`` in pixels (the seed's AdaptIS input is 640 px, 4.1)."""
    instances: tuple[int, int] = (3, 8)
    """Instances per image, ``[min, max]``, Remains included."""
    remains_rate: float = 0.15
    """Probability that a placed instance is a Remains piece (seed 3.1 class 4)."""
    complex_fraction: float = 0.30
    """Share of complex-occlusion images, met exactly over the dataset (seed 3.2: 30 %)."""
    oos: OosConfig = field(default_factory=OosConfig)
    scale: tuple[float, float] = (0.8, 1.2)
    """Random scale range of pasted instances."""
    back_side_rate: float = 0.5
    """Probability of showing a cutting's (lighter, mirrored) back side (seed 3.1)."""
    min_visible_fraction: float = 0.2
    """Reject placements that hide more of an instance than this leaves visible."""
    max_attempts: int = 40
    """Compositions tried per image before it is kept and flagged as missing its targets."""
    shadow: float = 0.25
    """Darkening of the background under a cutting's soft drop shadow (0 = none)."""
    source: str | None = None
    """``coco:FILE`` or ``labelme:DIR`` of annotated real images; None = procedural."""
    source_categories: list[str] = field(
        default_factory=lambda: ["Singularized Cutting", "Target Cutting"])
    """Categories of complete instances cut out of a user's images (seed 3.2)."""
    source_scale: float = 1.0
    """Scale from the user's images to ours (e.g. 640/1536 for the seed's 1536 px crops)."""
    backgrounds: str | None = None
    """Folder of empty flat-surface images; None = procedural belt/table surfaces."""
    grasp: GraspConfig = field(default_factory=GraspConfig)
    splits: tuple[float, float, float] = (8.0, 1.0, 1.0)
    """train:val:test ratios (the cucumber seed's 8:1:1)."""

    def check(self) -> None:
        lo, hi = self.instances
        if not 1 <= lo <= hi:
            raise UserError(f"config key 'instances': need 1 <= min <= max, got {list(self.instances)}")
        if not 0.0 <= self.complex_fraction <= 1.0:
            raise UserError("config key 'complex_fraction': need a value in [0, 1]")
        if self.oos.range is not None and not 0.0 <= self.oos.range[0] <= self.oos.range[1] < 1.0:
            raise UserError(f"config key 'oos.range': need 0 <= lo <= hi < 1, got {list(self.oos.range)}")
        if min(self.size) < 32:
            raise UserError(f"config key 'size': images must be at least 32 px, got {list(self.size)}")
        if self.complex_fraction > 0 and hi < 3:
            raise UserError("config key 'instances': complex occlusion needs at least 3 instances "
                            "per image (max >= 3) when complex_fraction > 0")


# ----------------------------------------------------------------------------- cutouts


@dataclass
class Cutout:
    """One instance ready to paste: a crop with its mask, at its final pose.

    ``rgb`` uint8 (h, w, 3), ``mask`` bool (h, w); ``stem`` bool (h, w) or None;
    ``stem_line`` float (K, 2) crop ``(x, y)`` of the stem centreline and ``stem_width``
    float (K,) pixels, or None (user sources have no stem geometry); ``remains``: Remains
    class; ``leaves``: number of leaves (None when unknown).
    """

    rgb: np.ndarray
    mask: np.ndarray
    stem: np.ndarray | None = None
    stem_line: np.ndarray | None = None
    stem_width: np.ndarray | None = None
    remains: bool = False
    leaves: int | None = None

    @functools.cached_property
    def area(self) -> int:
        """Pixels of the (amodal) mask."""
        return int(np.count_nonzero(self.mask))

    @functools.cached_property
    def pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ys, xs)`` int arrays of the mask's pixels in row-major order."""
        return np.nonzero(self.mask)


def _to_byte_range(values: np.ndarray) -> np.ndarray:
    """``np.clip(values, 0, 255)`` as two ufuncs (float colours, any shape)."""
    return np.minimum(np.maximum(values, 0.0), 255.0)


def _gain_table(gain: float) -> np.ndarray:
    """The uint8 lookup table (256,) that multiplies pixel values by ``gain``, rounded and
    clipped to 0..255."""
    return np.clip(np.round(np.arange(256) * gain), 0, 255).astype(np.uint8)


def _offsets(sizes: np.ndarray) -> np.ndarray:
    """Where each of consecutive runs of ``sizes`` (C,) items starts: (C,) int."""
    return np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)


def _tangents(points: np.ndarray, first: np.ndarray | None = None,
              sizes: np.ndarray | None = None) -> np.ndarray:
    """Tangents (K, 2) of polylines concatenated in ``points`` (K, 2): polyline i is
    ``points[first[i]:first[i] + sizes[i]]``, each of 2 or more points (default: one
    polyline). Central differences inside, one-sided at each polyline's ends, as
    ``np.gradient`` gives per polyline."""
    if first is None:
        first, sizes = np.array([0]), np.array([len(points)])
    out = np.empty_like(points)
    out[1:-1] = (points[2:] - points[:-2]) / 2.0
    last = first + sizes - 1
    out[first] = points[first + 1] - points[first]
    out[last] = points[last] - points[last - 1]
    return out


_GREEN = np.array([58.0, 108.0, 40.0])  # front leaf colour, RGB, and its spread
_GREEN_SD = np.array([10.0, 14.0, 8.0])
_BACK_TINT = np.array([150.0, 175.0, 125.0]) * 0.45  # the back side is lighter and greyer
_BARK = np.array([110.0, 80.0, 55.0])  # brown and green stems
_GREEN_BARK = np.array([85.0, 100.0, 50.0])
_LEAF_S = np.linspace(0.0, 1.0, 14)
_LEAF_HALF = 0.5 * np.sin(np.pi * _LEAF_S) ** 0.8 * (1.0 - 0.25 * _LEAF_S)
_LEAF_UNIT = np.stack([np.concatenate([_LEAF_S, _LEAF_S[::-1]]),
                       np.concatenate([_LEAF_HALF, -_LEAF_HALF[::-1]])], axis=1)


def procedural_cuttings(rng: np.random.Generator, scale_px: float, remains: np.ndarray,
                        back_side: np.ndarray, angle_deg: np.ndarray, scale: np.ndarray,
                        gain: float = 1.0) -> list[Cutout]:
    """Draw *Vaccinium*-like cuttings (or Remains pieces), one per entry, at their final poses.

    ``remains``, ``back_side`` bool (C,), ``angle_deg``, ``scale`` float (C,): per cutting,
    whether it is a Remains piece (a single leaf, a stem piece or a cutting with 1–2 leaves),
    shows its (mirrored, lighter) back side, its rotation (degrees, counter-clockwise as
    displayed, i.e. about +z with y down) and its size factor. ``scale_px``: image size /
    640. ``gain`` scales every colour (the image's brightness, as the camera saw it).

    Every cutting's geometry is computed in one set of array operations over all of them
    (their points concatenated, ``owner`` naming each point's cutting); only the drawing
    runs per cutting.
    """
    remains = np.asarray(remains, bool)
    count = len(remains)
    if count == 0:
        return []
    back_side = np.asarray(back_side, bool)
    s = scale_px * np.asarray(scale, float)
    # Kind: 0 cutting, 1 single leaf, 2 stem piece, 3 sparse cutting (the last three: Remains).
    kind = np.where(remains, 1 + rng.integers(0, 3, count), 0)
    is_leaf, is_stem, is_sparse = kind == 1, kind == 2, kind == 3
    length = np.where(is_stem, rng.uniform(50, 130, count), rng.uniform(120, 230, count)) * s
    length = np.where(is_sparse, 0.6 * length, length)
    n_leaves = np.select([is_leaf, is_stem, is_sparse],
                         [1, 0, rng.integers(1, 3, count)], rng.integers(3, 13, count))
    # Stem centrelines in local frames (base at the origin, along +x, slight bend),
    # concatenated: n_full[i] points of cutting i from first[i] on.
    bend = rng.normal(0.0, 0.10, count) * length
    n_full = np.maximum(8, (length / 4).astype(int))
    first = _offsets(n_full)
    owner = np.repeat(np.arange(count), n_full)
    t = (np.arange(owner.size) - first[owner]) / (n_full - 1)[owner]
    control_mid = np.stack([0.5 * length, bend], axis=1)
    control_end = np.stack([length, 0.35 * bend], axis=1)
    pts = ((2 * (1 - t) * t)[:, None] * control_mid[owner]
           + (t * t)[:, None] * control_end[owner])  # quadratic Bézier from the origin
    w_base = rng.uniform(3.5, 7.0, count) * scale_px
    w_tip = np.maximum(2.0 * scale_px, 0.45 * w_base)
    widths = w_base[owner] + t * (w_tip - w_base)[owner]
    tangents = _tangents(pts, first, n_full)
    # Leaves, concatenated per cutting: leaf_owner[j] is leaf j's cutting.
    n_all = int(n_leaves.sum())
    leaf_owner = np.repeat(np.arange(count), n_leaves)
    leaf_first = _offsets(n_leaves)
    rank = np.arange(n_all) - leaf_first[leaf_owner]
    # Denser towards the tip: t = 1 - u^2 puts more leaves near t = 1; sorted per cutting,
    # and with 5 or more leaves the last two sit at the very tip.
    along = 1.0 - rng.uniform(0.0, 0.85, n_all) ** 2
    along = along[np.lexsort((along, leaf_owner))]
    many = np.flatnonzero(n_leaves >= 5)
    tip_two = np.concatenate([leaf_first[many] + n_leaves[many] - 2,
                              leaf_first[many] + n_leaves[many] - 1])
    along[tip_two] = rng.uniform(0.9, 1.0, tip_two.size)
    n_leaf_pts = n_full[leaf_owner]
    at = first[leaf_owner] + np.minimum((along * (n_leaf_pts - 1)).astype(int), n_leaf_pts - 1)
    bases = pts[at]
    flip = np.where(rng.random(count) < 0.5, 1.0, -1.0)
    sides = np.where(rank % 2 == 0, 1.0, -1.0) * flip[leaf_owner]
    directions = (np.arctan2(tangents[at, 1], tangents[at, 0])
                  + np.radians(rng.uniform(35, 70, n_all)) * sides)
    s_leaf = s[leaf_owner]
    leaf_len = np.where(along > 0.9, rng.uniform(22, 36, n_all), rng.uniform(30, 55, n_all)) * s_leaf
    petiole = rng.uniform(3, 7, n_all) * s_leaf
    # A single-leaf Remains: the leaf grows from the base of its short stem piece, along it.
    lone = is_leaf[leaf_owner]
    bases[lone], directions[lone], petiole[lone] = 0.0, 0.0, 0.0
    leaf_len[lone] = rng.uniform(28, 45, int(lone.sum())) * s_leaf[lone]
    leaf_w = leaf_len * rng.uniform(0.38, 0.52, n_all)
    cos_d, sin_d = np.cos(directions), np.sin(directions)
    leaf_starts = bases + petiole[:, None] * np.stack([cos_d, sin_d], axis=1)
    # Leaf outlines (n_all, 28, 2): the unit leaf scaled, rotated and moved to each start.
    lx = _LEAF_UNIT[:, 0] * leaf_len[:, None]
    ly = _LEAF_UNIT[:, 1] * leaf_w[:, None]
    cos, sin = cos_d[:, None], sin_d[:, None]
    outlines = leaf_starts[:, None, :] + np.stack([lx * cos - ly * sin, lx * sin + ly * cos], -1)
    # Colours: front dark glossy green, back lighter and greyer (seed 3.1); stems brown or green.
    base_green = _GREEN + rng.normal(0.0, _GREEN_SD, (count, 3))
    base_green = np.where(back_side[:, None], base_green * 0.55 + _BACK_TINT, base_green)
    stem_col = (np.where((rng.random(count) < 0.5)[:, None], _BARK, _GREEN_BARK)
                + rng.normal(0.0, 8.0, (count, 3)))
    shades = _to_byte_range(base_green[leaf_owner] * rng.uniform(0.85, 1.15, (n_all, 1)))
    ribs = _to_byte_range(shades * np.where(back_side[leaf_owner], 1.25, 0.75)[:, None] * gain)
    shades = _to_byte_range(shades * gain)
    stem_rgb = _to_byte_range(stem_col * gain).astype(int)
    # A single leaf keeps only the first twelfth of its centreline, as its bit of stem.
    n_keep = np.where(is_leaf, np.maximum(2, n_full // 12), n_full)
    keep = (np.arange(owner.size) - first[owner]) < n_keep[owner]
    pts, widths, owner = pts[keep], widths[keep], owner[keep]
    first = _offsets(n_keep)
    # Pose: mirror (back side), rotate, then shift each cutting into its own tight crop.
    rot = np.radians(np.asarray(angle_deg, float))
    cos_r, sin_r, mirror = np.cos(rot), np.sin(rot), np.where(back_side, -1.0, 1.0)

    def posed(points: np.ndarray, who: np.ndarray) -> np.ndarray:
        x, y = points[:, 0], points[:, 1] * mirror[who]
        c, sn = cos_r[who], sin_r[who]
        return np.stack([x * c + y * sn, y * c - x * sn], axis=1)

    outline_owner = np.repeat(leaf_owner, _LEAF_UNIT.shape[0])
    pts = posed(pts, owner)
    bases = posed(bases, leaf_owner)
    leaf_starts = posed(leaf_starts, leaf_owner)
    outlines = posed(outlines.reshape(-1, 2), outline_owner)
    every = np.concatenate([pts, outlines])
    every_owner = np.concatenate([owner, outline_owner])
    grouped = np.argsort(every_owner, kind="stable")
    starts_at = np.searchsorted(every_owner[grouped], np.arange(count))
    lo = np.minimum.reduceat(every[grouped], starts_at, axis=0)
    hi = np.maximum.reduceat(every[grouped], starts_at, axis=0)
    pad = 2.0 + w_base  # the widest part of a stem is its base
    shift = pad[:, None] - lo
    sizes = np.ceil(hi - lo + 2 * pad[:, None]).astype(int) + 1  # (count, 2): crop w, h
    pts += shift[owner]
    bases += shift[leaf_owner]
    leaf_starts += shift[leaf_owner]
    outlines = (outlines + shift[outline_owner]).reshape(n_all, _LEAF_UNIT.shape[0], 2)
    ends_px = np.round(pts).astype(np.int32)
    petioles_px = np.round(np.stack([bases, leaf_starts], axis=1)).astype(np.int32)
    outlines_px = np.round(outlines).astype(np.int32)
    petiole_px = max(1, int(round(1.5 * scale_px)))
    mid = _LEAF_UNIT.shape[0] // 2 - 1
    midribs_px = np.ascontiguousarray(outlines_px[:, [0, mid]])  # (n_all, 2, 2): base, tip
    shades_l, ribs_l = shades.tolist(), ribs.tolist()
    # The stem tapers in whole-pixel steps: one polyline per run of equal thickness. Runs
    # are found once for all centrelines; pair p joins points p and p + 1.
    thick = np.maximum(1, np.round(0.5 * (widths[:-1] + widths[1:]))).astype(int)
    changes = np.flatnonzero(np.diff(thick)) + 1
    run_lo = np.searchsorted(changes, first + 1)
    run_hi = np.searchsorted(changes, first + n_keep - 1)
    thick_l, changes_l = thick.tolist(), changes.tolist()
    cutouts = []
    for i in range(count):
        w, h = sizes[i].tolist()
        a, b = int(first[i]), int(first[i] + n_keep[i])
        la, lb = int(leaf_first[i]), int(leaf_first[i] + n_leaves[i])
        # One label canvas: 1 = stem, 2 = petiole, leaf or midrib (drawn later, on top).
        canvas = np.zeros((h, w), np.uint8)
        bounds = [a, *changes_l[run_lo[i]:run_hi[i]], b - 1]
        for r0, r1 in zip(bounds[:-1], bounds[1:], strict=False):
            cv2.polylines(canvas, [ends_px[r0:r1 + 1]], False, 1, thick_l[r0])
        if lb > la:
            cv2.polylines(canvas, list(petioles_px[la:lb]), False, 2, petiole_px)
        # Stem and petioles share one colour: paint it wherever the canvas is drawn so far.
        rgb = np.zeros((h, w, 3), np.uint8)
        cv2.add(rgb, (*stem_rgb[i].tolist(), 0), dst=rgb, mask=canvas)
        if lb > la:
            cv2.polylines(canvas, list(midribs_px[la:lb]), False, 2, 1)
            for k in range(la, lb):
                # One leaf per call: fillPoly given several polygons leaves their overlap
                # empty (even-odd rule), which would punch holes where leaves overlap.
                cv2.fillPoly(canvas, [outlines_px[k]], 2)
                cv2.fillPoly(rgb, [outlines_px[k]], shades_l[k])
                # Midrib: a darker (front) or lighter (back) line from base to tip.
                cv2.line(rgb, midribs_px[k, 0].tolist(), midribs_px[k, 1].tolist(), ribs_l[k], 1)
        with_stem = not is_leaf[i]
        n_real = 0 if is_stem[i] else int(n_leaves[i])
        cutouts.append(Cutout(rgb=rgb, mask=canvas.astype(bool),
                              stem=(canvas == 1) if with_stem else None,
                              stem_line=pts[a:b] if with_stem else None,
                              stem_width=widths[a:b] if with_stem else None,
                              remains=bool(remains[i]) or n_real <= 2, leaves=n_real))
    return cutouts


def transform_cutout(src: Cutout, angle_deg: float, scale: float, mirror: bool) -> Cutout:
    """Rotate (degrees, counter-clockwise as displayed), scale and mirror a source cutout.

    Colour is interpolated bilinearly, masks by nearest neighbour; the result is cropped to
    its mask. Stem geometry (when present) follows the same affine map.
    """
    h, w = src.mask.shape
    rgb, mask = src.rgb, src.mask.astype(np.uint8)
    if mirror:
        rgb, mask = rgb[:, ::-1], mask[:, ::-1]
    centre = (w / 2.0, h / 2.0)
    matrix = cv2.getRotationMatrix2D(centre, angle_deg, scale)
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float)
    moved = corners @ matrix[:, :2].T + matrix[:, 2]
    lo = np.floor(moved.min(axis=0)) - 1
    size = np.ceil(moved.max(axis=0) - lo) + 2
    matrix[:, 2] -= lo
    out_size = (int(size[0]), int(size[1]))
    rgb_t = cv2.warpAffine(np.ascontiguousarray(rgb), matrix, out_size, flags=cv2.INTER_LINEAR)
    mask_t = cv2.warpAffine(np.ascontiguousarray(mask), matrix, out_size,
                            flags=cv2.INTER_NEAREST) > 0
    ys, xs = np.nonzero(mask_t)
    if ys.size == 0:
        return Cutout(rgb=np.zeros((1, 1, 3), np.uint8), mask=np.zeros((1, 1), bool),
                      remains=src.remains, leaves=src.leaves)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    rgb_t = rgb_t[y0:y1, x0:x1].copy()
    mask_t = mask_t[y0:y1, x0:x1]
    rgb_t[~mask_t] = 0
    return Cutout(rgb=rgb_t, mask=mask_t, remains=src.remains, leaves=src.leaves)


# ----------------------------------------------------------------------------- user sources


def load_sources(spec: str, categories: list[str]) -> list[Cutout]:
    """Cut out complete instances of ``categories`` from a user's annotated images.

    ``spec`` is ``coco:FILE`` (COCO instances JSON; images resolved beside the file or in
    its ``images/`` folder) or ``labelme:DIR`` (LabelMe JSON files beside their images).
    Raises :class:`UserError` naming the file and field for bad or missing input.
    """
    kind, _, path_text = spec.partition(":")
    path = Path(path_text)
    if kind not in ("coco", "labelme") or not path_text:
        raise UserError(f"source {spec!r}: expected coco:FILE or labelme:DIR")
    if not path.exists():
        raise UserError(f"source {spec!r}: {path} does not exist")
    cutouts = _load_coco(path, categories) if kind == "coco" else _load_labelme(path, categories)
    if not cutouts:
        raise UserError(f"source {spec!r}: no instances of {categories} found")
    return cutouts


def _need(obj: dict, key: str, where: str):
    if not isinstance(obj, dict) or key not in obj:
        raise UserError(f"{where}: missing field {key!r}")
    return obj[key]


def _read_source_image(path: Path, where: str) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{where}: image {path} is missing or unreadable")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _crop_cutout(image: np.ndarray, mask: np.ndarray) -> Cutout | None:
    ys, xs = np.nonzero(mask)
    if ys.size < 20:
        return None
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    crop_mask = mask[y0:y1, x0:x1].copy()
    rgb = image[y0:y1, x0:x1].copy()
    rgb[~crop_mask] = 0
    return Cutout(rgb=rgb, mask=crop_mask)


def _load_coco(path: Path, categories: list[str]) -> list[Cutout]:
    data = read_json(path)
    where = str(path)
    cats = {c["id"]: c.get("name") for c in _need(data, "categories", where)}
    wanted = {cid for cid, name in cats.items() if name in categories}
    images = {img["id"]: img for img in _need(data, "images", where)}
    out = []
    loaded: dict[int, np.ndarray] = {}
    for k, ann in enumerate(_need(data, "annotations", where)):
        here = f"{where}: annotations[{k}]"
        if _need(ann, "category_id", here) not in wanted or ann.get("iscrowd", 0):
            continue
        image_id = _need(ann, "image_id", here)
        if image_id not in images:
            raise UserError(f"{here}: image_id {image_id} is not in 'images'")
        img = images[image_id]
        if image_id not in loaded:
            name = _need(img, "file_name", f"{where}: images[id={image_id}]")
            candidates = [path.parent / name, path.parent / "images" / name]
            found = next((c for c in candidates if c.is_file()), candidates[0])
            loaded[image_id] = _read_source_image(found, f"{where}: images[id={image_id}]")
        image = loaded[image_id]
        seg = _need(ann, "segmentation", here)
        height, width = image.shape[:2]
        if isinstance(seg, list):
            mask = np.zeros((height, width), np.uint8)
            for poly in seg:
                pts = np.asarray(poly, float).reshape(-1, 2)
                cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 1)
            mask = mask.astype(bool)
        elif isinstance(seg, dict) and "counts" in seg:
            mask = decode_rle(seg)
        else:
            raise UserError(f"{here}: field 'segmentation' is neither polygons nor RLE")
        if mask.shape != (height, width):
            raise UserError(f"{here}: mask size {mask.shape} differs from its image {height}x{width}")
        cut = _crop_cutout(image, mask)
        if cut is not None:
            out.append(cut)
    return out


def _load_labelme(folder: Path, categories: list[str]) -> list[Cutout]:
    if not folder.is_dir():
        raise UserError(f"labelme source {folder}: not a folder")
    files = sorted(folder.glob("*.json"))
    if not files:
        raise UserError(f"labelme source {folder}: no .json files")
    out = []
    for path in files:
        data = read_json(path)
        where = str(path)
        image = _read_source_image(path.parent / _need(data, "imagePath", where), where)
        for k, shape in enumerate(_need(data, "shapes", where)):
            here = f"{where}: shapes[{k}]"
            if _need(shape, "label", here) not in categories:
                continue
            pts = np.asarray(_need(shape, "points", here), float)
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
                raise UserError(f"{here}: field 'points' needs at least 3 [x, y] pairs")
            mask = np.zeros(image.shape[:2], np.uint8)
            cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 1)
            cut = _crop_cutout(image, mask.astype(bool))
            if cut is not None:
                out.append(cut)
    return out


# ----------------------------------------------------------------------------- backgrounds


def procedural_background(rng: np.random.Generator, height: int, width: int,
                          gain: float = 1.0) -> np.ndarray:
    """A belt- or table-like flat surface: RGB uint8 (H, W, 3).

    Base colour (times ``gain``, the image's brightness), low-frequency mottling, fine
    grain (uniform, unit variance), optional belt weave lines and a linear lighting gradient
    in a random direction. Built at 1/4 resolution and upsampled.
    """
    kind = rng.choice(["belt", "table", "board"])
    # A grey level with a slight tint: dark belts, light wooden tables, white boards.
    level = {"belt": rng.uniform(35, 85), "table": rng.uniform(150, 205),
             "board": rng.uniform(185, 235)}[kind]
    tint = {"belt": rng.uniform(0.94, 1.06, 3), "table": np.array([1.08, 1.0, 0.86]),
            "board": rng.uniform(0.97, 1.03, 3)}[kind]
    base = level * tint * gain
    h4, w4 = max(height // 4, 8), max(width // 4, 8)
    mottle = cv2.resize(rng.normal(0, 1, (max(h4 // 8, 2), max(w4 // 8, 2))).astype(np.float32),
                        (w4, h4), interpolation=cv2.INTER_CUBIC)
    grain = (rng.random((h4, w4), dtype=np.float32) - 0.5) * math.sqrt(12.0)
    small = 1.0 + 0.05 * mottle + 0.03 * grain
    if kind == "belt":
        period = rng.uniform(2.0, 5.0)
        yy = np.arange(h4, dtype=np.float32)[:, None]
        small = small + 0.025 * np.sin(2 * np.pi * yy / period).astype(np.float32)
    angle = rng.uniform(0, 2 * np.pi)
    xx = np.arange(w4, dtype=np.float32)[None, :]
    yy = np.arange(h4, dtype=np.float32)[:, None]
    ramp = (xx / w4 - 0.5) * math.cos(angle) + (yy / h4 - 0.5) * math.sin(angle)
    small = small * (1.0 + rng.uniform(0.05, 0.25) * ramp)
    # Colour at 1/4 resolution, then one bilinear upsampling of the uint8 image.
    colour = cv2.merge([cv2.convertScaleAbs(small, alpha=float(b)) for b in base])
    return cv2.resize(colour, (width, height), interpolation=cv2.INTER_LINEAR)


def load_backgrounds(folder: str) -> list[Path]:
    """The image files of a background folder (png/jpg/jpeg/bmp), sorted; errors if none."""
    path = Path(folder)
    if not path.is_dir():
        raise UserError(f"backgrounds {folder}: not a folder")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp"))
    if not files:
        raise UserError(f"backgrounds {folder}: no png/jpg/bmp images")
    return files


def background_from_file(path: Path, rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A random crop (resized to cover H × W) of a background image, random flips: RGB uint8."""
    image = _read_source_image(path, f"backgrounds {path.parent}")
    h, w = image.shape[:2]
    scale = max(height / h, width / w)
    if scale > 1.0:
        image = cv2.resize(image, (int(math.ceil(w * scale)), int(math.ceil(h * scale))))
        h, w = image.shape[:2]
    y0 = int(rng.integers(0, h - height + 1))
    x0 = int(rng.integers(0, w - width + 1))
    crop = image[y0:y0 + height, x0:x0 + width]
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    if rng.random() < 0.5:
        crop = crop[::-1]
    return np.ascontiguousarray(crop)


# ----------------------------------------------------------------------------- composition


@dataclass
class _Placed:
    cut: Cutout
    y: int
    x: int

    @property
    def window(self) -> tuple[slice, slice]:
        h, w = self.cut.mask.shape
        return slice(self.y, self.y + h), slice(self.x, self.x + w)

    def full(self, shape: tuple[int, int], crop: np.ndarray) -> np.ndarray:
        """``crop`` (this instance's window) on a full (H, W) bool frame, Fortran-ordered
        because that is what pycocotools' RLE encoder reads without a copy."""
        columns = np.zeros(shape[::-1], np.uint8)  # C-ordered (W, H) = the frame's columns
        rows, cols = self.window
        columns[cols, rows] = cv2.transpose(crop.view(np.uint8))  # row copies, no gather
        return columns.T.view(bool)


@dataclass
class _Composition:
    """A paste order and what it gives: visible crops, occlusion level and (on demand) OoS.

    ``visible[k]`` is instance k's visible mask in its window; ``canvas`` is the (h, w) frame
    spanning every window, its top-left at image ``origin`` (y, x).
    """

    placed: list[_Placed]
    visible: list[np.ndarray]
    level: str
    canvas: tuple[int, int]
    origin: tuple[int, int]
    covered_px: int  # pixels of the union of the amodal masks
    _oos: dict[str, float] = field(default_factory=dict)

    def oos(self, metric: str) -> float:
        """OoS variant ``metric`` (seed Eq. 1), measured once and then remembered: the
        sampler asks for one variant per try and only the kept composition needs all."""
        if metric == "amodal":  # the paste canvas already holds the union
            return oos_from_areas(self.covered_px, sum(p.cut.area for p in self.placed))
        if metric not in self._oos:
            top, left = self.origin
            visible = [(v, p.y - top, p.x - left) for v, p in zip(self.visible, self.placed, strict=True)]
            amodal = [(p.cut.mask, p.y - top, p.x - left) for p in self.placed]
            self._oos[metric] = oos_crops(metric, visible, amodal, self.canvas)
        return self._oos[metric]

    def all_oos(self) -> dict[str, float]:
        """``{"bbox", "convex", "amodal"}`` OoS of the composition."""
        return {metric: self.oos(metric) for metric in OOS_METRICS}

    def full_masks(self, shape: tuple[int, int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Full-frame bool (H, W) visible and amodal masks, in paste order."""
        visible = [p.full(shape, v) for p, v in zip(self.placed, self.visible, strict=True)]
        return visible, [p.full(shape, p.cut.mask) for p in self.placed]

    def visible_fractions(self) -> list[float]:
        return [np.count_nonzero(v) / max(p.cut.area, 1)
                for p, v in zip(self.placed, self.visible, strict=True)]


def compose(placed: list[_Placed], shape: tuple[int, int]) -> _Composition:
    """Paste in order (first = bottom): exact visible partition and occlusion level.

    Works on each instance's crop, on a canvas that spans only the instances' windows (the
    measures count pixels, so the rest of the frame adds nothing); the hidden-owner map of
    :func:`clutterkit.masks.hidden_owner_map` is built during pasting.
    """
    top = min(p.y for p in placed)
    left = min(p.x for p in placed)
    bottom = max(p.y + p.cut.mask.shape[0] for p in placed)
    right = max(p.x + p.cut.mask.shape[1] for p in placed)
    canvas = (bottom - top, right - left)
    small = len(placed) < np.iinfo(np.int16).max  # int16 halves the memory traffic
    label = np.zeros(canvas, np.int16 if small else np.int32)
    owner = np.zeros(canvas, np.int16 if small else np.int32)
    windows = []
    for k, p in enumerate(placed):
        h, w = p.cut.mask.shape
        win = (slice(p.y - top, p.y - top + h), slice(p.x - left, p.x - left + w))
        windows.append(win)
        region, own = label[win], owner[win]
        m = p.cut.mask
        covered = m & (region > 0)
        # Pixels of lower instances now hidden: one owner, or -1 when already hidden.
        own[covered] = np.where(own[covered] == 0, region[covered], -1)
        region[m] = k + 1
    visible = [label[win] == k + 1 for k, win in enumerate(windows)]
    level = level_from_patches(*occlusion_patches_from_owner(owner))
    return _Composition(list(placed), visible, level, canvas, (top, left),
                        int(np.count_nonzero(label)))


def _overlap(a: _Placed, b: _Placed) -> bool:
    """Whether two placed instances' amodal masks share a pixel (checked on their windows)."""
    y0, x0 = max(a.y, b.y), max(a.x, b.x)
    y1 = min(a.y + a.cut.mask.shape[0], b.y + b.cut.mask.shape[0])
    x1 = min(a.x + a.cut.mask.shape[1], b.x + b.cut.mask.shape[1])
    if y1 <= y0 or x1 <= x0:
        return False
    ma = a.cut.mask[y0 - a.y:y1 - a.y, x0 - a.x:x1 - a.x]
    mb = b.cut.mask[y0 - b.y:y1 - b.y, x0 - b.x:x1 - b.x]
    return bool((ma & mb).any())


def _fits(shape: tuple[int, int], cut: Cutout) -> bool:
    return cut.mask.shape[0] < shape[0] and cut.mask.shape[1] < shape[1]


class PlantGenerator:
    """The plant-cutting compositor (runner :class:`~clutterkit.synth.runner.Generator`)."""

    name = "plants"

    def __init__(self, config: PlantsConfig, sources: list[Cutout] | None = None,
                 background_files: list[Path] | None = None):
        self.config = config
        self.sources = sources
        self.background_files = background_files

    def categories(self) -> list[dict]:
        return [dict(c) for c in CATEGORIES]

    def plan(self, num: int, seed: int) -> list[dict]:
        """Exactly ``round(complex_fraction · num)`` (±0.5) complex images, the rest normal."""
        frac = self.config.complex_fraction
        labels = assign_exact(num, [1.0 - frac, frac], seed, "plants.occlusion")
        return [{"occlusion": "complex" if k else "normal"} for k in labels]

    # -- sources -------------------------------------------------------------------------

    def _draw_cutouts(self, rng: np.random.Generator, scale_px: float, count: int,
                      gain: float) -> list[Cutout]:
        """``count`` new instances: Remains at ``remains_rate``, the rest procedural cuttings
        or, with ``--source``, the user's instances; each rotated, scaled and maybe mirrored."""
        cfg = self.config
        remains = rng.random(count) < cfg.remains_rate
        angle = rng.uniform(0.0, 360.0, count)
        scale = rng.uniform(*cfg.scale, count)
        back = rng.random(count) < cfg.back_side_rate
        from_source = ~remains if self.sources else np.zeros(count, bool)
        drawn = iter(procedural_cuttings(rng, scale_px, remains[~from_source], back[~from_source],
                                         angle[~from_source], scale[~from_source], gain))
        picks = rng.integers(len(self.sources), size=count) if self.sources else None
        brightness = _gain_table(gain)
        cutouts = []
        for i in range(count):
            if not from_source[i]:
                cutouts.append(next(drawn))
                continue
            cut = transform_cutout(self.sources[int(picks[i])], float(angle[i]),
                                   float(scale[i]) * cfg.source_scale, bool(back[i]))
            cut.rgb = cv2.LUT(cut.rgb, brightness)
            cutouts.append(cut)
        return cutouts

    def _background(self, rng: np.random.Generator, height: int, width: int,
                    gain: float) -> np.ndarray:
        if self.background_files:
            path = self.background_files[int(rng.integers(len(self.background_files)))]
            return cv2.LUT(background_from_file(path, rng, height, width), _gain_table(gain))
        return procedural_background(rng, height, width, gain)

    # -- populate ------------------------------------------------------------------------

    def _place(self, rng: np.random.Generator, shape: tuple[int, int], cut: Cutout,
               placed: list[_Placed], overlap_bias: float) -> _Placed:
        h, w = cut.mask.shape
        if placed and rng.random() < overlap_bias:
            # Centre the new instance on a random pixel of a random earlier instance.
            other = placed[int(rng.integers(len(placed)))]
            ys, xs = other.cut.pixels
            j = int(rng.integers(ys.size))
            cy, cx = other.y + ys[j], other.x + xs[j]
            y = min(max(int(cy - h // 2 + rng.integers(-h // 4, h // 4 + 1)), 0), shape[0] - h)
            x = min(max(int(cx - w // 2 + rng.integers(-w // 4, w // 4 + 1)), 0), shape[1] - w)
        else:
            y = int(rng.integers(0, shape[0] - h + 1))
            x = int(rng.integers(0, shape[1] - w + 1))
        return _Placed(cut, y, x)

    def _score(self, comp: _Composition, want: str) -> float:
        """0 when the composition meets its targets, else a distance to them."""
        cfg = self.config
        miss = 0.0 if comp.level == want else 1.0
        if cfg.oos.range is not None:
            lo, hi = cfg.oos.range
            value = comp.oos(cfg.oos.metric)
            miss += max(lo - value, 0.0, value - hi)
        if min(comp.visible_fractions()) < cfg.min_visible_fraction:
            miss += 0.5
        return miss

    def _populate(self, rng: np.random.Generator, shape: tuple[int, int],
                  want: str, gain: float = 1.0) -> tuple[_Composition, int]:
        cfg = self.config
        scale_px = min(shape) / REFERENCE_PX
        lo_n, hi_n = cfg.instances
        if want == "complex":
            lo_n = max(lo_n, 3)
        best, best_score, attempts = None, math.inf, 0
        bias = 0.6 if want == "complex" else 0.45
        # Cutouts are drawn once and re-placed on later attempts (placement is what fails).
        pool: list[Cutout] = []

        def cutout(j: int) -> Cutout | None:
            # Grow the pool in batches (one array pass draws them all): at least up to j,
            # and at once to this attempt's instance count.
            for _ in range(100):
                if len(pool) > j:
                    return pool[j]
                needed = max(j + 1, n_target) - len(pool)
                pool.extend(c for c in self._draw_cutouts(rng, scale_px, needed, gain)
                            if _fits(shape, c))
            return pool[j] if len(pool) > j else None

        for attempts in range(1, cfg.max_attempts + 1):
            n_target = int(rng.integers(lo_n, hi_n + 1))
            order = rng.permutation(max(len(pool), n_target)).tolist()
            placed: list[_Placed] = []
            while len(placed) < hi_n:
                j = order[len(placed)] if len(placed) < len(order) else len(placed)
                cut = cutout(j)
                if cut is None:
                    break
                placed.append(self._place(rng, shape, cut, placed, bias))
                if len(placed) < n_target:
                    continue
                comp = compose(placed, shape)
                score = self._score(comp, want)
                if score < best_score:
                    best, best_score = comp, score
                if score == 0.0:
                    return comp, attempts
                # More instances can only raise OoS and deepen occlusion: add one while
                # the OoS is below its range or the planned level is not reached yet.
                oos_low = (cfg.oos.range is not None
                           and comp.oos(cfg.oos.metric) < cfg.oos.range[0])
                level_low = (comp.level == "none"
                             or (want == "complex" and comp.level != "complex"))
                if not (oos_low or level_low):
                    break
        if best is None:
            raise UserError("plants: no instance fits the image; raise size or lower scale")
        return best, attempts

    # -- label ---------------------------------------------------------------------------

    def generate(self, index: int, rng: np.random.Generator, plan: dict) -> Sample:
        """Make image ``index``: background, composition, labels and grasps (module doc)."""
        cfg = self.config
        height, width = cfg.size
        shape = (height, width)
        want = plan["occlusion"]
        # Brightness as a camera would vary it, applied to every colour as it is made.
        gain = float(rng.uniform(0.92, 1.08))
        background = self._background(rng, height, width, gain)
        comp, attempts = self._populate(rng, shape, want, gain)
        image = self._render(background, comp)
        visible, amodal = comp.full_masks(shape)
        n = len(comp.placed)
        occluded_by = [[j for j in range(k + 1, n) if _overlap(comp.placed[k], comp.placed[j])]
                       for k in range(n)]
        occludes = [any(k in occluded_by[i] for i in range(k)) for k in range(n)]
        instances = []
        scale_px = min(shape) / REFERENCE_PX
        for k, p in enumerate(comp.placed):
            if p.cut.remains:
                category = REMAINS
            elif occluded_by[k]:
                category = OCCLUDED
            elif occludes[k]:
                category = TARGET
            else:
                category = SINGULARIZED
            fields = {"occluded_by": occluded_by[k], "depth_rank": n - 1 - k,
                      "leaves": p.cut.leaves}
            if category in (TARGET, SINGULARIZED):
                fields.update(stem_grasps(p, cfg.grasp, scale_px))
            instances.append(Instance(category, visible[k], amodal[k], fields))
        flags = []
        if comp.level != want:
            flags.append(f"occlusion {comp.level} instead of {want}")
        if cfg.oos.range is not None:
            value = comp.oos(cfg.oos.metric)
            lo, hi = cfg.oos.range
            if not lo <= value <= hi:
                flags.append(f"oos.{cfg.oos.metric} {value:.3f} outside [{lo}, {hi}]")
        fields = {"oos": {k: round(v, 6) for k, v in comp.all_oos().items()},
                  "occlusion": comp.level, "occlusion_planned": want,
                  "attempts": attempts, "scenario": "plants"}
        if flags:
            fields["flags"] = flags
        return Sample(image=image, instances=instances, fields=fields,
                      stuff_category_id=BACKGROUND)

    def _render(self, image: np.ndarray, comp: _Composition) -> np.ndarray:
        """Paste the cutouts bottom to top on ``image`` (the background, RGB uint8 (H, W, 3),
        painted in place), each with a soft drop shadow on what lies below it; returns it."""
        cfg = self.config
        darkness = np.uint8(round(255 * min(max(cfg.shadow, 0.0), 1.0)))
        for p in comp.placed:
            region = image[p.window]
            mask = p.cut.mask.view(np.uint8)
            if darkness:
                # Blurred mask, offset 2 px down-right; keep = 255 - darkness · blur.
                blur = max(3, int(min(mask.shape) * 0.02) | 1)
                soft = cv2.GaussianBlur(mask * darkness, (blur, blur), 0)
                keep = np.full(mask.shape, 255, np.uint8)
                keep[2:, 2:] -= soft[:-2, :-2]
                cv2.multiply(region, cv2.cvtColor(keep, cv2.COLOR_GRAY2RGB), dst=region,
                             scale=1 / 255)
            cv2.copyTo(p.cut.rgb, mask, region)  # in place
        return image


# ----------------------------------------------------------------------------- grasps


def stem_grasps(p: _Placed, cfg: GraspConfig, scale_px: float) -> dict:
    """Ground-truth stem grasps of a placed procedural cutting (seed 002 section 3.4).

    Candidates lie on the stem centreline away from its ends. A candidate is valid when the
    open gripper — a rectangle ``(stem width + 2·clearance) × finger height`` centred on the
    stem, its long side across the stem — touches no leaf or petiole pixel of the cutting
    (checked conservatively: the distance from the centre to the nearest leaf pixel is at
    least the rectangle's half-diagonal). The best candidate (largest clearance) becomes
    ``grasp``: ``points`` (the two fingertips just outside the stem edges, image ``(x, y)``
    px), ``rect`` ``[cx, cy, w, h, theta_deg]`` (w = fingertip distance across the stem,
    h = finger height, theta = angle of the w axis from the image x axis, y down, in
    [0, 180)), ``stem_width_px`` and ``clearance_px``. Up to ``max_alternatives`` more rects,
    spaced ``alternative_spacing`` finger heights apart, go to ``grasp_alternatives``. ``grasp`` is None
    when no place qualifies (or the instance has no stem geometry).
    """
    cut = p.cut
    if cut.stem_line is None or cut.stem is None:
        return {"grasp": None, "grasp_alternatives": []}
    leaf = cut.mask & ~cut.stem
    free = cv2.copyMakeBorder((~leaf).view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=1)
    dist = cv2.distanceTransform(free, cv2.DIST_L2, 5)[1:-1, 1:-1]
    h_px = cfg.finger_height_px * scale_px
    clear_px = cfg.clearance_px * scale_px
    line, widths = cut.stem_line, cut.stem_width
    n = len(line)
    lo, hi = int(cfg.margin * n), int(math.ceil((1.0 - cfg.margin) * n))
    tangents = _tangents(line)
    ks = np.arange(lo, hi)
    xi = np.round(line[ks, 0]).astype(int)
    yi = np.round(line[ks, 1]).astype(int)
    inside = (yi >= 0) & (yi < dist.shape[0]) & (xi >= 0) & (xi < dist.shape[1])
    ks, xi, yi = ks[inside], xi[inside], yi[inside]
    on_stem = cut.stem[yi, xi]
    ks, clearance = ks[on_stem], dist[yi[on_stem], xi[on_stem]]
    half_diag = np.array([math.hypot(0.5 * widths[k] + clear_px, 0.5 * h_px) for k in ks])
    free_enough = clearance >= half_diag
    ks, clearance = ks[free_enough], clearance[free_enough]
    if ks.size == 0:
        return {"grasp": None, "grasp_alternatives": []}
    order = np.lexsort((ks, -clearance))  # largest clearance first, then along the stem
    ks = ks[order]
    # Greedy thinning in that order: keep a place unless a kept one is closer than spacing.
    spacing = cfg.alternative_spacing * h_px
    gaps = np.linalg.norm(line[ks][:, None, :] - line[ks][None, :, :], axis=2)
    blocked = np.zeros(len(ks), bool)
    chosen = []
    for j in range(len(ks)):
        if len(chosen) > cfg.max_alternatives:
            break
        if not blocked[j]:
            chosen.append(int(ks[j]))
            blocked |= gaps[j] < spacing
    best = chosen[0]
    rects, points = _grasp_rects(cut.mask, line, tangents, np.array(chosen), h_px,
                                 float(widths.max()))
    rects[:, :2] += (p.x, p.y)
    points += (p.x, p.y)
    k = best
    grasp = {"points": np.round(points[0], 2).tolist(),
             "rect": np.round(rects[0], 2).tolist(),
             "stem_width_px": round(float(widths[k]), 2),
             "clearance_px": round(float(dist[int(round(line[k][1])), int(round(line[k][0]))]), 2)}
    return {"grasp": grasp, "grasp_alternatives": np.round(rects[1:], 2).tolist()}


def _grasp_rects(mask: np.ndarray, line: np.ndarray, tangents: np.ndarray, ks: np.ndarray,
                 h_px: float, max_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Rects ``[cx, cy, w, h, theta]`` (K, 5) and fingertips (K, 2, 2) at centreline points ``ks``.

    From each centreline point, march across the stem both ways in half-pixel steps to the
    first pixel off the (crop) mask: those two points are the fingertips, their midpoint the
    centre, their distance ``w``; theta is the angle of the across-stem direction, [0, 180).
    The march first goes ``max_width`` (the widest stem, px) + 3 px, which leaves the stem
    at any clear grasp place, and only where it does not goes on across the whole crop.
    """
    t = tangents[ks] / (np.linalg.norm(tangents[ks], axis=1, keepdims=True) + 1e-9)
    normal = np.stack([-t[:, 1], t[:, 0]], axis=1)  # (K, 2), across the stem
    k = len(ks)
    origins = np.concatenate([line[ks], line[ks]])  # (2K, 2): both ways at once
    heading = np.concatenate([-normal, normal])
    height, width = mask.shape
    flat = mask.ravel()
    full = np.arange(0.5, 0.5 * max(height, width), 0.5)
    for steps in (full[full <= max_width + 3.0], full):
        q = origins[:, None, :] + steps[None, :, None] * heading[:, None, :]  # (2K, S, 2)
        # A point's pixel is floor(v + 0.5): half-up, so the same in crop and image
        # coordinates (np.round's half-to-even is not, under odd shifts).
        xi, yi = np.floor(q[..., 0] + 0.5).astype(int), np.floor(q[..., 1] + 0.5).astype(int)
        inside = (yi >= 0) & (yi < height) & (xi >= 0) & (xi < width)
        on = flat[np.where(inside, yi * width + xi, 0)] & inside
        if (~on).any(axis=1).all():  # the whole-crop march always leaves a bounded crop
            break
    tips = q[np.arange(2 * k), np.argmax(~on, axis=1)]
    ends = (tips[:k], tips[k:])
    a, b = ends
    centre = 0.5 * (a + b)
    width = np.linalg.norm(b - a, axis=1)
    theta = np.degrees(np.arctan2(normal[:, 1], normal[:, 0])) % 180.0
    rects = np.column_stack([centre, width, np.full(len(ks), h_px), theta])
    return rects, np.stack([a, b], axis=1)


# ----------------------------------------------------------------------------- entry point


def build_generator(config_file: str | Path | None = None, sets: list[str] | tuple = (),
                    source: str | None = None, backgrounds: str | Path | None = None,
                    **_: object) -> PlantGenerator:
    """The plant generator from defaults ← ``config_file`` ← ``sets`` ← ``--source`` /
    ``--backgrounds``; user sources and backgrounds are read and checked here."""
    extra = list(sets)
    if source is not None:
        extra.append(f"source={json.dumps(str(source))}")
    if backgrounds is not None:
        extra.append(f"backgrounds={json.dumps(str(backgrounds))}")
    config = load_config(PlantsConfig, config_file, extra)
    sources = load_sources(config.source, config.source_categories) if config.source else None
    files = load_backgrounds(config.backgrounds) if config.backgrounds else None
    if sources:
        height, width = config.size
        too_big = [s for s in sources if s.mask.shape[0] >= height or s.mask.shape[1] >= width]
        if len(too_big) == len(sources):
            raise UserError(f"source {config.source}: every instance is larger than the "
                            f"{height}x{width} image; raise size or use smaller instances")
    return PlantGenerator(config, sources, files)
