"""F-RGBD early fusion (000_ab76e0d81fdef510.txt §2.4, Eq. 1–3) and ``clutterkit fuse``
(:func:`fuse_folders`; the command's options are in ``synth/cli.py``).

How the F-RGBD image is made, exactly:

1. **D** (8 bits). Depth ``z`` in metres is mapped linearly over ``[near, far]``:
   ``D = 255 · clip((z − near) / (far − near), 0, 1)`` — *black-to-white*: near is dark,
   far is bright, as the seed's RealSense colour mode (§2.2). ``near_dark=False`` gives the
   opposite map ``255 − D``. Pixels without a reading (z = 0) get D = 0.
2. **Eq. 1**: ``C_k = α · channel_k + D`` for k = R, G, B, in float (0 … 255·α + 255).
3. **Normalisation to 0–255**: ``F = 255 · (C − min C) / (max C − min C)`` with min and max
   taken over all pixels and all three channels of the image (one affine map per image, so
   the hue relations between channels survive); rounded to uint8. A constant image → 0.

``alpha = "auto"`` (:func:`choose_alpha`) scans α over a grid and keeps the α that maximises
Eq. 2's between-class variance ``g = w0 (μ0 − μ)² + w1 (μ1 − μ)²`` of the F-RGBD grey level
(mean of the three channels) between foreground (cucumbers) and background pixels, among
the α whose *colour distortion* stays within a bound. The seed bounded distortion by eye;
here it is a number: ``distortion = mean over pixels of |chroma(F) − chroma(RGB)| / 255``,
where ``chroma(X)_k = X_k − mean_k X`` (the pixel's colour with its grey level removed). D
adds grey and the normalisation rescales, so this measures how much the colour contrast of
the RGB image is lost or exaggerated. Without masks (real captures), foreground and
background are split by Otsu's threshold of each candidate's grey image (Otsu's criterion
is Eq. 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from clutterkit.errors import UserError, c_output_silenced
from clutterkit.outdir import atomic_write_bytes, claim_dir
from clutterkit.progress import ProgressBar
from clutterkit.synth.depth import fill_holes, temporal_filter, to_millimetres

SEED_ALPHA = 0.75  # §2.4


@dataclass
class FusionConfig:
    """F-RGBD settings (§2.4)."""

    alpha: float | str = SEED_ALPHA
    """α of Eq. 1, or "auto" (maximise Eq. 2's g within ``max_distortion``)."""
    near_m: float = field(default=0.35, metadata={"min": 0.0})
    """Depth mapped to D = 0 (metres; the box rim is about here for the default camera)."""
    far_m: float = field(default=0.75, metadata={"min": 0.0})
    """Depth mapped to D = 255 (metres; just below the box floor)."""
    near_dark: bool = True
    """Black-to-white (near dark, the seed's camera mode); False: near bright."""
    max_distortion: float = field(default=0.06, metadata={"min": 0.0, "max": 1.0})
    """Bound on the colour distortion (fraction of 255) for ``alpha: auto``."""
    alpha_grid: tuple[float, float, int] = (0.05, 3.0, 60)
    """Candidates for ``alpha: auto``: ``numpy.linspace(start, stop, num)``."""

    def check(self) -> None:
        """One-line errors for values outside their range (NaN and infinity included)."""
        if isinstance(self.alpha, str) and self.alpha != "auto":
            raise UserError(f"fusion.alpha={self.alpha!r}: expected a number or 'auto'")
        if not isinstance(self.alpha, str) and not (math.isfinite(self.alpha) and self.alpha >= 0):
            raise UserError(f"fusion.alpha={self.alpha}: must be a finite number >= 0")
        for name in ("near_m", "far_m", "max_distortion"):
            if not math.isfinite(getattr(self, name)):
                raise UserError(f"fusion.{name}={getattr(self, name)}: must be finite")
        if self.far_m <= self.near_m:
            raise UserError(f"fusion.far_m={self.far_m} must exceed fusion.near_m={self.near_m}")


def depth_to_8bit(depth_m: np.ndarray, near_m: float, far_m: float,
                  near_dark: bool = True) -> np.ndarray:
    """D of step 1: float (H, W) metres → float32 (H, W) in 0–255 (0 where depth is 0)."""
    z = np.asarray(depth_m, np.float32)
    d = 255.0 * np.clip((z - near_m) / (far_m - near_m), 0.0, 1.0)
    if not near_dark:
        d = 255.0 - d
    return np.where(z > 0, d, 0.0).astype(np.float32)


def fuse(rgb: np.ndarray, d8: np.ndarray, alpha: float) -> np.ndarray:
    """Eq. 1 + normalisation: uint8 (H, W, 3) RGB and D (H, W) in 0–255 → uint8 F-RGBD."""
    c = alpha * np.asarray(rgb, np.float32) + np.asarray(d8, np.float32)[..., None]
    lo, hi = float(c.min()), float(c.max())
    if hi - lo < 1e-6:
        return np.zeros(c.shape, np.uint8)
    return np.round(255.0 * (c - lo) / (hi - lo)).astype(np.uint8)


def between_class_variance(gray: np.ndarray, foreground: np.ndarray) -> float:
    """Eq. 2–3: g = w0 (μ0 − μ)² + w1 (μ1 − μ)² of grey values, w = pixel shares."""
    g = np.asarray(gray, np.float64)
    fg = np.asarray(foreground, bool)
    n = g.size
    n1 = int(fg.sum())
    n0 = n - n1
    if n0 == 0 or n1 == 0:
        return 0.0
    w0, w1 = n0 / n, n1 / n
    mu0, mu1 = float(g[~fg].mean()), float(g[fg].mean())
    mu = w0 * mu0 + w1 * mu1
    return float(w0 * (mu0 - mu) ** 2 + w1 * (mu1 - mu) ** 2)


def colour_distortion(fused: np.ndarray, rgb: np.ndarray) -> float:
    """Mean |chroma(fused) − chroma(rgb)| / 255 (see the module docstring)."""
    f = np.asarray(fused, np.float32)
    r = np.asarray(rgb, np.float32)
    cf = f - f.mean(axis=-1, keepdims=True)
    cr = r - r.mean(axis=-1, keepdims=True)
    return float(np.abs(cf - cr).mean() / 255.0)


def grey(image: np.ndarray) -> np.ndarray:
    """Mean of the three channels, float32 (H, W)."""
    return np.asarray(image, np.float32).mean(axis=-1)


@dataclass
class AlphaChoice:
    """Result of :func:`choose_alpha`: the α, its g and distortion, and the whole scan."""

    alpha: float
    g: float
    distortion: float
    scan: list[tuple[float, float, float]]  # (alpha, g, distortion) per candidate


def choose_alpha(rgb: np.ndarray, d8: np.ndarray, foreground: np.ndarray | None,
                 max_distortion: float, alphas: np.ndarray) -> AlphaChoice:
    """α maximising Eq. 2's g subject to ``colour_distortion ≤ max_distortion``.

    ``foreground``: bool (H, W) object pixels, or None to split each candidate's grey image
    by Otsu's threshold. When no candidate meets the bound, the least distorting one wins.
    """
    scan = []
    for a in np.asarray(alphas, float):
        fused = fuse(rgb, d8, float(a))
        gray = grey(fused)
        if foreground is None:
            thr, _ = cv2.threshold(np.round(gray).astype(np.uint8), 0, 255,
                                   cv2.THRESH_BINARY + cv2.THRESH_OTSU)
            fg = gray > thr
        else:
            fg = foreground
        scan.append((float(a), between_class_variance(gray, fg), colour_distortion(fused, rgb)))
    allowed = [s for s in scan if s[2] <= max_distortion]
    best = max(allowed, key=lambda s: s[1]) if allowed else min(scan, key=lambda s: s[2])
    return AlphaChoice(alpha=best[0], g=best[1], distortion=best[2], scan=scan)


def fuse_rgbd(rgb: np.ndarray, depth_m: np.ndarray, cfg: FusionConfig,
              foreground: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """The F-RGBD image (uint8 (H, W, 3)) of an RGB + depth (metres) pair, and the α used."""
    d8 = depth_to_8bit(depth_m, cfg.near_m, cfg.far_m, cfg.near_dark)
    if cfg.alpha == "auto":
        alpha = choose_alpha(rgb, d8, foreground, cfg.max_distortion,
                             np.linspace(*cfg.alpha_grid[:2], int(cfg.alpha_grid[2]))).alpha
    else:
        alpha = float(cfg.alpha)
    return fuse(rgb, d8, alpha), alpha


# ----------------------------------------------------------------------------- CLI

IMAGE_SUFFIXES = (".png",)


def _pairs(rgb_dir: Path, depth_dir: Path) -> list[tuple[Path, Path]]:
    """(colour, depth) files matched by stem; errors name the file without a partner."""
    for folder, flag in ((rgb_dir, "--rgb"), (depth_dir, "--depth")):
        if not folder.is_dir():
            raise UserError(f"{flag} {folder}: not a folder")
    rgb = {p.stem: p for p in sorted(rgb_dir.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}
    dep = {p.stem: p for p in sorted(depth_dir.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}
    if not rgb:
        raise UserError(f"--rgb {rgb_dir}: no PNG images")
    for stem, path in rgb.items():
        if stem not in dep:
            raise UserError(f"{path}: no depth partner {depth_dir / (stem + '.png')} "
                            "(pairs are matched by file name)")
    for stem, path in dep.items():
        if stem not in rgb:
            raise UserError(f"{path}: no colour partner {rgb_dir / (stem + '.png')} "
                            "(pairs are matched by file name)")
    return [(rgb[s], dep[s]) for s in sorted(rgb)]


def _read_pair(rgb_path: Path, depth_path: Path, depth_scale: float):
    with c_output_silenced(stdout=False):  # libpng prints its own error before ours
        rgb = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR)
        raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
    if rgb is None:
        raise UserError(f"{rgb_path}: not a readable image")
    if raw is None:
        raise UserError(f"{depth_path}: not a readable image")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise UserError(f"{depth_path}: depth must be a single-channel 16-bit PNG (got "
                        f"{raw.dtype}, {raw.ndim} dims); 8-bit depth has lost its range — "
                        "export the raw 16-bit depth")
    if raw.shape != rgb.shape[:2]:
        raise UserError(f"{depth_path}: size {raw.shape[1]}x{raw.shape[0]} differs from "
                        f"{rgb_path} ({rgb.shape[1]}x{rgb.shape[0]}); align depth to colour")
    return cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB), raw.astype(np.float32) * depth_scale


FUSED_KIND = "fused"
"""The ``outdir`` kind of a folder ``clutterkit fuse`` writes."""
FUSED_OUTPUTS = ("fused", "depth")
"""What ``clutterkit fuse`` writes in ``--out`` (``depth/`` only with ``--filters``)."""


def _alpha_value(alpha: str) -> float | str:
    """``--alpha`` text → a finite number >= 0 or ``"auto"`` (one-line error otherwise)."""
    if alpha == "auto":
        return "auto"
    try:
        value = float(alpha)
    except ValueError:
        raise UserError(f"--alpha {alpha!r}: expected a number or 'auto'") from None
    if not math.isfinite(value) or value < 0:
        raise UserError(f"--alpha {alpha}: expected a finite number >= 0 or 'auto'")
    return value


def fuse_folders(rgb: Path, depth: Path, out: Path, *, alpha: str = str(SEED_ALPHA),
                 filters: str = "", depth_scale: float = 0.001, near: float = 0.35,
                 far: float = 0.75, near_bright: bool = False, hole_mode: str = "farthest",
                 overwrite: bool = False, progress: bool = False) -> str:
    """``clutterkit fuse``: F-RGBD images of the (colour, depth) PNG pairs of two folders.

    Pairs are matched by file stem. Depth PNGs are uint16 in units of ``depth_scale``
    metres; ``near``/``far`` in metres. Writes ``out/fused/<stem>.png`` (uint8 RGB) and,
    when ``filters`` (comma list of ``temporal``, ``holes``) are given, the filtered depth
    as ``out/depth/<stem>.png`` (uint16 mm). ``out`` is claimed through
    :func:`clutterkit.outdir.claim_dir` (kind ``fused``) after every check, so an existing
    folder is replaced only with ``overwrite`` and only when ``fuse`` wrote it. Returns the
    one-line summary.
    """
    from clutterkit.dataset import encode_png  # start-up: defers pycocotools

    wanted = [f.strip() for f in filters.split(",") if f.strip()]
    unknown = [f for f in wanted if f not in ("temporal", "holes")]
    if unknown:
        raise UserError(f"--filters: unknown filter(s) {unknown}; expected temporal, holes")
    if hole_mode not in ("farthest", "nearest"):
        raise UserError(f"--hole-mode {hole_mode!r}: expected farthest or nearest")
    if not math.isfinite(depth_scale) or depth_scale <= 0:
        raise UserError(f"--depth-scale {depth_scale}: must be a finite number > 0")
    for flag, value in (("--near", near), ("--far", far)):
        if not math.isfinite(value) or value < 0:
            raise UserError(f"{flag} {value}: must be a finite distance >= 0 (metres)")
    cfg = FusionConfig(alpha=_alpha_value(alpha), near_m=near, far_m=far,
                       near_dark=not near_bright)
    cfg.check()
    pairs = _pairs(rgb, depth)
    claim = claim_dir(out, FUSED_KIND, owned=FUSED_OUTPUTS, overwrite=overwrite,
                      inputs=[rgb, depth])
    history: list[np.ndarray] = []
    alphas = []
    try:
        with ProgressBar("fusing", len(pairs), enabled=progress) as bar:
            for rgb_path, depth_path in pairs:
                image, z = _read_pair(rgb_path, depth_path, depth_scale)
                if "temporal" in wanted:
                    if history and history[-1].shape != z.shape:
                        raise UserError(f"{depth_path}: size differs from the previous frame; "
                                        "the temporal filter needs one sequence of equal-size "
                                        "frames")
                    history = (history + [z])[-4:]
                    z = temporal_filter(history)
                if "holes" in wanted:
                    z = fill_holes(z, hole_mode)
                fused, used = fuse_rgbd(image, z, cfg)
                alphas.append(used)
                atomic_write_bytes(out / "fused" / f"{rgb_path.stem}.png", encode_png(fused))
                if wanted:
                    atomic_write_bytes(out / "depth" / f"{rgb_path.stem}.png",
                                       encode_png(to_millimetres(z)))
                bar.advance()
    except BaseException:  # a bad pair half-way: leave no half output behind
        claim.discard()
        raise
    finally:
        claim.release()
    alpha_text = f"alpha {alphas[0]:.3f}" if cfg.alpha != "auto" else \
        f"alpha auto (mean {np.mean(alphas):.3f})"
    return (f"fused {len(pairs)} pair(s) into {out / 'fused'} ({alpha_text}"
            f"{'; filters ' + ','.join(wanted) if wanted else ''})")
