"""Backgrounds for the plant compositor: procedural belt/table/board surfaces, or random
crops of a user's folder of empty flat-surface images (seed 002, 3.2: cuttings are pasted on
images of the empty working surface)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from clutterkit.errors import UserError


def read_rgb(path: Path, where: str) -> np.ndarray:
    """An image file as RGB uint8 (H, W, 3); :class:`UserError` naming ``where`` when the
    file is missing or not an image."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{where}: image {path} is missing or unreadable")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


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
    image = read_rgb(path, f"backgrounds {path.parent}")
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
