"""Cut-and-paste realism: per-instance blending, truncation at the image border, distractors.

Dwibedi et al., "Cut, Paste and Learn" (ICCV 2017) found that pasting each object with one of
several blendings (none, Gaussian, box, motion blur, Poisson) and letting objects run off
the image border are what make cut-and-paste data transfer to real images; unlabelled
distractor objects teach a model what not to detect. Here:

- **Blending** changes pixels only, never labels: masks stay the exact pasted shapes.
  ``none`` pastes hard; ``gaussian``, ``box`` and ``motion`` paste the instance as a blurred
  layer, ``out = K * (rgb · m) + (1 − K * m) · below`` (``*`` = convolution with the mode's
  kernel, ``m`` the mask), so its edge fades over the kernel's radius and its colour never
  bleeds darker or lighter than the instance itself; ``poisson`` is OpenCV's
  ``seamlessClone`` (``NORMAL_CLONE``) of the instance into the image, which changes pixels
  inside the mask and a 4-px ring around it only. One mode per instance, drawn with
  :class:`BlendConfig`'s weights.
- **Truncation**: an instance placed across the border keeps only its part inside the image
  (:func:`clutterkit.synth.cuttings.clip_cutout`).
- **Distractors** are pasted on the background before any instance, so they never hide an
  annotated pixel; they are not annotated (they are part of the background segment).

Kernel sizes are pixels at the seed's 640 px reference resolution, scaled by ``scale_px``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from clutterkit.errors import UserError
from clutterkit.synth.cuttings import Cutout

BLEND_MODES = ("none", "gaussian", "box", "motion", "poisson")
POISSON_RING_PX = 4
"""Pixels around the mask that Poisson blending clones too (and may change): one more than
the 3 px OpenCV's ``seamlessClone`` erodes its mask by."""


@dataclass
class BlendConfig:
    """Per-instance blending (Dwibedi et al. 2017): the relative weight of each mode, and
    each blur's size at 640 px. Only ``none`` by default (hard paste, the seed's composites)."""

    none: float = field(default=1.0, metadata={"min": 0.0})
    """Weight of a hard paste."""
    gaussian: float = field(default=0.0, metadata={"min": 0.0})
    """Weight of a Gaussian-blurred paste."""
    box: float = field(default=0.0, metadata={"min": 0.0})
    """Weight of a box-blurred paste."""
    motion: float = field(default=0.0, metadata={"min": 0.0})
    """Weight of a motion-blurred paste (a line kernel at a random angle)."""
    poisson: float = field(default=0.0, metadata={"min": 0.0})
    """Weight of Poisson blending (OpenCV ``seamlessClone``)."""
    gaussian_sigma_px: float = field(default=1.0, metadata={"min": 0.1})
    """Gaussian standard deviation (at least 0.5 px after scaling); the kernel spans ±2 sigma
    (5×5 at 1 px, as the peer's)."""
    box_px: int = field(default=3, metadata={"min": 2})
    """Box kernel side (3×3 in the peer)."""
    motion_px: tuple[int, int] = (3, 9)
    """Range of the motion kernel's length, drawn per instance (the peer: 3 to 9)."""

    def weights(self) -> np.ndarray:
        """The modes' weights normalised to sum 1, in :data:`BLEND_MODES` order: (5,)."""
        raw = np.array([getattr(self, mode) for mode in BLEND_MODES], float)
        return raw / raw.sum()

    @property
    def active(self) -> bool:
        """Whether any mode other than ``none`` has weight (then modes are drawn and recorded)."""
        return any(getattr(self, mode) > 0 for mode in BLEND_MODES[1:])

    def check(self) -> None:
        """:class:`UserError` unless some weight is above 0 and 2 <= motion_px[0] <= [1]."""
        if sum(getattr(self, mode) for mode in BLEND_MODES) <= 0:
            raise UserError("config key 'blend': at least one mode weight must be above 0 "
                            f"(modes: {', '.join(BLEND_MODES)})")
        lo, hi = self.motion_px
        if not 2 <= lo <= hi:
            raise UserError(f"config key 'blend.motion_px': need 2 <= min <= max, got {[lo, hi]}")


@dataclass
class TruncationConfig:
    """Instances placed across the image border (Dwibedi et al. 2017, truncation).

    What is stored: COCO masks are image-sized, so an instance's ``amodal_segmentation`` is
    the part of its full shape inside the image (``amodal_area`` and ``visible_fraction``
    likewise); the annotation field ``truncation`` is the share of the full shape outside, so
    the full area is ``amodal_area / (1 − truncation)``. Visible masks are clipped the same
    way and still partition the image exactly. OoS (seed Eq. 1) and the occlusion level are
    measured on the in-image parts, as a camera would see them, so they stay defined.
    Stem grasps of a truncated cutting are kept only where the gripper's clearance circle
    lies inside the image.
    """

    rate: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    """Probability that an instance is placed across a random image edge (0 = never)."""
    max_fraction: float = field(default=0.25, metadata={"min": 0.0, "max": 0.9})
    """Most of its mask's pixels that may lie outside the image; the share cut off is drawn
    uniformly in [0, max_fraction] and met from below, column (or row) by column (the peer's
    MAX_TRUNCATION_FRACTION is 0.25)."""


@dataclass
class DistractorConfig:
    """Unannotated objects pasted on the surface under the instances."""

    count: tuple[int, int] = (0, 0)
    """Distractors per image, ``[min, max]`` (0 = none)."""
    source: str | None = None
    """``coco:FILE`` or ``labelme:DIR`` of other objects (every label); None = procedural
    pebbles, soil crumbs and paper scraps."""
    size_px: tuple[float, float] = (10.0, 45.0)
    """Diameter range of procedural distractors (px at 640)."""

    def check(self) -> None:
        """:class:`UserError` unless 0 <= count[0] <= count[1] and 0 < size_px[0] <= [1]."""
        if not 0 <= self.count[0] <= self.count[1]:
            raise UserError(f"config key 'distractors.count': need 0 <= min <= max, "
                            f"got {list(self.count)}")
        if not 0 < self.size_px[0] <= self.size_px[1]:
            raise UserError(f"config key 'distractors.size_px': need 0 < min <= max, "
                            f"got {list(self.size_px)}")


@dataclass
class Blend:
    """The blending drawn for one pasted object: ``mode`` (one of :data:`BLEND_MODES`),
    ``length`` (motion kernel length, px at the image's scale) and ``angle_deg`` (motion
    direction, degrees from the x axis, y down)."""

    mode: str = "none"
    length: int = 0
    angle_deg: float = 0.0


HARD = Blend()


def draw_blends(rng: np.random.Generator, cfg: BlendConfig, count: int,
                scale_px: float) -> list[Blend]:
    """``count`` blendings drawn independently with ``cfg``'s weights (three arrays drawn
    from ``rng``: modes, motion lengths, motion angles)."""
    modes = rng.choice(len(BLEND_MODES), size=count, p=cfg.weights())
    lengths = rng.integers(cfg.motion_px[0], cfg.motion_px[1] + 1, count)
    angles = rng.uniform(0.0, 180.0, count)
    return [Blend(BLEND_MODES[m], max(3, int(round(n * scale_px))), float(a))
            for m, n, a in zip(modes.tolist(), lengths.tolist(), angles.tolist(), strict=True)]


def _odd(value: float, least: int = 3) -> int:
    return max(least, int(round(value)) | 1)


def motion_kernel(length: int, angle_deg: float) -> np.ndarray:
    """A normalised line kernel, float32 (k, k) with k = ``length`` (at least 3) made odd: an
    anti-aliased 1-px line of ``length`` px through the centre at ``angle_deg`` (from the x
    axis, y down), summing to 1."""
    size = _odd(length)
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    t = math.radians(angle_deg)
    half = (max(length, 3) - 1) / 2
    dx, dy = math.cos(t) * half, math.sin(t) * half
    cv2.line(kernel, (int(round(c - dx)), int(round(c - dy))),
             (int(round(c + dx)), int(round(c + dy))), 1.0, 1, cv2.LINE_AA)
    return kernel / kernel.sum()


def blend_kernel(blend: Blend, cfg: BlendConfig, scale_px: float) -> np.ndarray | None:
    """The convolution kernel of a blur mode, float32 (k, k) summing to 1, or None for
    ``none`` and ``poisson``."""
    if blend.mode == "gaussian":
        sigma = max(cfg.gaussian_sigma_px * scale_px, 0.5)
        g = cv2.getGaussianKernel(_odd(4 * sigma + 1), sigma, cv2.CV_32F)
        return g @ g.T
    if blend.mode == "box":
        size = max(2, int(round(cfg.box_px * scale_px)))
        return np.full((size, size), 1.0 / (size * size), np.float32)
    if blend.mode == "motion":
        return motion_kernel(blend.length, blend.angle_deg)
    return None


def shadow(image: np.ndarray, cut: Cutout, y: int, x: int, darkness: int) -> None:
    """Darken ``image`` (RGB uint8 (H, W, 3), in place) under ``cut`` placed at ``(y, x)``:
    its mask blurred, offset 2 px down-right, times ``darkness`` (0..255) / 255."""
    h, w = cut.mask.shape
    region = image[y:y + h, x:x + w]
    mask = cut.mask.view(np.uint8)
    blur = max(3, int(min(mask.shape) * 0.02) | 1)
    soft = cv2.GaussianBlur(mask * np.uint8(darkness), (blur, blur), 0)
    keep = np.full(mask.shape, 255, np.uint8)
    keep[2:, 2:] -= soft[:-2, :-2]
    cv2.multiply(region, cv2.cvtColor(keep, cv2.COLOR_GRAY2RGB), dst=region, scale=1 / 255)


def paste(image: np.ndarray, cut: Cutout, y: int, x: int, blend: Blend = HARD,
          kernel: np.ndarray | None = None) -> None:
    """Paste ``cut`` (its crop inside the image) with its top-left at image ``(y, x)`` into
    ``image`` (RGB uint8 (H, W, 3), in place) the way ``blend`` says; ``kernel`` is
    :func:`blend_kernel`'s for the blur modes. Never touches ``cut.mask``."""
    h, w = cut.mask.shape
    region = image[y:y + h, x:x + w]
    if blend.mode == "none" or cut.area == 0:
        cv2.copyTo(cut.rgb, cut.mask.view(np.uint8), region)
    elif blend.mode == "poisson":
        _poisson(region, cut)
    else:
        _soft(image, cut, y, x, kernel)


def _soft(image: np.ndarray, cut: Cutout, y: int, x: int, kernel: np.ndarray) -> None:
    """Paste ``cut`` as a layer blurred by ``kernel``: premultiplied colour and alpha are
    convolved on the crop padded by the kernel's radius, then composited over the image's
    matching window (clipped to the frame)."""
    ry, rx = kernel.shape[0] // 2, kernel.shape[1] // 2
    height, width = image.shape[:2]
    alpha = cv2.copyMakeBorder(cut.mask.astype(np.float32), ry, ry, rx, rx, cv2.BORDER_CONSTANT)
    colour = cv2.copyMakeBorder(cut.rgb.astype(np.float32), ry, ry, rx, rx, cv2.BORDER_CONSTANT)
    alpha = cv2.filter2D(alpha, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    colour = cv2.filter2D(colour, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    y0, x0 = max(y - ry, 0), max(x - rx, 0)
    y1, x1 = min(y + cut.mask.shape[0] + ry, height), min(x + cut.mask.shape[1] + rx, width)
    inner = (slice(y0 - (y - ry), y1 - (y - ry)), slice(x0 - (x - rx), x1 - (x - rx)))
    region = image[y0:y1, x0:x1]
    below = cv2.multiply(region.astype(np.float32), cv2.merge([1.0 - alpha[inner]] * 3))
    np.copyto(region, cv2.convertScaleAbs(cv2.add(colour[inner], below)))  # rounds, saturates


def _poisson(region: np.ndarray, cut: Cutout) -> None:
    """Poisson-blend ``cut`` into ``region`` (its window, RGB uint8, in place) with
    ``cv2.seamlessClone`` (``NORMAL_CLONE``).

    The source is the instance on a flat surround of the window's mean surface colour, the
    cloned area the mask grown by :data:`POISSON_RING_PX` (OpenCV erodes it by 3 px first).
    So the instance keeps its own gradients and its contrast against the mean surface, while
    the surface's own variation (lighting ramps, mottling) is carried smoothly across it and
    the seam disappears. (Cloning the bare mask, as the peer does, lets OpenCV's erosion put
    the boundary inside the instance, and a flat-coloured instance fades to the surface
    colour: a label on pixels that show nothing.) Pixels beyond the ring stay as they were;
    everything is padded (edge pixels repeated) so an instance touching its window or the
    image border stays inside OpenCV's working rectangle."""
    pad = POISSON_RING_PX + 2
    outside = ~cut.mask
    surround = region[outside].mean(axis=0) if outside.any() else region.reshape(-1, 3).mean(0)
    source = np.empty_like(region)
    source[:] = np.round(surround).astype(np.uint8)
    cv2.copyTo(cut.rgb, cut.mask.view(np.uint8), source)
    border = cv2.BORDER_REPLICATE
    dst = cv2.copyMakeBorder(region, pad, pad, pad, pad, border)
    src = cv2.copyMakeBorder(source, pad, pad, pad, pad, border)
    mask = cv2.copyMakeBorder(cut.mask.astype(np.uint8) * 255, pad, pad, pad, pad,
                              cv2.BORDER_CONSTANT)
    mask = cv2.dilate(mask, np.ones((2 * POISSON_RING_PX + 1,) * 2, np.uint8))
    keep = mask[pad:-pad, pad:-pad] > 0
    bx, by, bw, bh = cv2.boundingRect(mask)
    centre = (bx + bw // 2, by + bh // 2)  # seamlessClone puts the mask's box centre here
    out = cv2.seamlessClone(src, dst, mask, centre, cv2.NORMAL_CLONE)  # (it edits mask)
    np.copyto(region, out[pad:-pad, pad:-pad], where=keep[..., None])


def truncated_position(rng: np.random.Generator, cut: Cutout, shape: tuple[int, int],
                       max_fraction: float) -> tuple[int, int]:
    """Where to put ``cut``'s crop (top-left ``(y, x)``, possibly negative) so that it runs
    across a random edge of an image of ``shape`` with at most a fraction
    ``U(0, max_fraction)`` of its mask pixels outside: whole columns (left/right edge) or
    rows (top/bottom) are pushed out while their running share stays within it."""
    height, width = shape
    h, w = cut.mask.shape
    side = int(rng.integers(4))  # 0 left, 1 right, 2 top, 3 bottom
    share = float(rng.uniform(0.0, max_fraction))
    along = cut.mask.sum(axis=0 if side < 2 else 1)
    if side in (1, 3):
        along = along[::-1]
    cut_off = int(np.searchsorted(np.cumsum(along) / max(cut.area, 1), share, side="right"))
    if side < 2:
        y = int(rng.integers(0, height - h + 1))
        return y, (-cut_off if side == 0 else width - w + cut_off)
    x = int(rng.integers(0, width - w + 1))
    return (-cut_off if side == 2 else height - h + cut_off), x


_DISTRACTOR_COLOURS = np.array([[128, 124, 118],  # stone grey
                                [96, 72, 52],  # soil brown
                                [222, 218, 205],  # paper white
                                [160, 140, 100]],  # sand
                               float)


def procedural_distractors(rng: np.random.Generator, count: int, scale_px: float,
                           size_px: tuple[float, float], gain: float = 1.0) -> list[Cutout]:
    """``count`` small irregular blobs (pebbles, soil crumbs, paper scraps): each a filled
    polygon of 7–12 vertices at radius ``r · U(0.6, 1.0)`` (diameter ``2r`` drawn from
    ``size_px`` at 640 px, times ``scale_px``), one colour of four families with a ±10 %
    tint, and a fine grain. ``gain`` is the image's brightness."""
    cuts = []
    for _ in range(count):
        radius = 0.5 * rng.uniform(*size_px) * scale_px
        n = int(rng.integers(7, 13))
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        radii = radius * rng.uniform(0.6, 1.0, n)
        side = int(math.ceil(2 * radius)) + 3
        centre = side / 2.0
        pts = np.stack([centre + radii * np.cos(angles), centre + radii * np.sin(angles)], 1)
        mask = np.zeros((side, side), np.uint8)
        cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 1)
        colour = _DISTRACTOR_COLOURS[int(rng.integers(len(_DISTRACTOR_COLOURS)))]
        colour = colour * rng.uniform(0.9, 1.1, 3) * gain
        grain = 1.0 + 0.06 * rng.standard_normal((side, side, 1))
        rgb = np.clip(colour * grain, 0, 255).astype(np.uint8)
        rgb[mask == 0] = 0
        cut = Cutout(rgb=rgb, mask=mask.astype(bool))
        if cut.area:
            cuts.append(cut)
    return cuts
