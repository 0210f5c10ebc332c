"""Depth like a RealSense D435, and the seed's depth post-processing.

Sensor model (:func:`simulate_sensor`): on a rendered depth map (float32 metres, 0 = no hit)
it adds what 000_ab76e0d81fdef510.txt §2.2 describes ("many hot pixels and holes"): missing
pixels along depth discontinuities (edges and occlusion boundaries, where the stereo pair
loses correspondence), noise whose standard deviation grows with the square of the distance
(stereo depth error ∝ z²), dropout blobs, and hot pixels (isolated wrong readings).

Post-processing (§2.2), usable on real captures too:

- :func:`temporal_filter` — smoothing over a short frame sequence: an exponential moving
  average per pixel, reset where the change exceeds a threshold, with *persistence*: a
  pixel missing in the current frame keeps its last valid value for a few frames.
- :func:`fill_holes` — a missing pixel takes the farthest (``"farthest"``) or the nearest
  (``"nearest"``) valid value among its four neighbours; repeated until no hole is left
  (or nothing valid remains to fill from).

All functions take and return float32 (H, W) metres with 0 meaning "no reading"; the
dataset stores uint16 millimetres (:func:`to_millimetres`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class SensorConfig:
    """D435-like artefacts (defaults chosen to look like the seed's raw depth, Fig. 3b)."""

    edge_jump_m: float = field(default=0.01, metadata={"min": 0.0})
    """A depth step larger than this between neighbours is a discontinuity (metres)."""
    edge_dropout_px: int = field(default=1, metadata={"min": 0})
    """Half-width in pixels of the band of missing readings along discontinuities."""
    edge_dropout_prob: float = field(default=0.7, metadata={"min": 0.0, "max": 1.0})
    """Probability that a pixel in that band has no reading."""
    noise_at_1m_mm: float = field(default=1.5, metadata={"min": 0.0})
    """Noise standard deviation at 1 m (mm); it scales with z² (stereo)."""
    noise_floor_mm: float = field(default=0.5, metadata={"min": 0.0})
    """Noise standard deviation added regardless of distance (mm)."""
    dropout_blobs_per_mpx: float = field(default=20.0, metadata={"min": 0.0})
    """Missing-reading blobs per megapixel (uneven illumination, low texture)."""
    dropout_blob_radius_px: tuple[float, float] = field(default=(2.0, 8.0), metadata={"min": 0.0})
    """Range of the blob radii (pixels)."""
    hot_pixel_fraction: float = field(default=0.002, metadata={"min": 0.0, "max": 1.0})
    """Fraction of pixels with a wrong reading (uniform in the valid depth range)."""
    min_range_m: float = field(default=0.1, metadata={"min": 0.0})
    """Readings nearer than this are missing (D435 minimum range ≈ 0.1–0.2 m)."""
    max_range_m: float = field(default=3.0, metadata={"min": 0.0})
    """Readings farther than this are missing."""


@dataclass
class FilterConfig:
    """The seed's post-processing (§2.2) and how many frames feed the temporal filter."""

    frames: int = field(default=4, metadata={"min": 1})
    """Frames simulated and averaged by the temporal filter (1 = no temporal filtering)."""
    temporal_alpha: float = field(default=0.4, metadata={"min": 1e-6, "max": 1.0})
    """EMA weight of the newest frame (RealSense "smooth alpha")."""
    temporal_delta_m: float = field(default=0.02, metadata={"min": 0.0})
    """A change larger than this resets a pixel instead of smoothing it (metres)."""
    persistence: int = field(default=2, metadata={"min": 0})
    """Frames a missing pixel keeps its last valid value (0 = none)."""
    hole_fill: str = field(default="farthest", metadata={"choices": ("farthest", "nearest", "none")})
    """Hole filling from the 4 neighbours: "farthest", "nearest" or "none"."""
    keep_raw: bool = False
    """Also write the unfiltered single-frame depth as channel ``depth_raw``."""
    sensor: SensorConfig = field(default_factory=SensorConfig)
    """Artefact model applied to each simulated frame."""

    def check(self) -> None:
        from clutterkit.errors import UserError  # start-up: defers typer

        if self.hole_fill not in ("farthest", "nearest", "none"):
            raise UserError(f"depth.hole_fill={self.hole_fill!r}: expected farthest, nearest "
                            "or none")
        if self.frames < 1:
            raise UserError(f"depth.frames={self.frames}: need at least 1")
        if not 0 < self.temporal_alpha <= 1:
            raise UserError(f"depth.temporal_alpha={self.temporal_alpha}: expected 0 < a <= 1")


def discontinuities(depth: np.ndarray, jump_m: float) -> np.ndarray:
    """Bool (H, W): pixels whose 4-neighbour depth differs by more than ``jump_m`` metres,
    or that border a missing pixel."""
    d = depth.astype(np.float32)
    edge = np.zeros(d.shape, bool)
    dy = np.abs(np.diff(d, axis=0)) > jump_m
    dx = np.abs(np.diff(d, axis=1)) > jump_m
    edge[1:] |= dy
    edge[:-1] |= dy
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    return edge


def simulate_sensor(depth: np.ndarray, rng: np.random.Generator,
                    cfg: SensorConfig | None = None) -> np.ndarray:
    """One D435-like frame from an ideal depth map (float32 metres, 0 = no hit).

    Draws (from ``rng`` only): edge dropouts, per-pixel noise N(0, σ(z)) with
    σ = floor + noise_at_1m·z², dropout blobs, hot pixels. Returns float32 metres, 0 = missing.
    """
    cfg = cfg or SensorConfig()
    d = depth.astype(np.float32)
    h, w = d.shape
    valid = d > 0
    sigma = (cfg.noise_floor_mm + cfg.noise_at_1m_mm * d ** 2) / 1000.0
    out = d + rng.standard_normal(d.shape).astype(np.float32) * sigma
    edges = discontinuities(d, cfg.edge_jump_m)
    if cfg.edge_dropout_px > 1:
        k = 2 * cfg.edge_dropout_px - 1
        edges = cv2.dilate(edges.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    missing = ~valid | (edges & (rng.random(d.shape) < cfg.edge_dropout_prob))
    n_blobs = rng.poisson(cfg.dropout_blobs_per_mpx * h * w / 1e6)
    if n_blobs:
        blobs = np.zeros((h, w), np.uint8)
        xs, ys = rng.uniform(0, w, n_blobs), rng.uniform(0, h, n_blobs)
        radii = rng.uniform(*cfg.dropout_blob_radius_px, n_blobs)
        for x, y, r in zip(xs, ys, radii, strict=True):
            cv2.circle(blobs, (int(x), int(y)), max(int(round(r)), 1), 1, -1)
        missing |= blobs > 0
    hot = rng.random(d.shape) < cfg.hot_pixel_fraction
    out = np.where(hot, rng.uniform(cfg.min_range_m, cfg.max_range_m, d.shape), out)
    missing |= (out < cfg.min_range_m) | (out > cfg.max_range_m)
    out[missing] = 0.0
    return out.astype(np.float32)


def temporal_filter(frames: Sequence[np.ndarray], alpha: float = 0.4, delta_m: float = 0.02,
                    persistence: int = 2) -> np.ndarray:
    """Filter a sequence of depth frames (each float (H, W) metres, 0 = missing); return the
    state after the last frame (float32 metres).

    Per pixel: ``s = alpha·d + (1 − alpha)·s`` when both are valid and |d − s| ≤ ``delta_m``;
    a larger change is an outlier (a hot pixel) and ignored, unless it repeats on the next
    frame, which resets ``s = d`` (a real change); an empty ``s`` takes ``d``. When ``d`` is
    missing, ``s`` survives ``persistence`` consecutive missing frames, then becomes missing.
    """
    state = None
    missing_run = outlier_run = None
    for frame in frames:
        d = np.asarray(frame, dtype=np.float32)
        if state is None:
            state = d.copy()
            missing_run = np.where(d > 0, 0, persistence + 1).astype(np.int32)
            outlier_run = np.zeros(d.shape, np.int32)
            continue
        valid = d > 0
        have = state > 0
        close = np.abs(d - state) <= delta_m
        smooth = valid & have & close
        jump = valid & have & ~close
        outlier_run = np.where(jump, outlier_run + 1, 0)
        state = np.where(smooth, alpha * d + (1 - alpha) * state, state)
        reset = (valid & ~have) | (jump & (outlier_run >= 2))
        state = np.where(reset, d, state)
        outlier_run[reset] = 0
        missing_run = np.where(valid, 0, missing_run + 1)
        state = np.where(~valid & (missing_run > persistence), 0.0, state)
    if state is None:
        raise ValueError("temporal_filter: no frames")
    return state.astype(np.float32)


def fill_holes(depth: np.ndarray, mode: str = "farthest", max_passes: int | None = None) -> np.ndarray:
    """Fill missing pixels (0) from their four neighbours: the largest (``"farthest"``) or
    smallest (``"nearest"``) valid neighbour value; passes repeat until no hole is left.

    Input/output float (H, W) metres. An all-missing map is returned unchanged.
    """
    if mode not in ("farthest", "nearest"):
        raise ValueError(f"fill_holes mode {mode!r}: expected 'farthest' or 'nearest'")
    d = np.asarray(depth, dtype=np.float32).copy()
    if not (d > 0).any():
        return d
    passes = max_passes if max_passes is not None else d.shape[0] + d.shape[1]
    fill_value = np.float32(-np.inf) if mode == "farthest" else np.float32(np.inf)
    for _ in range(passes):
        holes = d <= 0
        if not holes.any():
            break
        src = np.where(holes, fill_value, d)
        pad = np.pad(src, 1, constant_values=fill_value)
        neighbours = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
        best = neighbours.max(0) if mode == "farthest" else neighbours.min(0)
        fillable = holes & np.isfinite(best)
        d[fillable] = best[fillable]
    return d


def postprocess(frames: Sequence[np.ndarray], cfg: FilterConfig) -> np.ndarray:
    """The seed's chain on a frame sequence: temporal filter (when > 1 frame), then hole
    filling (unless ``cfg.hole_fill == "none"``). float32 metres in and out."""
    d = temporal_filter(frames, cfg.temporal_alpha, cfg.temporal_delta_m, cfg.persistence) \
        if len(frames) > 1 else np.asarray(frames[0], np.float32)
    if cfg.hole_fill != "none":
        d = fill_holes(d, cfg.hole_fill)
    return d


def to_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """float metres → uint16 millimetres (rounded, clipped to 0–65535; 0 stays "missing")."""
    return np.clip(np.round(np.asarray(depth_m, np.float64) * 1000.0), 0, 65535).astype(np.uint16)
