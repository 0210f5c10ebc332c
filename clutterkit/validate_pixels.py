"""The pixel half of :func:`clutterkit.validate.check`: each image's files decoded and held
against its annotations (sizes, masks, panoptic PNG ids, depth and fused channels), in worker
processes."""

from __future__ import annotations

import multiprocessing
import os
import zlib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from pycocotools import mask as mask_utils

from clutterkit.dataset import rgb_to_ids
from clutterkit.masks import rle_areas_and_boxes, rle_bytes, rle_problems
from clutterkit.values import inside_root, is_box, is_number, short_repr

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called after each image's pixel checks."""


def run_pixel_checks(jobs: list[tuple], workers: int, progress: Progress | None) -> list[str]:
    """The problems of every job ``(root, split, image, anns, pan, ...)``: one image's pixel
    checks each, in ``workers`` processes when more than one (forked on POSIX);
    ``progress(done, total)`` after each image."""
    problems: list[str] = []
    total = len(jobs)
    if workers > 1 and total > 1:
        context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            chunk = max(1, total // (4 * workers))
            results = pool.map(_check_job, jobs, chunksize=chunk)
            for done, found in enumerate(results, start=1):
                problems.extend(found)
                if progress is not None:
                    progress(done, total)
    else:
        for done, job in enumerate(jobs, start=1):
            problems.extend(_check_image(*job))
            if progress is not None:
                progress(done, total)
    return problems


def _check_job(args: tuple) -> list[str]:
    return _check_image(*args)


def _check_image(root: Path, split: str, image: dict, anns: list[dict], pan: dict | None,
                 panoptic_pixels: bool, decode_images: bool) -> list[str]:
    """Pixel checks of one image: RLEs (parsed before pycocotools), overlap, amodal, PNGs."""
    where = f"{split} image {image['id']}"
    problems = []
    size = (image["height"], image["width"])
    checked, rles = [], []
    with_amodal = [ann for ann in anns if "amodal_segmentation" in ann]
    found = rle_problems([ann.get("segmentation") for ann in anns]
                         + [ann["amodal_segmentation"] for ann in with_amodal], size,
                         parse_counts=panoptic_pixels)
    amodal_found = dict(zip((id(a) for a in with_amodal), found[len(anns):], strict=True))
    for ann, problem in zip(anns, found[:len(anns)], strict=True):
        amodal_problem = amodal_found.get(id(ann))
        if problem is None and amodal_problem is None:
            checked.append(ann)
            rles.append(rle_bytes(ann["segmentation"]))
        elif problem is not None:
            problems.append(f"{where}: annotation {ann['id']} segmentation {problem}")
        else:
            problems.append(f"{where}: annotation {ann['id']} amodal_segmentation "
                            f"{amodal_problem}")
    visible_areas, boxes = rle_areas_and_boxes(rles)
    for ann, area, box in zip(checked, visible_areas, boxes, strict=True):
        # (an area or bbox of the wrong type is reported by the structure checks)
        if is_number(ann.get("area")) and ann["area"] != area:
            problems.append(f"{where}: annotation {ann['id']} area {short_repr(ann.get('area'))} "
                            f"!= mask area {area}")
        if is_box(ann.get("bbox")) and [round(v) for v in box] != [round(v) for v in ann["bbox"]]:
            problems.append(f"{where}: annotation {ann['id']} bbox is not the visible mask's")
    # Disjoint masks ⇔ their union's area is the sum of their areas; only then is the
    # pairwise IoU needed, to name the overlapping pair.
    if len(rles) > 1 and int(mask_utils.area(mask_utils.merge(rles))) != sum(visible_areas):
        iou = mask_utils.iou(rles, rles, [0] * len(rles))
        np.fill_diagonal(iou, 0.0)
        for i, j in zip(*np.nonzero(np.triu(iou) > 0), strict=True):
            problems.append(f"{where}: visible masks of annotations {checked[i]['id']} and "
                            f"{checked[j]['id']} overlap")
    for k, ann in enumerate(checked):
        if "amodal_segmentation" not in ann or not visible_areas[k]:
            continue
        shared = mask_utils.merge([rles[k], rle_bytes(ann["amodal_segmentation"])], intersect=True)
        if int(mask_utils.area(shared)) != int(visible_areas[k]):
            problems.append(f"{where}: visible mask of annotation {ann['id']} is not inside its "
                            "amodal mask")
    if decode_images:
        problems.extend(_check_decoded(root, where, image, size))
    if pan is not None:
        problems.extend(_check_panoptic_png(root, where, pan, size, panoptic_pixels))
    return problems


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_problem(data: bytes) -> str | None:
    """Why ``data`` is not a complete PNG (signature, every chunk's CRC, an IEND), or None.

    Checked in Python first, so a truncated or damaged file is reported here instead of by
    libpng's own lines on stderr.
    """
    if not data.startswith(PNG_SIGNATURE):
        return "is not a PNG"
    at = len(PNG_SIGNATURE)
    while at + 12 <= len(data):
        length = int.from_bytes(data[at:at + 4], "big")
        kind = data[at + 4:at + 8]
        end = at + 12 + length
        if end > len(data):
            break
        if zlib.crc32(data[at + 4:end - 4]) != int.from_bytes(data[end - 4:end], "big"):
            return f"is damaged (chunk {kind.decode('latin-1')!r} fails its CRC)"
        if kind == b"IEND":
            return None
        at = end
    return "is cut off (no IEND chunk)"


def _decode(path: Path) -> tuple[np.ndarray | None, str | None]:
    """A PNG as stored (IMREAD_UNCHANGED) and None, or None and why it does not decode."""
    data = path.read_bytes()
    problem = _png_problem(data)
    if problem is not None:
        return None, problem
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        array = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    finally:
        cv2.utils.logging.setLogLevel(level)
    return (array, None) if array is not None else (None, "does not decode as an image")


def _check_decoded(root: Path, where: str, image: dict, size: tuple[int, int]) -> list[str]:
    """``images/`` decodes as RGB uint8 (H, W, 3); each channel at (H, W), depth uint16."""
    problems = []
    files = [("file_name", inside_root(root / "images", image.get("file_name")))]
    files += [(k, inside_root(root, v)) for k, v in image.items() if k.endswith("_file")]
    for key, path in files:
        if path is None or not path.is_file():
            continue  # reported by the structure checks
        array, problem = _decode(path)
        if array is None:
            problems.append(f"{where}: {path} {problem}")
            continue
        if array.shape[:2] != size:
            problems.append(f"{where}: {path} is {array.shape[1]}x{array.shape[0]}, the record "
                            f"says {size[1]}x{size[0]} (width x height)")
        elif key == "file_name" and (array.ndim != 3 or array.shape[2] != 3
                                     or array.dtype != np.uint8):
            problems.append(f"{where}: {path} is not 8-bit RGB")
        elif key.startswith("depth") and (array.ndim != 2 or array.dtype != np.uint16):
            problems.append(f"{where}: {path} is not a 16-bit single-channel depth PNG")
    return problems


def _check_panoptic_png(root: Path, where: str, pan: dict, size: tuple[int, int],
                        decode: bool) -> list[str]:
    """The panoptic PNG exists and (when ``decode``) holds exactly its record's segments."""
    path = inside_root(root / "panoptic", pan["file_name"])
    if path is None or not path.is_file():
        return [f"{where}: panoptic PNG {path or pan['file_name']} missing"]
    if not decode:
        return []
    array, problem = _decode(path)
    if array is None:
        return [f"{where}: panoptic PNG {path} {problem}"]
    if array.ndim != 3 or array.shape[2] != 3 or array.dtype != np.uint8:
        return [f"{where}: panoptic PNG {path} is not 8-bit RGB"]
    if array.shape[:2] != size:
        return [f"{where}: panoptic PNG {path} is {array.shape[1]}x{array.shape[0]}, the "
                f"record says {size[1]}x{size[0]}"]
    counts = np.bincount(rgb_to_ids(array[..., ::-1]).ravel())
    found = {int(i): int(counts[i]) for i in np.flatnonzero(counts) if i}
    listed = {s["id"]: s.get("area") for s in pan["segments_info"]}
    if set(found) != set(listed):
        return [f"{where}: panoptic PNG ids {short_repr(sorted(found), 60)} != JSON ids "
                f"{short_repr(sorted(listed), 60)}"]
    wrong = [sid for sid, area in listed.items() if found[sid] != area]
    if wrong:
        return [f"{where}: panoptic segment {wrong[0]} area {listed[wrong[0]]} != its "
                f"{found[wrong[0]]} PNG pixels"]
    return []
