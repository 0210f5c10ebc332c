"""Stem grasps of plant cuttings by conventional image processing (CIP).

The plant seed's grasp detector (``002_5fee67a01e17e683.txt`` §3.4, parameters §4.2): from
the binary mask of one full cutting (a Target or Singularized Cutting), find where a small
two-finger gripper can hold the stem without touching leaves.

Pipeline (:func:`detect_grasp`), each step a function of :mod:`clutterkit.grasp.cip_steps`
(parameters in :mod:`clutterkit.grasp.cip_config`):

1. :func:`preprocess` — opening, dilation and median smoothing of the mask (crop around it).
2. :func:`upright` — rotate so the long side of the cutting's minimum-area box is vertical
   (the stem lies along it); the 2×3 transform is kept to map results back.
3. :func:`regions_of_interest` — convex-hull mask minus cutting mask, opened to separate
   the pieces; each piece of at least ``min_roi_area_px`` is a RoI, with its contour.
4. :func:`grasp_proposals` — pairs of contour points of two different RoIs.
5. :func:`width_filter`, :func:`cir_filter` — the distance of the two points within the
   stem width range (shifted by the pixel between the two contour points and the stem
   edges, ``2 × fingertip_margin_px``); both points inside the cutting's interested region
   (CIR), 0.5 of the upright box's width and 0.9 of its height, centred on the box
   vertically and on the main stem's axis horizontally (``cir_centre``; the seed centres it
   on the box, where it expects the stem, "almost in the middle").
   :func:`main_stem` — the stem the seed grasps (§3.4.2), told from petioles and leaves:
   the longest path of the mask's skeleton counted in stem-like pixels (off the leaf
   opening), from the cut end to the tip; petioles are side branches, shorter than it.
6. :func:`refine` — keep one point, move the other along its contour to the nearest
   position (so the pair crosses the stem at a right angle); both ways round.
7. :func:`contact_points` — where the segment between the two RoI points enters and leaves
   the mask: the stem's edges, so their distance is the stem's width along the grasp line.
8. :func:`overlapped_grasp_index` — OGI (the seed's Eq. 3) =
   area(grasp rectangle ∩ mask) / (finger distance × grasp height), where the grasp
   rectangle is the one the *open* gripper sweeps (``gripper_opening_px`` wide, finger
   thickness high) and the finger distance is the stem's width between the fingertips. On
   the stem only OGI = 1; a leaf in the rectangle makes it larger. Only grasps centred on
   the main stem compete (``tie_break="stem"``, when there are any). The smallest OGI wins
   (:func:`grasp_score`): values below 1 mean the rectangle runs off the mask (a stem end,
   a gap), and rank like the same excess above 1. Ties (many stem-only positions) go to
   the most room: the largest distance from the grasp centre to the nearest leaf or
   petiole pixel (:func:`leaf_clearance`; the seed's third criterion in §3.4, "sufficient
   distance to the plant leaves to accommodate the open gripper") or end of the main stem
   (along it: the seed's CIR keeps off both ends, and §4.2 notes that the stem near the
   tip is thin and soft); then to the grasp centre nearest the CIR centre. Most clearance
   alone runs to the bare cut end, the place farthest from every leaf.
9. :func:`fit_to_stem` — the winner is squared to the stem's local centreline (a line
   through the midpoints of stem chords around it), centred on it, and given the mean
   chord as its width: contour points are whole pixels, and on a 4-px stem one pixel along
   the stem is 14°, so this takes angle and width below the pixel grid. The fingertip
   points go ``fingertip_margin_px`` outside the two stem edges (the first background
   pixel centres, as the seed's RoI-contour points), and the result is mapped back to the
   image.

Rectangle convention (shared with :mod:`clutterkit.evaluate.grasps` and the plant
generator): ``[cx, cy, w, h, theta_deg]`` in image pixels, image coordinates (x right, y
down). ``w`` = distance between the two fingertip points (across the stem: the stem's width
along the grasp line plus ``2 × fingertip_margin_px``), ``h`` = finger
thickness (constant, ``finger_thickness_px``, 10 px at 640 px, scaled with the image),
``theta_deg`` = angle in [0, 180) of the ``w`` axis (finger-to-finger direction) from the
image x axis, measured in image coordinates (positive turns +x towards +y). Points are
``(x, y)`` in OpenCV's pixel convention: pixel ``(i, j)`` (column i, row j) has its centre at
``(i, j)`` and covers ``[i - 0.5, i + 0.5) × [j - 0.5, j + 0.5)``.

Resolution: the seed sets its pixel sizes for 640-px images (§4.2). Every pixel length
here is scaled by ``image_size / reference_size_px`` (areas by its square), where
``image_size`` is the longer side of the image the mask comes from.

No valid grasp is a result: :class:`GraspResult` with ``rect`` None and a ``reason``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from clutterkit.grasp.cip_config import CIPConfig, scale_parameters
from clutterkit.grasp.cip_steps import (
    MainStem,
    cir_bounds,
    cir_filter,
    contact_points,
    count_proposals,
    fit_to_stem,
    grasp_proposals,
    grasp_score,
    leaf_clearance,
    leaf_pixels,
    main_stem,
    overlapped_grasp_index,
    preprocess,
    rects_from_points,
    refine,
    regions_of_interest,
    upright,
    width_filter,
)

# ----------------------------------------------------------------------------- result


@dataclass
class GraspResult:
    """The grasp of one cutting mask, or why there is none.

    ``points``: the two fingertip points ``[[x1, y1], [x2, y2]]`` (image px, OpenCV pixel
    centres), ``rect``: ``[cx, cy, w, h, theta_deg]`` (module docstring), ``ogi``: its
    overlapped grasp index — all None when no grasp was found, and then ``reason`` says
    which step left no candidate. ``stages``: candidate counts after each step (``rois``,
    ``proposals``, ``width``, ``cir``, ``refined``, ``contact``).
    """

    points: list[list[float]] | None
    rect: list[float] | None
    ogi: float | None
    reason: str | None = None
    stages: dict[str, int] = field(default_factory=dict)

    @property
    def found(self) -> bool:
        """True when a grasp was found."""
        return self.rect is not None


# ----------------------------------------------------------------------------- pipeline


def _no_grasp(reason: str, stages: dict[str, int]) -> GraspResult:
    return GraspResult(points=None, rect=None, ogi=None, reason=reason, stages=stages)


def _padded_crop(mask: np.ndarray, rows: np.ndarray, params) -> tuple[np.ndarray, np.ndarray]:
    """The mask's bounding box (``rows``: its non-empty rows) with a margin wider than every
    morphology kernel, and the crop's top-left corner (x, y) float64 in the mask's pixels."""
    cols = np.flatnonzero(mask.any(axis=0))
    pad = 4 + max(params.opening_kernel, params.dilation_kernel, params.smoothing_kernel,
                  params.roi_opening_kernel)
    crop = np.zeros((rows[-1] - rows[0] + 1 + 2 * pad, cols[-1] - cols[0] + 1 + 2 * pad), bool)
    crop[pad:-pad, pad:-pad] = mask[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    return crop, np.array([cols[0] - pad, rows[0] - pad], np.float64)


def _tie_break(up: np.ndarray, rects: np.ndarray, tied: np.ndarray, bounds, params,
               config: CIPConfig, stem: MainStem | None) -> int:
    """Index (into ``rects``) of the winner among the equal-OGI grasps ``tied``."""
    cir_centre = np.array([(bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2])
    to_centre = np.linalg.norm(rects[tied, :2] - cir_centre, axis=1)
    if config.tie_break == "centre":
        return int(tied[np.argmin(to_centre)])
    if config.tie_break == "clearance":
        clearance = leaf_clearance(up, rects[tied, :2], params.leaf_kernel)
        return int(tied[np.lexsort((to_centre, -np.round(clearance, 1)))[0]])
    # "stem": the most room — the largest distance to the nearest leaf or petiole pixel or
    # end of the main stem — then the CIR centre.
    clearance = leaf_clearance(up, rects[tied, :2], params.leaf_kernel, stem.band)
    _, from_end = stem.locate(rects[tied, :2])
    room = np.round(np.minimum(clearance, from_end), 1)
    return int(tied[np.lexsort((to_centre, -room))[0]])


def _best_grasp(up: np.ndarray, rects: np.ndarray, bounds, params, config: CIPConfig,
                stem: MainStem | None) -> tuple[np.ndarray, float]:
    """The grasp of ``rects`` (R, 5) with the lowest overlapped grasp index (ties within
    ``config.ogi_tolerance`` broken by :func:`_tie_break`), fitted to the stem; with its
    OGI. With ``tie_break="stem"`` only grasps centred on the main stem compete (when there
    are any). A coarse pass (1 sample per px) first drops the clearly worse ones; the rest
    get the full sampling density."""
    if config.tie_break == "stem":
        on_stem = stem.locate(rects[:, :2])[0] <= stem.half_width
        if on_stem.any():
            rects = rects[on_stem]
    coarse = grasp_score(overlapped_grasp_index(up, rects, params.gripper_opening, 1))
    rects = rects[coarse <= coarse.min() + config.ogi_tolerance + 0.1]
    ogi = overlapped_grasp_index(up, rects, params.gripper_opening, config.ogi_samples_per_px)
    score = grasp_score(ogi)
    tied = np.flatnonzero(score <= score.min() + config.ogi_tolerance)   # equal within noise
    best = _tie_break(up, rects, tied, bounds, params, config, stem)
    fitted = fit_to_stem(up, rects[best], params.stem_max, 2 * params.finger_thickness)
    return fitted, float(overlapped_grasp_index(up, fitted[None], params.gripper_opening,
                                                config.ogi_samples_per_px)[0])


def _interested_region(up: np.ndarray, params, config: CIPConfig
                       ) -> tuple[tuple[float, float, float, float], MainStem | None]:
    """The CIR of the upright mask (centred on the main stem with ``cir_centre="stem"``)
    and the main stem (None when neither the CIR nor the tie-break needs it)."""
    bounds = cir_bounds(up, params.cir_ratio)
    if config.tie_break != "stem" and config.cir_centre != "stem":
        return bounds, None
    leaves = leaf_pixels(up, params.leaf_kernel)
    stem = main_stem(up, params.stem_max / 2 + 1.0, leaves)   # + 1 px: skeleton on the grid
    if config.cir_centre == "stem":
        bounds = cir_bounds(up, params.cir_ratio, stem.axis_x(leaves, (bounds[1], bounds[3])))
    return bounds, stem


def detect_grasp(mask: np.ndarray, config: CIPConfig | None = None, *,
                 image_size: int | None = None) -> GraspResult:
    """The CIP grasp of one cutting: bool/0-1 (H, W) mask in image pixels → GraspResult.

    ``image_size``: longer side (px) of the image the mask belongs to, which sets the scale
    of every pixel parameter (default: the mask's own longer side, i.e. the mask is the
    full image). ``config`` defaults to :class:`CIPConfig` (the seed's values). Points and
    rectangle are in the mask's pixel coordinates (module docstring); when no candidate
    survives a step, the result has ``rect`` None and ``reason`` names the step.
    """
    config = config or CIPConfig()
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"detect_grasp: mask must be 2-D (H, W), got shape {mask.shape}")
    mask = mask.astype(bool)
    params = scale_parameters(config, int(image_size or max(mask.shape)))
    stages: dict[str, int] = {}
    ys = np.flatnonzero(mask.any(axis=1))
    if ys.size == 0:
        return _no_grasp("empty mask", stages)
    crop, offset = _padded_crop(mask, ys, params)
    clean = preprocess(crop, params)
    if not clean.any():
        return _no_grasp("mask vanished in preprocessing (thinner than the opening kernel)",
                         stages)
    up, forward = upright(clean)
    rois = regions_of_interest(up, params)
    stages["rois"] = len(rois.contours)
    if len(rois.contours) < 2:
        return _no_grasp("fewer than two regions of interest (no gaps between leaves)", stages)
    stages["proposals"] = count_proposals(rois, config.contour_step)
    # RoI contour points are the first background pixels beside the stem: their distance is
    # the stem width plus a pixel (2 × fingertip margin), so the stem range shifts by that.
    lo = params.stem_min + 2 * config.fingertip_margin_px
    hi = params.stem_max + 2 * config.fingertip_margin_px
    props = grasp_proposals(rois, config.contour_step, max_distance=hi)
    props = props.select(width_filter(props.first, props.second, lo, hi))
    stages["width"] = len(props)
    if len(props) == 0:
        return _no_grasp("no proposal within the stem width range", stages)
    bounds, stem = _interested_region(up, params, config)
    props = props.select(cir_filter(props.first, props.second, bounds))
    stages["cir"] = len(props)
    if len(props) == 0:
        return _no_grasp("no proposal inside the cutting's interested region", stages)

    first, second = refine(props, rois, params.refine_window)
    keep = width_filter(first, second, lo, hi) & cir_filter(first, second, bounds)
    pairs = np.hstack([first[keep], second[keep]])            # whole-pixel coordinates
    side = max(up.shape) + 1
    code = (((pairs[:, 0] * side + pairs[:, 1]) * side + pairs[:, 2]) * side
            + pairs[:, 3]).astype(np.int64)
    pairs = pairs[np.sort(np.unique(code, return_index=True)[1])]
    stages["refined"] = len(pairs)
    if len(pairs) == 0:
        return _no_grasp("no proposal left after refinement", stages)
    p, q, touches = contact_points(up, pairs[:, :2], pairs[:, 2:], resolution=0.05)
    touches &= np.linalg.norm(q - p, axis=1) > 1e-6
    rects = rects_from_points(p[touches], q[touches], params.finger_thickness)
    # Pairs that refine to (nearly) the same grasp are scored once: centre to 0.5 px,
    # angle to 1°, width to 0.25 px.
    key = np.column_stack([np.round(rects[:, :2] * 2), np.round(rects[:, 2] * 4),
                           np.round(rects[:, 4]) % 180])
    rects = rects[np.sort(np.unique(key, axis=0, return_index=True)[1])]
    stages["contact"] = len(rects)
    if len(rects) == 0:
        return _no_grasp("no proposal crosses the mask", stages)

    fitted, best_ogi = _best_grasp(up, rects, bounds, params, config, stem)
    half = (fitted[2] / 2 + config.fingertip_margin_px) * np.array(
        [math.cos(math.radians(fitted[4])), math.sin(math.radians(fitted[4]))])
    back = cv2.invertAffineTransform(forward)
    tips = np.stack([fitted[:2] - half, fitted[:2] + half]) @ back[:, :2].T + back[:, 2] + offset
    rect = rects_from_points(tips[:1], tips[1:], params.finger_thickness)[0]
    return GraspResult(points=[[float(v) for v in t] for t in tips],
                       rect=[float(v) for v in rect], ogi=best_ogi, stages=stages)
