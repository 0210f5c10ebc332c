"""Plant cuttings as pasteable cutouts: procedural *Vaccinium*-like cuttings, their pose
transform, and the ground-truth stem grasps their known geometry allows.

Seed ``002_5fee67a01e17e683.txt``: cuttings as section 3.1 describes them (stem 2–7 px wide at
640 px, 3–12 leaves on short petioles, denser at the tip, front or lighter back side; Remains
= a single leaf, a stem piece or a cutting with ≤ 2 leaves) and grasps meeting the three
criteria of section 3.4. Sizes are pixels at the seed's 640 px reference resolution, scaled
by the caller's ``scale_px`` (= min(height, width) / 640).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import cv2
import numpy as np


@dataclass
class GraspConfig:
    """Ground-truth stem grasps (seed 002 section 3.4), pixels at 640 px."""

    finger_height_px: float = field(default=10.0, metadata={"above": 0.0})
    """Finger thickness h of the oriented rectangle (constant, seed Eq. 2); above 0 (a
    rectangle of height 0 is no grasp)."""
    clearance_px: float = field(default=6.0, metadata={"min": 0.0})
    """Free space beside the stem on each side for the open gripper."""
    margin: float = field(default=0.1, metadata={"min": 0.0, "max": 0.5})
    """Stem ends excluded from grasps, as a fraction of the stem length at each end."""
    max_alternatives: int = field(default=64, metadata={"min": 0})
    """Most other valid grasp rectangles stored per cutting (``grasp_alternatives``)."""
    alternative_spacing: float = field(default=0.33, metadata={"min": 0.0})
    """Spacing of the alternatives along the stem, in finger heights. Every valid place then
    lies within a sixth of a finger height of a stored rect, so a correct grasp anywhere on a
    valid stretch can reach IoU ≥ 0.7 with one (Cornell-style: many GT rects per object)."""


@dataclass
class Cutout:
    """One instance ready to paste: a crop with its mask, at its final pose.

    ``rgb`` uint8 (h, w, 3), ``mask`` bool (h, w); ``stem`` bool (h, w) or None;
    ``stem_line`` float (K, 2) crop ``(x, y)`` of the stem centreline and ``stem_width``
    float (K,) pixels, or None (user sources have no stem geometry); ``remains``: Remains
    class; ``leaves``: number of leaves (None when unknown). Instances cut from a user's
    images carry their ``label`` and ``source`` (index into the generator's source list).
    ``outside_fraction``: share of the full shape cut off at the image border (truncation,
    see :func:`clip_cutout`); ``mask`` then holds only the part inside the image.
    """

    rgb: np.ndarray
    mask: np.ndarray
    stem: np.ndarray | None = None
    stem_line: np.ndarray | None = None
    stem_width: np.ndarray | None = None
    remains: bool = False
    leaves: int | None = None
    label: str | None = None
    source: int | None = None
    outside_fraction: float = 0.0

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


def gain_table(gain: float) -> np.ndarray:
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
    (their points concatenated, ``owner`` naming each point's cutting): stems
    (:func:`_stems`), leaves (:func:`_leaves`), colours (:func:`_colours`), pose and crop
    (:func:`_posed_in_crops`); only the drawing runs per cutting (:func:`_draw_cutouts`).
    The random draws happen in that order.
    """
    remains = np.asarray(remains, bool)
    count = len(remains)
    if count == 0:
        return []
    back_side = np.asarray(back_side, bool)
    s = scale_px * np.asarray(scale, float)
    stems = _stems(rng, remains, s, scale_px)
    leaves = _leaves(rng, stems, s)
    colours = _colours(rng, stems, leaves, back_side, gain)
    posed = _posed_in_crops(stems, leaves, angle_deg, back_side)
    return _draw_cutouts(stems, leaves, colours, posed, remains, scale_px)


def _stems(rng: np.random.Generator, remains: np.ndarray, s: np.ndarray, scale_px: float
           ) -> SimpleNamespace:
    """Each cutting's kind, leaf count and stem centreline in its local frame (base at the
    origin, along +x, a slight bend), concatenated: ``pts`` (P, 2) px, ``widths`` (P,),
    ``tangents`` (P, 2), ``owner`` (P,) its cutting, ``first``/``n_full`` (C,) each one's
    first point and count; ``w_base`` (C,) the stem's base width."""
    count = len(remains)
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
    return SimpleNamespace(is_leaf=is_leaf, is_stem=is_stem, n_leaves=n_leaves, n_full=n_full,
                           first=first, owner=owner, pts=pts, widths=widths, tangents=tangents,
                           w_base=w_base)


def _leaves(rng: np.random.Generator, st: SimpleNamespace, s: np.ndarray) -> SimpleNamespace:
    """The leaves of every cutting, concatenated (``leaf_owner`` (L,) names each one's
    cutting, ``leaf_first`` (C,) each cutting's first): petiole ``bases`` and
    ``leaf_starts`` (L, 2) px and ``outlines`` (L, 28, 2), in the stems' local frames."""
    count, n_leaves, n_full, first, pts = len(st.n_leaves), st.n_leaves, st.n_full, st.first, st.pts
    tangents, is_leaf = st.tangents, st.is_leaf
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
    return SimpleNamespace(n_all=n_all, leaf_owner=leaf_owner, leaf_first=leaf_first,
                           bases=bases, leaf_starts=leaf_starts, outlines=outlines)


def _colours(rng: np.random.Generator, st: SimpleNamespace, lv: SimpleNamespace,
             back_side: np.ndarray, gain: float) -> SimpleNamespace:
    """Leaf ``shades`` and midrib ``ribs`` (L, 3) uint8 RGB and ``stem_rgb`` (C, 3) int: front
    dark glossy green, back lighter and greyer (seed 3.1); stems brown or green; × ``gain``."""
    count, n_all, leaf_owner = len(st.n_leaves), lv.n_all, lv.leaf_owner
    base_green = _GREEN + rng.normal(0.0, _GREEN_SD, (count, 3))
    base_green = np.where(back_side[:, None], base_green * 0.55 + _BACK_TINT, base_green)
    stem_col = (np.where((rng.random(count) < 0.5)[:, None], _BARK, _GREEN_BARK)
                + rng.normal(0.0, 8.0, (count, 3)))
    shades = _to_byte_range(base_green[leaf_owner] * rng.uniform(0.85, 1.15, (n_all, 1)))
    ribs = _to_byte_range(shades * np.where(back_side[leaf_owner], 1.25, 0.75)[:, None] * gain)
    shades = _to_byte_range(shades * gain)
    stem_rgb = _to_byte_range(stem_col * gain).astype(int)
    return SimpleNamespace(shades=shades, ribs=ribs, stem_rgb=stem_rgb)


def _posed_in_crops(st: SimpleNamespace, lv: SimpleNamespace, angle_deg: np.ndarray,
                    back_side: np.ndarray) -> SimpleNamespace:
    """The kept stem points and the leaves mirrored (back side), rotated and shifted into each
    cutting's own tight crop: ``pts``, ``widths``, ``first``, ``n_keep`` (a single leaf keeps
    only the first twelfth of its centreline), ``bases``, ``leaf_starts``, ``outlines`` and
    the crop ``sizes`` (C, 2) w, h px."""
    count, n_all, leaf_owner, is_leaf = len(st.n_leaves), lv.n_all, lv.leaf_owner, st.is_leaf
    n_full, owner, first, pts, widths = st.n_full, st.owner, st.first, st.pts, st.widths
    bases, leaf_starts, outlines, w_base = lv.bases, lv.leaf_starts, lv.outlines, st.w_base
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
    return SimpleNamespace(pts=pts, widths=widths, first=first, n_keep=n_keep, bases=bases,
                           leaf_starts=leaf_starts, outlines=outlines, sizes=sizes)


def _draw_cutouts(st: SimpleNamespace, lv: SimpleNamespace, col: SimpleNamespace,
                  ps: SimpleNamespace, remains: np.ndarray, scale_px: float) -> list[Cutout]:
    """Each cutting drawn into its crop: a label canvas (1 stem, 2 petiole, leaf or midrib),
    its colours, and the :class:`Cutout` records."""
    count, n_leaves, is_leaf, is_stem = len(st.n_leaves), st.n_leaves, st.is_leaf, st.is_stem
    leaf_first, shades, ribs, stem_rgb = lv.leaf_first, col.shades, col.ribs, col.stem_rgb
    pts, widths, first, n_keep, sizes = ps.pts, ps.widths, ps.first, ps.n_keep, ps.sizes
    bases, leaf_starts, outlines = ps.bases, ps.leaf_starts, ps.outlines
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
        return replace(src, rgb=np.zeros((1, 1, 3), np.uint8), mask=np.zeros((1, 1), bool))
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    rgb_t = rgb_t[y0:y1, x0:x1].copy()
    mask_t = mask_t[y0:y1, x0:x1]
    rgb_t[~mask_t] = 0
    return replace(src, rgb=rgb_t, mask=mask_t)


def clip_cutout(cut: Cutout, y: int, x: int, shape: tuple[int, int]) -> tuple[Cutout, int, int]:
    """The part of ``cut`` placed with its crop's top-left at image ``(y, x)`` (either may be
    negative, or the crop may run past the far edges) that lies inside an image of
    ``shape`` ``(H, W)``: ``(clipped, y_in, x_in)``, the clipped cutout's crop at image
    ``(y_in, x_in)``.

    ``mask``, ``rgb`` and ``stem`` are cropped to the frame; ``stem_line`` (crop ``(x, y)``)
    is shifted with the crop and keeps its points outside it (grasp search skips those).
    ``outside_fraction`` becomes the share of the full mask's pixels cut off. A cutout
    wholly inside comes back as it is.
    """
    h, w = cut.mask.shape
    top, left = max(0, -y), max(0, -x)
    bottom, right = min(h, shape[0] - y), min(w, shape[1] - x)
    if (top, left, bottom, right) == (0, 0, h, w):
        return cut, y, x
    window = (slice(top, bottom), slice(left, right))
    mask = cut.mask[window]
    kept = int(np.count_nonzero(mask))
    clipped = replace(
        cut, rgb=cut.rgb[window], mask=mask,
        stem=None if cut.stem is None else cut.stem[window],
        stem_line=None if cut.stem_line is None else cut.stem_line - (left, top),
        outside_fraction=1.0 - kept / max(cut.area, 1))
    return clipped, y + top, x + left



# ----------------------------------------------------------------------------- grasps


def stem_grasps(p, cfg: GraspConfig, scale_px: float,
                frame: tuple[int, int] | None = None) -> dict:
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

    ``p`` is a placed instance: ``p.cut`` (:class:`Cutout`) with its crop's top-left at image
    ``(p.y, p.x)``. For a cutting truncated at the border (``outside_fraction > 0``) the
    leaves beyond the frame are unknown to the crop, so a place qualifies only when the
    gripper's whole clearance circle lies inside ``frame`` ``(H, W)``.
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
    if cut.outside_fraction > 0.0 and frame is not None:
        cx, cy = line[ks, 0] + p.x, line[ks, 1] + p.y
        border = np.minimum(np.minimum(cx, frame[1] - 1 - cx), np.minimum(cy, frame[0] - 1 - cy))
        free_enough &= border >= half_diag + 1.0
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


