"""Contact sheets: tiles of a split with coloured instances, a class legend and OoS per tile.

A sheet is one PNG, claimed through :func:`clutterkit.outdir.claim_file`: never written
inside a folder clutterkit wrote (a dataset's ``images/``…), never over an existing file
without ``--overwrite``, and ``--overwrite`` replaces only a sheet: every sheet carries the
PNG text chunk :data:`SHEET_TEXT` (``tEXt`` keyword ``Software``), and a file without it is
someone else's.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np

from clutterkit.dataset import Dataset, encode_png
from clutterkit.errors import UserError
from clutterkit.masks import decode_rle
from clutterkit.outdir import atomic_write_bytes, claim_file

SHEET_TEXT = (b"Software", b"clutterkit show")
"""The PNG ``tEXt`` chunk (keyword, text) that marks a contact sheet clutterkit wrote."""
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_IHDR_END = len(_PNG_SIGNATURE) + 8 + 13 + 4  # signature, IHDR (length, type, data, CRC)

TILE = 256
# Distinct class colours (RGB), cycled for datasets with many classes.
PALETTE = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
           (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212),
           (0, 128, 128), (220, 190, 255), (170, 110, 40), (255, 250, 200), (128, 0, 0),
           (170, 255, 195), (128, 128, 0)]


def class_colour(category_id: int) -> tuple[int, int, int]:
    """The sheet colour (RGB) of a category id (ids from 1)."""
    return PALETTE[(category_id - 1) % len(PALETTE)]


def _tile(ds: Dataset, image: dict, anns: list[dict]) -> np.ndarray:
    rgb = ds.read_image(image).astype(np.float32)
    overlay = rgb.copy()
    edges = np.zeros(rgb.shape[:2], np.uint8)
    for ann in anns:
        mask = decode_rle(ann["segmentation"])
        overlay[mask] = 0.45 * overlay[mask] + 0.55 * np.array(class_colour(ann["category_id"]))
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(edges, contours, -1, 1, 1)
    overlay[edges > 0] = 255
    h, w = rgb.shape[:2]
    scale = TILE / max(h, w)
    tile = cv2.resize(overlay.astype(np.uint8), (int(w * scale), int(h * scale)),
                      interpolation=cv2.INTER_AREA)
    canvas = np.full((TILE, TILE, 3), 24, np.uint8)
    canvas[:tile.shape[0], :tile.shape[1]] = tile
    oos = image.get("oos")
    label = f"#{image['id']} n={len(anns)}"
    if oos:
        label += f" oos {oos['bbox']:.2f}/{oos['convex']:.2f}"
    if image.get("occlusion"):
        label += f" {image['occlusion'][0].upper()}"
    # Caption just below the image (over its bottom edge when the image fills the tile).
    bottom = min(tile.shape[0] + 16, TILE)
    cv2.rectangle(canvas, (0, bottom - 16), (TILE, bottom), (0, 0, 0), -1)
    cv2.putText(canvas, label, (3, bottom - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255),
                1, cv2.LINE_AA)
    return canvas


def with_sheet_mark(png: bytes) -> bytes:
    """``png`` (a PNG file's bytes) with the :data:`SHEET_TEXT` chunk right after IHDR."""
    if not png.startswith(_PNG_SIGNATURE):
        raise ValueError("not PNG bytes")
    data = SHEET_TEXT[0] + b"\x00" + SHEET_TEXT[1]
    chunk = (struct.pack(">I", len(data)) + b"tEXt" + data
             + struct.pack(">I", zlib.crc32(b"tEXt" + data)))
    return png[:_IHDR_END] + chunk + png[_IHDR_END:]


def is_sheet(path: str | Path) -> bool:
    """Whether the file at ``path`` is a PNG carrying the :data:`SHEET_TEXT` chunk (read from
    the chunks before the image data; the pixels are not decoded)."""
    try:
        with open(path, "rb") as fh:
            if fh.read(len(_PNG_SIGNATURE)) != _PNG_SIGNATURE:
                return False
            while True:
                head = fh.read(8)
                if len(head) < 8:
                    return False
                length, kind = struct.unpack(">I", head[:4])[0], head[4:]
                if kind in (b"IDAT", b"IEND") or length > 1 << 20:
                    return False
                data = fh.read(length)
                fh.read(4)  # CRC
                if kind == b"tEXt" and data == SHEET_TEXT[0] + b"\x00" + SHEET_TEXT[1]:
                    return True
    except OSError:
        return False


MAX_TILES = 400
"""Most tiles on one sheet (20 × 20 tiles of 256 px: a 5120 px square)."""


def contact_sheet(root: str | Path, *, split: str = "train", num: int = 16,
                  out: str | Path = "sheet.png", overwrite: bool = False) -> Path:
    """Write a PNG contact sheet of the first ``num`` images of ``split``; returns its path.

    Tiles are 256 px; instances are tinted by class with white outlines; each tile's caption
    gives the image id, instance count, OoS (bbox/convex) and occlusion level (N/C). A legend
    row names the classes. ``out`` is refused inside a clutterkit folder, and when it exists
    unless ``overwrite`` and it is a sheet (:func:`is_sheet`); checked before any drawing.
    """
    if not 1 <= num <= MAX_TILES:
        raise UserError(f"--num {num}: need 1 to {MAX_TILES} tiles")
    out = claim_file(out, overwrite=overwrite, inputs=[root])
    if out.exists() and not is_sheet(out):
        raise UserError(f"--out {out}: exists and is not a contact sheet clutterkit wrote; "
                        "refusing to replace it (choose another file)")
    ds = Dataset(root)
    coco = ds.coco(split)
    images = sorted(coco.dataset["images"], key=lambda i: i["id"])[:num]
    if not images:
        raise UserError(f"{root}: split {split!r} has no images")
    cols = int(np.ceil(np.sqrt(len(images))))
    rows = int(np.ceil(len(images) / cols))
    things = [c for c in ds.categories if c.get("isthing", 1)]
    legend_h = 22 * int(np.ceil(len(things) / 4)) + 8
    sheet = np.full((rows * TILE + legend_h, cols * TILE, 3), 16, np.uint8)
    for k, image in enumerate(images):
        r, c = divmod(k, cols)
        anns = coco.imgToAnns.get(image["id"], [])
        sheet[r * TILE:(r + 1) * TILE, c * TILE:(c + 1) * TILE] = _tile(ds, image, anns)
    y0 = rows * TILE + 6
    slot = max(sheet.shape[1] // 4, 160)
    for k, cat in enumerate(things):
        r, c = divmod(k, 4)
        x, y = 6 + c * slot, y0 + r * 22
        cv2.rectangle(sheet, (x, y), (x + 14, y + 14), class_colour(cat["id"]), -1)
        cv2.putText(sheet, cat["name"], (x + 20, y + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                    (235, 235, 235), 1, cv2.LINE_AA)
    atomic_write_bytes(out, with_sheet_mark(encode_png(sheet)))
    return out
