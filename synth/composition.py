"""A paste order and what it gives: the exact visible partition, occlusion level and OoS.

Instances are pasted in order, first = bottom (one paste order = one depth order, seed 002
section 3.2). Everything works on each instance's crop inside a canvas spanning only the
instances' windows: the measures count pixels, so the rest of the frame adds nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from clutterkit.masks import (
    OOS_METRICS,
    level_from_patches,
    occlusion_patches_from_owner,
    oos_crops,
    oos_from_areas,
)
from clutterkit.synth.cuttings import Cutout


@dataclass
class Placed:
    """A cutout placed with its crop's top-left at image ``(y, x)``, wholly inside the image
    (a truncated instance is clipped first, :func:`~clutterkit.synth.cuttings.clip_cutout`)."""

    cut: Cutout
    y: int
    x: int

    @property
    def window(self) -> tuple[slice, slice]:
        """The image rows and columns of the crop: ``(slice(y, y + h), slice(x, x + w))``."""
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
class Composition:
    """A paste order and what it gives: visible crops, occlusion level and (on demand) OoS.

    ``visible[k]`` is instance k's visible mask in its window; ``canvas`` is the (h, w) frame
    spanning every window, its top-left at image ``origin`` (y, x).
    """

    placed: list[Placed]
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
        """Visible / (in-image) amodal pixels per instance, in paste order."""
        return [np.count_nonzero(v) / max(p.cut.area, 1)
                for p, v in zip(self.placed, self.visible, strict=True)]


def compose(placed: list[Placed], shape: tuple[int, int]) -> Composition:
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
    return Composition(list(placed), visible, level, canvas, (top, left),
                        int(np.count_nonzero(label)))


def overlaps(a: Placed, b: Placed) -> bool:
    """Whether two placed instances' amodal masks share a pixel (checked on their windows)."""
    y0, x0 = max(a.y, b.y), max(a.x, b.x)
    y1 = min(a.y + a.cut.mask.shape[0], b.y + b.cut.mask.shape[0])
    x1 = min(a.x + a.cut.mask.shape[1], b.x + b.cut.mask.shape[1])
    if y1 <= y0 or x1 <= x0:
        return False
    ma = a.cut.mask[y0 - a.y:y1 - a.y, x0 - a.x:x1 - a.x]
    mb = b.cut.mask[y0 - b.y:y1 - b.y, x0 - b.x:x1 - b.x]
    return bool((ma & mb).any())


def fits(shape: tuple[int, int], cut: Cutout) -> bool:
    """Whether ``cut``'s crop is smaller than an image of ``shape`` (H, W) both ways."""
    return cut.mask.shape[0] < shape[0] and cut.mask.shape[1] < shape[1]
