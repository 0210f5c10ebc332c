"""Greedy AdaptIS instance selection: accept non-overlapping masks point by point."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class Segmentation:
    """One image's greedy result: ``masks`` bool (N, H, W) never overlapping, ``points``
    float (N, 2) ``(x, y)`` query pixels, ``quality`` float (N,) mean instance probability
    inside each mask, and ``trace``: every point whose mask was judged, in order, as
    ``(x, y, accepted)`` (replaying the accepted masks reproduces the occupancy)."""

    masks: Tensor
    points: Tensor
    quality: Tensor
    trace: list[tuple[int, int, bool]]


class GreedySelector:
    """Greedy AdaptIS acceptance over an occupancy map of shape (H, W).

    :meth:`offer` judges a point's instance probability map: it is refused unseen when the
    point is occupied; otherwise the mask ``prob > mask_threshold`` is accepted when its area
    ≥ ``min_area`` and its occupied share < ``max_overlap``; its free pixels (area again
    ≥ ``min_area``) become the instance and the whole mask is marked occupied.
    """

    def __init__(self, height: int, width: int, device: torch.device, mask_threshold: float,
                 min_area: int, max_overlap: float):
        self.occupied = torch.zeros(height, width, dtype=torch.bool, device=device)
        self.mask_threshold, self.min_area, self.max_overlap = mask_threshold, min_area, max_overlap
        self.masks: list[Tensor] = []
        self.points: list[tuple[int, int]] = []
        self.quality: list[float] = []
        self.trace: list[tuple[int, int, bool]] = []

    def is_occupied(self, x: int, y: int) -> bool:
        """Whether input pixel (x, y) lies in an accepted mask."""
        return bool(self.occupied[y, x])

    def offer(self, x: int, y: int, prob: Tensor) -> bool:
        """Judge the probability map ``prob`` float (H, W) of query pixel (x, y)."""
        if self.is_occupied(x, y):
            return False
        mask = prob > self.mask_threshold
        area = int(mask.sum())
        accepted = False
        if area >= self.min_area:
            overlap = int((mask & self.occupied).sum()) / area
            free = mask & ~self.occupied
            if overlap < self.max_overlap and int(free.sum()) >= self.min_area:
                self.masks.append(free)
                self.points.append((x, y))
                self.quality.append(float(prob[free].mean()))
                self.occupied |= mask
                accepted = True
        self.trace.append((x, y, accepted))
        return accepted

    def result(self) -> Segmentation:
        """The accepted instances as a :class:`Segmentation`."""
        height, width = self.occupied.shape
        device = self.occupied.device
        masks = (torch.stack(self.masks) if self.masks
                 else torch.zeros(0, height, width, dtype=torch.bool, device=device))
        points = torch.tensor(self.points, dtype=torch.float32, device=device).reshape(-1, 2)
        quality = torch.tensor(self.quality, dtype=torch.float32, device=device)
        return Segmentation(masks, points, quality, list(self.trace))
