"""The steps of the CIP stem-grasp detector, one function each (plant seed §3.4).

:func:`clutterkit.grasp.cip.detect_grasp` runs them in order (its module docstring lists
the pipeline). Coordinates are ``(x, y)`` image pixels in OpenCV's convention (pixel
``(i, j)`` has its centre at ``(i, j)``); masks are bool (H, W); rectangles are
``[cx, cy, w, h, theta_deg]`` as in :mod:`clutterkit.grasp.cip`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from clutterkit.grasp.cip_config import ScaledParameters
from clutterkit.masks import convex_hull_mask


def _ellipse(k: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def preprocess(mask: np.ndarray, params: ScaledParameters) -> np.ndarray:
    """Opening, dilation, median smoothing (seed §3.4.1) of a bool (H, W) mask → bool (H, W).

    Give the mask some empty margin: the operations see outside the image as background.
    """
    m = mask.astype(np.uint8) * 255
    if params.opening_kernel > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _ellipse(params.opening_kernel))
    if params.dilation_kernel > 1:
        m = cv2.dilate(m, _ellipse(params.dilation_kernel))
    if params.smoothing_kernel > 1:
        m = cv2.medianBlur(m, params.smoothing_kernel)
    return m > 127


def upright(mask: np.ndarray, margin: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Rotate a bool (H, W) mask so the long side of its minimum-area box is vertical.

    Returns ``(rotated, forward)``: the bool rotated mask on a canvas that holds all of the
    input, and the 2×3 float64 affine ``forward`` mapping input ``(x, y)`` (pixel centres)
    to rotated coordinates (``cv2.invertAffineTransform`` maps back). The rotation angle
    lies in (-90°, 90°]; when it is 0 the mask is returned unchanged with the identity.
    Interpolation is bilinear with a 0.5 threshold.
    """
    h, w = mask.shape
    points = cv2.findNonZero(mask.astype(np.uint8))
    identity = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    if points is None:
        return mask.astype(bool), identity
    box = cv2.boxPoints(cv2.minAreaRect(points)).astype(np.float64)
    e1, e2 = box[1] - box[0], box[2] - box[1]
    long_side = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
    alpha = math.degrees(math.atan2(long_side[1], long_side[0]))
    delta = (90.0 - alpha) % 180.0          # turn the long side onto +y (or -y)
    if delta > 90.0:
        delta -= 180.0
    if abs(delta) < 1e-6 or abs(abs(delta) - 180.0) < 1e-6:
        return mask.astype(bool), identity
    t = math.radians(delta)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    turned = corners @ rot.T
    lo = turned.min(axis=0) - margin
    size = np.ceil(turned.max(axis=0) - lo + margin).astype(int) + 1
    forward = np.hstack([rot, -lo[:, None]])
    rotated = cv2.warpAffine(mask.astype(np.float32), forward, (int(size[0]), int(size[1])),
                             flags=cv2.INTER_LINEAR, borderValue=0.0)
    return rotated > 0.5, forward


@dataclass
class RegionsOfInterest:
    """RoIs of an upright mask: ``contours[k]`` (K_k, 2) int ``(x, y)`` boundary pixels of
    RoI k in tracing order, ``areas[k]`` its pixel count, ``labels`` (H, W) int32 (0 = none,
    k + 1 = RoI k)."""

    contours: list[np.ndarray]
    areas: list[int]
    labels: np.ndarray


def regions_of_interest(mask: np.ndarray, params: ScaledParameters) -> RegionsOfInterest:
    """Convex hull mask minus mask, opened, split in 4-connected pieces (seed §3.4.1).

    Pieces under ``params.min_roi_area`` px² are dropped. ``mask``: bool (H, W).
    """
    free = convex_hull_mask(mask) & ~mask
    free_u8 = free.astype(np.uint8)
    if params.roi_opening_kernel > 1:
        free_u8 = cv2.morphologyEx(free_u8, cv2.MORPH_OPEN, _ellipse(params.roi_opening_kernel))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(free_u8, connectivity=4)
    contours, areas = [], []
    out = np.zeros(mask.shape, np.int32)
    for label in range(1, count):
        area = int(stats[label, cv2.CC_STAT_AREA])
        if area < params.min_roi_area:
            continue
        piece = (labels == label).astype(np.uint8)
        found, _ = cv2.findContours(piece, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contour = max(found, key=len).reshape(-1, 2)
        contours.append(contour.astype(np.int64))
        areas.append(area)
        out[labels == label] = len(contours)
    return RegionsOfInterest(contours, areas, out)


@dataclass
class Proposals:
    """Grasp proposals as point pairs: ``first``/``second`` (N, 2) float64 ``(x, y)`` on the
    contours of RoIs ``first_roi``/``second_roi`` (N,) int (first_roi < second_roi), at
    positions ``first_index``/``second_index`` (N,) int of those contours."""

    first: np.ndarray
    second: np.ndarray
    first_roi: np.ndarray
    second_roi: np.ndarray
    first_index: np.ndarray
    second_index: np.ndarray

    def __len__(self) -> int:
        return len(self.first)

    def select(self, keep: np.ndarray) -> Proposals:
        """The proposals where bool (N,) ``keep`` is True."""
        return Proposals(*(getattr(self, f)[keep] for f in
                           ("first", "second", "first_roi", "second_roi", "first_index",
                            "second_index")))

    @staticmethod
    def empty() -> Proposals:
        """No proposals (every array of length 0)."""
        z2, z1 = np.zeros((0, 2)), np.zeros(0, np.int64)
        return Proposals(z2, z2.copy(), z1, z1.copy(), z1.copy(), z1.copy())


def count_proposals(rois: RegionsOfInterest, step: int = 1) -> int:
    """Number of point pairs from two different RoIs (the full proposal set), ``step`` as in
    :func:`grasp_proposals`."""
    sizes = [len(range(0, len(c), step)) for c in rois.contours]
    total = sum(sizes)
    return (total * total - sum(n * n for n in sizes)) // 2


def grasp_proposals(rois: RegionsOfInterest, step: int = 1,
                    max_distance: float | None = None) -> Proposals:
    """Every pair of contour points of two different RoIs (seed §3.4.2).

    ``step`` takes every k-th contour point. ``max_distance`` (px), when given, enumerates
    only pairs at most that far apart — exactly those the upper bound of
    :func:`width_filter` would keep — skipping RoI pairs whose boxes are farther apart.
    """
    parts = []
    for a in range(len(rois.contours)):
        ia = np.arange(0, len(rois.contours[a]), step)
        pa = rois.contours[a][ia].astype(np.float64)
        for b in range(a + 1, len(rois.contours)):
            ib = np.arange(0, len(rois.contours[b]), step)
            pb = rois.contours[b][ib].astype(np.float64)
            if max_distance is not None:
                # Only points within max_distance of the other RoI's box can pair up.
                near_a = np.flatnonzero(np.all((pa >= pb.min(0) - max_distance)
                                               & (pa <= pb.max(0) + max_distance), axis=1))
                near_b = np.flatnonzero(np.all((pb >= pa.min(0) - max_distance)
                                               & (pb <= pa.max(0) + max_distance), axis=1))
                if len(near_a) == 0 or len(near_b) == 0:
                    continue
                diff = pa[near_a][:, None, :] - pb[near_b][None, :, :]
                ka, kb = np.nonzero((diff * diff).sum(axis=2) <= max_distance * max_distance)
                ja, jb = near_a[ka], near_b[kb]
            else:
                ja, jb = np.divmod(np.arange(len(pa) * len(pb)), len(pb))
            if len(ja):
                parts.append(Proposals(pa[ja], pb[jb], np.full(len(ja), a), np.full(len(ja), b),
                                       ia[ja], ib[jb]))
    if not parts:
        return Proposals.empty()
    return Proposals(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                       ("first", "second", "first_roi", "second_roi", "first_index",
                        "second_index")))


def width_filter(first: np.ndarray, second: np.ndarray, stem_min: float, stem_max: float
                 ) -> np.ndarray:
    """Bool (N,): the distance of each pair (N, 2)/(N, 2) lies in [stem_min, stem_max] px."""
    d = np.linalg.norm(second - first, axis=1)
    return (d >= stem_min) & (d <= stem_max)


def cir_bounds(mask: np.ndarray, ratio: tuple[float, float],
               centre_x: float | None = None) -> tuple[float, float, float, float]:
    """The cutting's interested region ``(x0, y0, x1, y1)`` (px, pixel-centre coordinates).

    A box ``ratio[0]`` of the width and ``ratio[1]`` of the height of the mask's
    axis-aligned box (of the upright mask) (seed §3.4.3: 0.5, 0.9), centred on that box —
    or, horizontally, on ``centre_x`` (px) when given: the main stem's axis
    (:meth:`MainStem.axis_x`), where the seed expects the stem, "almost in the middle".
    """
    ys = np.flatnonzero(mask.any(axis=1))
    xs = np.flatnonzero(mask.any(axis=0))
    if ys.size == 0:
        return (0.0, 0.0, -1.0, -1.0)
    left, right, top, bottom = xs[0] - 0.5, xs[-1] + 0.5, ys[0] - 0.5, ys[-1] + 0.5
    cx, cy = (left + right) / 2, (top + bottom) / 2
    if centre_x is not None:
        cx = float(centre_x)
    hw, hh = (right - left) * ratio[0] / 2, (bottom - top) * ratio[1] / 2
    return (cx - hw, cy - hh, cx + hw, cy + hh)


def cir_filter(first: np.ndarray, second: np.ndarray,
               bounds: tuple[float, float, float, float]) -> np.ndarray:
    """Bool (N,): both points of each pair (N, 2) lie inside ``bounds`` ``(x0, y0, x1, y1)``."""
    x0, y0, x1, y1 = bounds

    def inside(p: np.ndarray) -> np.ndarray:
        return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)

    return inside(first) & inside(second)


def _move_along(fixed: np.ndarray, contours: list[np.ndarray], roi: np.ndarray,
                index: np.ndarray, window: int) -> np.ndarray:
    """For each fixed point (N, 2), the point of contour ``roi[n]`` within ``window``
    positions of ``index[n]`` nearest to it → (N, 2) float64."""
    out = np.zeros_like(fixed)
    offsets = np.arange(-window, window + 1)
    for k in np.unique(roi):
        sel = roi == k
        contour = contours[int(k)].astype(np.float64)
        near = (index[sel][:, None] + offsets[None, :]) % len(contour)
        candidates = contour[near]                                   # (n, 2w+1, 2)
        d = np.linalg.norm(candidates - fixed[sel][:, None, :], axis=2)
        out[sel] = candidates[np.arange(len(near)), d.argmin(axis=1)]
    return out


def refine(proposals: Proposals, rois: RegionsOfInterest, window: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """Refine pairs by keeping one point and moving the other along its RoI contour to the
    position nearest to it (seed §3.4.3), each way round.

    Returns ``(first, second)`` (2N, 2) float64: the N pairs with ``first`` fixed, then the
    N pairs with ``second`` fixed; duplicates are not removed here.
    """
    moved_second = _move_along(proposals.first, rois.contours, proposals.second_roi,
                               proposals.second_index, window)
    moved_first = _move_along(proposals.second, rois.contours, proposals.first_roi,
                              proposals.first_index, window)
    return (np.concatenate([proposals.first, moved_first]),
            np.concatenate([moved_second, proposals.second]))


def _lookup(mask: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Mask value (bool, shape of points[..., 0]) at float ``(x, y)`` points; outside → False."""
    h, w = mask.shape
    x = np.floor(points[..., 0] + 0.5).astype(np.int64)
    y = np.floor(points[..., 1] + 0.5).astype(np.int64)
    ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    out = np.zeros(x.shape, bool)
    out[ok] = mask[y[ok], x[ok]]
    return out


def contact_points(mask: np.ndarray, first: np.ndarray, second: np.ndarray,
                   resolution: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each segment first→second (N, 2) enters and last leaves the mask.

    Samples every ``resolution`` px along the segment; a crossing is placed half-way between
    the last outside and first inside sample (error ≤ resolution / 2). Returns ``(p, q, ok)``:
    (N, 2) float64 fingertip points on the mask boundary and bool (N,) False where the
    segment never touches the mask.
    """
    n = len(first)
    if n == 0:
        return first.copy(), second.copy(), np.zeros(0, bool)
    length = np.linalg.norm(second - first, axis=1)
    steps = int(math.ceil(length.max() / resolution)) + 1
    t = np.linspace(0.0, 1.0, steps)
    samples = first[:, None, :] + t[None, :, None] * (second - first)[:, None, :]
    inside = _lookup(mask, samples)                                    # (N, S)
    ok = inside.any(axis=1)
    enter = inside.argmax(axis=1)
    leave = steps - 1 - inside[:, ::-1].argmax(axis=1)
    t_enter = np.where(enter > 0, (t[np.maximum(enter - 1, 0)] + t[enter]) / 2, 0.0)
    t_leave = np.where(leave < steps - 1,
                       (t[leave] + t[np.minimum(leave + 1, steps - 1)]) / 2, 1.0)
    direction = second - first
    return first + t_enter[:, None] * direction, first + t_leave[:, None] * direction, ok


def rects_from_points(p: np.ndarray, q: np.ndarray, height: float) -> np.ndarray:
    """Rectangles (N, 5) ``[cx, cy, w, h, theta_deg]`` of fingertip pairs (N, 2)/(N, 2).

    ``theta_deg`` in [0, 180) is the direction p→q (mod 180°), ``w = |q - p|``, ``h = height``.
    """
    d = q - p
    centre = (p + q) / 2
    width = np.linalg.norm(d, axis=1)
    theta = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 180.0
    return np.column_stack([centre, width, np.full(len(p), float(height)), theta])


def overlapped_grasp_index(mask: np.ndarray, rects: np.ndarray, opening: float,
                           samples_per_px: int = 2, chunk: int = 256) -> np.ndarray:
    """OGI (seed Eq. 3) of grasp rectangles (N, 5) on a bool (H, W) mask → float64 (N,).

    OGI = area(open-gripper rectangle ∩ mask) / (finger distance w × grasp height h). The
    open-gripper rectangle has the grasp's centre, angle and h, and width
    ``max(opening, w)`` px: the region the open fingers sweep before closing on the stem.
    On a straight stem with nothing else inside, the mask in it is the stem crossing,
    ``w × h``, so OGI = 1; a leaf inside makes it larger; below 1 the rectangle runs off the
    mask (past a stem end, across a gap). The area is integrated with the midpoint rule on a
    grid of ``samples_per_px`` samples per px along each side (mask pixels are unit squares
    around their centres).
    """
    out = np.zeros(len(rects))
    if len(rects) == 0:
        return out
    open_width = np.maximum(float(opening), rects[:, 2])
    nu = max(1, int(math.ceil(open_width.max() * samples_per_px)))
    nv = max(1, int(math.ceil(rects[:, 3].max() * samples_per_px)))
    fu = (np.arange(nu) + 0.5) / nu - 0.5
    fv = (np.arange(nv) + 0.5) / nv - 0.5
    for s in range(0, len(rects), chunk):
        r = rects[s:s + chunk]
        t = np.radians(r[:, 4])
        u = np.stack([np.cos(t), np.sin(t)], axis=1) * open_width[s:s + chunk, None]
        v = np.stack([-np.sin(t), np.cos(t)], axis=1) * r[:, 3:4]
        pts = (r[:, None, None, :2] + fu[None, :, None, None] * u[:, None, None, :]
               + fv[None, None, :, None] * v[:, None, None, :])         # (n, nu, nv, 2)
        covered = _lookup(mask, pts).mean(axis=(1, 2))                  # fraction of the open rect
        out[s:s + chunk] = covered * open_width[s:s + chunk] / np.maximum(r[:, 2], 1e-9)
    return out


def stem_edges(mask: np.ndarray, centres: np.ndarray, theta_deg: float, max_half: float,
               resolution: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where lines through ``centres`` (N, 2) at ``theta_deg`` leave the mask on each side.

    Walks from each centre outward in steps of ``resolution`` px up to ``max_half`` px.
    Returns ``(p, q, ok)``: (N, 2) float64 boundary points (p on the ``-theta`` side) and
    bool (N,), False where the centre is off the mask or the mask does not end within
    ``max_half`` on a side.
    """
    t = math.radians(theta_deg)
    u = np.array([math.cos(t), math.sin(t)])
    steps = np.arange(0.0, max_half + resolution, resolution)
    ends, ok = [], np.ones(len(centres), bool)
    for sign in (-1.0, 1.0):
        walk = centres[:, None, :] + sign * steps[None, :, None] * u
        inside = _lookup(mask, walk)                                    # (N, S)
        ok &= inside[:, 0] & ~inside.all(axis=1)
        first_out = np.maximum(np.argmin(inside, axis=1), 1)
        ends.append(centres + sign * ((steps[first_out - 1] + steps[first_out]) / 2)[:, None] * u)
    return ends[0], ends[1], ok


def fit_to_stem(mask: np.ndarray, rect: np.ndarray, stem_max: float, span: float,
                lines: int = 21, iterations: int = 3) -> np.ndarray:
    """Square a grasp rectangle (5,) to the stem's local axis, below the pixel grid.

    Chords of the stem are taken at ``lines`` offsets spread over ``span`` px along the
    stem, at right angles to the current grasp axis (:func:`stem_edges`); chords longer
    than ``stem_max`` (a leaf base) are left out. A line fitted through the chord midpoints
    is the stem's centreline: the grasp axis is set square to it, the centre moved onto it
    and ``w`` set to the mean chord. Repeated ``iterations`` times. The seed refines the
    orientation so it is "aligned with the direction of the plant cutting's stem"
    (§3.4.3); contour points are whole pixels, and on a 4-px stem one pixel along the stem
    is 14°, so this last fit takes the angle and width below pixel quantisation. Returns
    the input unchanged where fewer than 3 chords are found.
    """
    rect = np.asarray(rect, np.float64).copy()
    offsets = np.linspace(-span / 2, span / 2, lines)
    for _ in range(iterations):
        t = math.radians(rect[4])
        stem_axis = np.array([-math.sin(t), math.cos(t)])
        p, q, ok = stem_edges(mask, rect[:2] + offsets[:, None] * stem_axis, rect[4], stem_max)
        widths = np.linalg.norm(q - p, axis=1)
        ok &= widths <= stem_max
        if ok.sum() < 3:
            break
        mids = ((p + q) / 2)[ok]
        widths = widths[ok]
        centre = mids.mean(axis=0)
        _, vectors = np.linalg.eigh(np.cov((mids - centre).T))
        direction = vectors[:, 1]                             # the centreline
        along = float(np.dot(rect[:2] - centre, direction))
        theta = (math.degrees(math.atan2(direction[1], direction[0])) + 90.0) % 180.0
        rect = np.array([*(centre + along * direction), float(np.mean(widths)), rect[3], theta])
    return rect


def leaf_pixels(mask: np.ndarray, leaf_kernel: int) -> np.ndarray:
    """The leaves of a bool (H, W) mask → bool (H, W): what an opening with a
    ``leaf_kernel``-px disk keeps (the stem and petioles, thinner than the disk, drop out)."""
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, _ellipse(leaf_kernel)) > 0


def leaf_clearance(mask: np.ndarray, points: np.ndarray, leaf_kernel: int,
                   stem: np.ndarray | None = None) -> np.ndarray:
    """Distance (px) from each point (N, 2) to the nearest leaf pixel of a bool (H, W) mask.

    Leaves are what an opening with a ``leaf_kernel``-px disk keeps: the stem and petioles,
    thinner than the disk, drop out. With ``stem`` (bool (H, W), the main stem's pixels,
    :attr:`MainStem.band`) every mask pixel off the main stem counts as well: the petioles
    are as much in the open gripper's way as the blades. The Euclidean distance map is
    sampled bilinearly at the (sub-pixel) points. With no leaf at all every distance is the
    image diagonal.
    """
    leaves = leaf_pixels(mask, leaf_kernel).astype(np.uint8)
    if stem is not None:
        leaves[mask & ~stem] = 1
    if not leaves.any():
        return np.full(len(points), float(np.hypot(*mask.shape)))
    distance = cv2.distanceTransform((leaves == 0).astype(np.uint8), cv2.DIST_L2,
                                     cv2.DIST_MASK_PRECISE)
    sampled = cv2.remap(distance, points[:, 0].astype(np.float32)[None],
                        points[:, 1].astype(np.float32)[None], cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
    return sampled[0].astype(np.float64)


def grasp_score(ogi: np.ndarray) -> np.ndarray:
    """Ranking key of OGI values (lower is better): OGI for OGI ≥ 1, else ``2 - OGI``."""
    ogi = np.asarray(ogi, np.float64)
    return np.where(ogi >= 1.0, ogi, 2.0 - ogi)


# ----------------------------------------------------------------------------- main stem


def _thinning_tables() -> tuple[np.ndarray, np.ndarray]:
    """Zhang–Suen deletion tables: bool (256,) per sub-iteration, indexed by the 8-bit code
    of a pixel's neighbours p2..p9 (bit 0 = north, then clockwise)."""
    bits = (np.arange(256)[:, None] >> np.arange(8)[None, :]) & 1           # (256, 8)
    count = bits.sum(axis=1)
    turns = ((bits == 0) & (np.roll(bits, -1, axis=1) == 1)).sum(axis=1)
    p2, p4, p6, p8 = bits[:, 0], bits[:, 2], bits[:, 4], bits[:, 6]
    base = (count >= 2) & (count <= 6) & (turns == 1)
    return (base & (p2 * p4 * p6 == 0) & (p4 * p6 * p8 == 0),
            base & (p2 * p4 * p8 == 0) & (p2 * p6 * p8 == 0))


_THINNING = _thinning_tables()
# Neighbour weights for the 8-bit code of :func:`_thinning_tables` (correlation kernel).
_NEIGHBOUR_BITS = np.array([[128, 1, 2], [64, 0, 4], [32, 16, 8]], np.float32)


def skeleton(mask: np.ndarray) -> np.ndarray:
    """Zhang–Suen thinning of a bool (H, W) mask → bool (H, W), 1 px wide, 8-connected.

    Outside the image counts as background.
    """
    img = mask.astype(np.uint8)
    ys, xs = np.nonzero(img)
    changed = True
    while changed:
        changed = False
        for table in _THINNING:
            code = cv2.filter2D(img, -1, _NEIGHBOUR_BITS, borderType=cv2.BORDER_CONSTANT)
            drop = table[code[ys, xs]]
            if drop.any():
                img[ys[drop], xs[drop]] = 0
                ys, xs = ys[~drop], xs[~drop]
                changed = True
    return img.astype(bool)


def longest_path(skel: np.ndarray, stem_like: np.ndarray | None = None) -> np.ndarray:
    """The longest path of a skeleton, bool (H, W) → (K, 2) float64 points ``(x, y)``.

    Path length counts the skeleton pixels that are ``stem_like`` (bool (H, W); default:
    all), then, among equally long paths, all pixels: a path's run through a leaf blade
    adds nothing, so the path that is longest is the one with the most stem. Points are in
    pixel-centre coordinates, ordered from one end to the other: the path between the two
    skeleton points farthest apart (two Dijkstra searches, ``scipy.sparse.csgraph``, 8-connected; on a tree — a
    cutting's skeleton — this is its diameter). Of several skeleton pieces, the largest is
    used. Empty skeleton → (0, 2).
    """
    ys, xs = np.nonzero(skel)
    if len(xs) == 0:
        return np.zeros((0, 2))
    index = np.full(skel.shape, -1, np.int64)
    index[ys, xs] = np.arange(len(xs))
    padded = np.pad(index, 1, constant_values=-1)
    neighbours = np.stack([padded[ys + 1 + dy, xs + 1 + dx] for dy in (-1, 0, 1)
                           for dx in (-1, 0, 1) if dy or dx], axis=1)          # (N, 8)
    stem = np.ones(len(xs), bool) if stem_like is None else stem_like[ys, xs]
    cost = 1 + (len(xs) + 1) * stem.astype(np.float64)   # stem first, then hops
    source, _ = np.nonzero(neighbours >= 0)
    target = neighbours[neighbours >= 0]
    # an edge into a pixel costs that pixel's cost: a path's length is the sum over its pixels
    graph = csr_matrix((cost[target], (source, target)), shape=(len(xs), len(xs)))

    def farthest(start: int) -> tuple[int, np.ndarray]:
        distance, parent = dijkstra(graph, indices=start, return_predecessors=True)
        return int(np.argmax(np.where(np.isfinite(distance), distance, -1.0))), parent

    count, labels = cv2.connectedComponents(skel.astype(np.uint8), connectivity=8)
    largest = np.argmax(np.bincount(labels[ys, xs], minlength=count)[1:]) + 1
    first, _ = farthest(int(np.flatnonzero(labels[ys, xs] == largest)[0]))
    node, parent = farthest(first)
    path = []
    while node >= 0:
        path.append(node)
        node = int(parent[node])
    return np.column_stack([xs[path], ys[path]]).astype(np.float64)


@dataclass
class MainStem:
    """The cutting's main stem: the longest path of its skeleton (:func:`main_stem`).

    ``path`` (K, 2) float64 ``(x, y)`` px from one end to the other, ``arc`` (K,) float64
    arc length (px) from the first end, ``band`` bool (H, W): the mask pixels within
    ``half_width`` px of the path (the stem itself, and the path's run through the tip leaf).
    ``distance`` float32 (H, W): each pixel's distance (px) to the path, ``nearest`` int64
    (H, W): the index of that nearest path point.
    """

    path: np.ndarray
    arc: np.ndarray
    band: np.ndarray
    half_width: float
    distance: np.ndarray
    nearest: np.ndarray

    def locate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per point (N, 2) (its pixel): distance (px) to the nearest path point, and the
        arc length (px) from that path point to the nearer end of the path, float64 (N,)."""
        if len(self.path) == 0 or len(points) == 0:
            return np.full(len(points), np.inf), np.zeros(len(points))
        h, w = self.distance.shape
        xi = np.clip(np.floor(points[:, 0] + 0.5).astype(int), 0, w - 1)
        yi = np.clip(np.floor(points[:, 1] + 0.5).astype(int), 0, h - 1)
        along = self.arc[self.nearest[yi, xi]]
        return (self.distance[yi, xi].astype(np.float64),
                np.minimum(along, self.arc[-1] - along))

    def axis_x(self, leaves: np.ndarray, y_range: tuple[float, float]) -> float | None:
        """Median x (px) of the path points with y in ``y_range`` (px) that are not on the
        bool (H, W) ``leaves`` (the path's run through the tip leaf bends off the stem's
        axis); None when there is none."""
        if len(self.path) == 0:
            return None
        x, y = self.path[:, 0], self.path[:, 1]
        keep = ((y >= y_range[0]) & (y <= y_range[1])
                & ~leaves[y.astype(int), x.astype(int)])
        return float(np.median(x[keep])) if keep.any() else None


def main_stem(mask: np.ndarray, half_width: float, leaves: np.ndarray | None = None
              ) -> MainStem:
    """The main stem of a bool (H, W) cutting mask (seed §3.4: the stem is what is grasped).

    A cutting's skeleton is a tree: one long path from the stem's cut end to the tip, with
    the petioles and leaf midribs branching off it. Its longest path in pixels off the
    bool (H, W) ``leaves`` (:func:`leaf_pixels`; :func:`longest_path`) is the main stem: a
    side branch adds only its petiole. ``half_width`` (px): half the widest stem, the
    ``band`` around the path. An empty mask gives an empty path.
    """
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return MainStem(np.zeros((0, 2)), np.zeros(0), np.zeros(mask.shape, bool),
                        float(half_width), np.full(mask.shape, np.inf, np.float32),
                        np.zeros(mask.shape, np.int64))
    box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))  # thin only this
    path = longest_path(skeleton(mask[box]), None if leaves is None else ~leaves[box])
    path += (xs.min(), ys.min())
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    px, py = path[:, 0].astype(int), path[:, 1].astype(int)
    line = np.ones(mask.shape, np.uint8)
    line[py, px] = 0
    distance, labels = cv2.distanceTransformWithLabels(line, cv2.DIST_L2, cv2.DIST_MASK_5,
                                                       labelType=cv2.DIST_LABEL_PIXEL)
    to_index = np.zeros(int(labels.max()) + 1, np.int64)
    to_index[labels[py, px]] = np.arange(len(path))
    return MainStem(path, arc, mask & (distance <= half_width), float(half_width),
                    distance, to_index[labels])
