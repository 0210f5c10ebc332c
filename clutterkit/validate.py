"""The dataset validator: the whole contract of ``D/``, every problem at once.

:func:`check` returns all problems of a dataset directory as one-line strings;
:func:`validate` raises one :class:`~clutterkit.dataset.DatasetError` that lists the first
few and counts the rest. What is checked (``../shared/DESIGN.md``, "The dataset directory"):

- the manifest: a JSON object with ``generator``, ``categories`` (ids ≥ 1, unique, with
  ``name`` and ``isthing``) and ``splits`` (image counts); ``num_images`` their sum;
- every split's ``instances_*.json`` and ``panoptic_*.json``: UTF-8 JSON objects with
  ``info``, ``licenses`` and lists of records of the right shape, loadable by pycocotools;
  the number of images equals the manifest's count for the split;
- ids: image and annotation ids are integers ≥ 1, unique over all splits; every
  annotation names an image of its split and a thing category of the manifest; every
  ``occluded_by`` entry is another annotation of the same image; every category of a split
  file is the manifest's;
- files: ``file_name`` (relative to ``images/``), every ``*_file`` (relative to ``D``) and
  the panoptic PNG exist inside ``D``; each is a complete PNG (every chunk's CRC) that
  decodes at the recorded height × width (images RGB uint8, ``depth*`` uint16);
- masks: ``segmentation`` and ``amodal_segmentation`` are compressed RLE with str counts
  of the image's size, parsed by :func:`clutterkit.masks.rle_problems` *before* pycocotools
  sees them (a malformed string fails at once instead of hanging pycocotools); ``area`` and
  ``bbox`` are the visible mask's; visible masks of one image never overlap; visible ⊆
  amodal;
- grasps (when an annotation has ``grasps``, the simulated grasp labels of ``synth ycb``):
  a list of ``[cx, cy, w, h, theta_deg]`` rectangles, each 5 finite numbers with w, h > 0,
  theta in [0, 180) and the centre inside the image (0 ≤ cx ≤ width − 1, 0 ≤ cy ≤
  height − 1, OpenCV pixel centres); one problem per bad rectangle;
- panoptic: one record per image; segment ids unique; the k-th annotation of an image
  (in id order) is segment k with its category and area; other segments are stuff; the
  PNG's ids and pixel counts equal the record's segments.

``quick=True`` (``clutterkit validate --quick``) skips decoding ``images/`` and the extra
channels; their presence is still checked. The generation runner's own call,
``panoptic_pixels=False``, decodes no PNG and does not re-parse the RLEs pycocotools has
just encoded (see :func:`check`), so it stays a small part of generation time.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import zlib
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import Any

import cv2
import numpy as np

from clutterkit.dataset import (
    MANIFEST,
    SPLITS,
    DatasetError,
    read_json,
    read_manifest,
    rgb_to_ids,
)
from clutterkit.masks import rle_areas_and_boxes, rle_bytes, rle_problems

SHOWN = 5
"""How many problems :func:`validate`'s one-line error lists before counting the rest."""

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called after each image's pixel checks."""


def check(root: str | Path, *, quick: bool = False, max_images: int | None = None,
          workers: int = 1, panoptic_pixels: bool = True,
          progress: Progress | None = None) -> list[str]:
    """All problems of the dataset directory ``root`` as one-line strings ([] = valid).

    ``quick``: skip decoding ``images/`` and channel PNGs (presence still checked).
    ``max_images``: run the per-image pixel checks on the first that many images only
    (None = all). ``workers`` > 1 runs the per-image checks in that many processes.
    ``panoptic_pixels=False`` is the writer's own check (the generation runner passes it):
    :func:`~clutterkit.dataset.write_sample` checked the very arrays it encoded, and
    pycocotools encoded the RLEs, so no PNG is decoded (presence only) and RLE counts are
    not re-parsed; ids, references, areas, boxes, overlap and amodal are still checked.
    ``progress(done, total)`` is called as images are checked.
    """
    root = Path(root)
    try:
        manifest = read_manifest(root)
    except DatasetError as err:
        return [str(err)]
    problems: list[str] = []
    categories = {c["id"]: c for c in manifest["categories"]}
    _check_manifest(manifest, problems)
    seen_images: dict[int, str] = {}
    seen_anns: dict[int, str] = {}
    jobs: list[tuple] = []
    for split in SPLITS:
        jobs.extend(_check_split(root, split, manifest, categories, seen_images, seen_anns,
                                 problems))
    if max_images is not None:
        jobs = jobs[:max_images]
    decode_images = panoptic_pixels and not quick
    jobs = [(root, *job, panoptic_pixels, decode_images) for job in jobs]
    problems.extend(_run_jobs(jobs, workers, progress))
    return problems


def validate(root: str | Path, *, quick: bool = False, max_images: int | None = None,
             workers: int = 1, panoptic_pixels: bool = True,
             progress: Progress | None = None) -> None:
    """Raise :class:`~clutterkit.dataset.DatasetError` when :func:`check` finds problems.

    The one-line message lists the first :data:`SHOWN` problems and counts the others
    (:func:`summarize`); the arguments are :func:`check`'s.
    """
    problems = check(root, quick=quick, max_images=max_images, workers=workers,
                     panoptic_pixels=panoptic_pixels, progress=progress)
    if problems:
        raise DatasetError(summarize(root, problems))


def summarize(root: str | Path, problems: list[str], shown: int = SHOWN) -> str:
    """One line: ``"D: invalid dataset (N problems): p1; p2; …; and M more"``."""
    if len(problems) == 1:
        return problems[0] if problems[0].startswith(str(root)) else f"{root}: {problems[0]}"
    more = f"; and {len(problems) - shown} more" if len(problems) > shown else ""
    return (f"{root}: invalid dataset ({len(problems)} problems): "
            + "; ".join(problems[:shown]) + more)


# ----------------------------------------------------------------------------- structure


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A finite int or float: not a bool, not a str, not an int past the float range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _is_box(value: Any) -> bool:
    return isinstance(value, list) and len(value) == 4 and all(map(is_number, value))


def _short(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters, so no problem line grows unbounded."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 1] + "…"


def grasp_rect_problem(rect: Any, width: int | None, height: int | None) -> str | None:
    """What is wrong with one ``grasps`` rectangle ``[cx, cy, w, h, theta_deg]`` (pixels of a
    ``width`` × ``height`` image; None: size unknown, the centre is not checked), or None
    when it is valid (module doc, *grasps*)."""
    if not (isinstance(rect, list) and len(rect) == 5 and all(map(is_number, rect))):
        return "is not a list of 5 finite numbers [cx, cy, w, h, theta_deg]"
    cx, cy, w, h, theta = rect
    if not (w > 0 and h > 0):
        return f"w {w:g} and h {h:g} must be > 0"
    if not 0 <= theta < 180:
        return f"theta_deg {theta:g} is not in [0, 180)"
    if width is not None and height is not None and not (0 <= cx <= width - 1
                                                         and 0 <= cy <= height - 1):
        return f"centre ({cx:g}, {cy:g}) is outside the {width}x{height} image"
    return None


def _check_grasps(where: str, aid: int, grasps: Any, image: dict, problems: list[str]) -> None:
    """One problem per bad rectangle of annotation ``aid``'s ``grasps`` (module doc)."""
    if not isinstance(grasps, list):
        problems.append(f"{where}: annotation {aid} grasps {_short(grasps)} is not a list of "
                        "rectangles")
        return
    w, h = image.get("width"), image.get("height")
    size = (w, h) if _is_int(w) and _is_int(h) else (None, None)
    for k, rect in enumerate(grasps):
        problem = grasp_rect_problem(rect, *size)
        if problem is not None:
            problems.append(f"{where}: annotation {aid} grasps[{k}] {_short(rect)}: {problem}")


def _check_manifest(manifest: dict, problems: list[str]) -> None:
    """Category fields and image counts of a manifest that :func:`read_manifest` accepted."""
    for cat in manifest["categories"]:
        if cat.get("isthing") not in (0, 1):
            problems.append(f"{MANIFEST}: category {cat['id']} has no 'isthing' (0 or 1)")
    total = sum(manifest["splits"].get(s, 0) for s in SPLITS)
    if "num_images" in manifest and manifest["num_images"] != total:
        problems.append(f"{MANIFEST}: num_images {_short(manifest['num_images'])} != "
                        f"{total}, the sum of its splits")


def _records(data: dict, key: str, where: str, problems: list[str]) -> list[dict]:
    """``data[key]`` when it is a list of objects; else a problem and []."""
    value = data.get(key)
    if not isinstance(value, list):
        problems.append(f"{where}: {key!r} is not a list")
        return []
    bad = [k for k, v in enumerate(value) if not isinstance(v, dict)]
    if bad:
        problems.append(f"{where}: {key}[{bad[0]}] is not an object ({len(bad)} such)")
    return [v for v in value if isinstance(v, dict)]


def _read_split_file(path: Path, problems: list[str]) -> dict | None:
    if not path.is_file():
        problems.append(f"{path}: missing")
        return None
    try:
        data = read_json(path, error=DatasetError)
    except DatasetError as err:
        problems.append(str(err))
        return None
    if not isinstance(data, dict):
        problems.append(f"{path}: expected a JSON object, got {type(data).__name__}")
        return None
    return data


def _inside(root: Path, relative: Any) -> Path | None:
    """``root / relative`` for a relative POSIX path that stays inside ``root``, else None."""
    if not isinstance(relative, str) or not relative:
        return None
    pure = PurePosixPath(relative)
    if pure.is_absolute() or ".." in pure.parts or "\\" in relative:
        return None
    return root / pure


def _check_categories(cats: list[dict], manifest_cats: dict[int, dict], where: str,
                      problems: list[str], things_only: bool) -> None:
    for cat in cats:
        cid = cat.get("id")
        known = manifest_cats.get(cid) if _is_int(cid) else None
        if known is None:
            problems.append(f"{where}: category id {_short(cid)} is not a category of {MANIFEST}")
        elif cat.get("name") != known.get("name"):
            problems.append(f"{where}: category {cid} is named {_short(cat.get('name'))}, "
                            f"{MANIFEST} says {_short(known.get('name'))}")
        elif things_only and not known.get("isthing", 1):
            problems.append(f"{where}: category {cid} is stuff; instances files list things only")
        if "isthing" not in cat:
            problems.append(f"{where}: category {_short(cid)} has no 'isthing'")


def _check_split(root: Path, split: str, manifest: dict, categories: dict[int, dict],
                 seen_images: dict[int, str], seen_anns: dict[int, str],
                 problems: list[str]) -> list[tuple]:
    """Structure, ids and references of one split; returns its per-image pixel jobs."""
    inst_path = root / "annotations" / f"instances_{split}.json"
    pan_path = root / "annotations" / f"panoptic_{split}.json"
    inst = _read_split_file(inst_path, problems)
    pan = _read_split_file(pan_path, problems)
    if inst is None:
        return []
    name = inst_path.name
    before = len(problems)
    for key in ("info", "licenses"):
        if key not in inst:
            problems.append(f"{name}: missing {key!r}")
    images = _records(inst, "images", name, problems)
    anns = _records(inst, "annotations", name, problems)
    _check_categories(_records(inst, "categories", name, problems), categories, name,
                      problems, things_only=True)
    expected = manifest["splits"].get(split, 0)
    if len(images) != expected:
        problems.append(f"{name}: {len(images)} images, {MANIFEST} says {expected}")

    split_images = {}  # every record with a valid id: what annotations may name
    sized = set()  # those with a valid size too: what the pixel checks can run on
    for k, image in enumerate(images):
        iid = _new_id(name, "image", k, image, seen_images, split, problems)
        if iid is None:
            continue
        split_images[iid] = image
        h, w = image.get("height"), image.get("width")
        if not (_is_int(h) and _is_int(w) and h >= 1 and w >= 1):
            problems.append(f"{name}: image {iid} height/width {_short(h)}x{_short(w)} are "
                            "not integers >= 1")
            continue
        _check_image_files(root, name, image, problems)
        sized.add(iid)

    things = {cid for cid, c in categories.items() if c.get("isthing", 1)}
    by_image: dict[int, list[dict]] = {}
    for k, ann in enumerate(anns):
        aid = _new_id(name, "annotation", k, ann, seen_anns, split, problems)
        if aid is None:
            continue
        if not _is_int(ann.get("category_id")) or ann["category_id"] not in things:
            problems.append(f"{name}: annotation {aid} category_id "
                            f"{_short(ann.get('category_id'))} is not a thing category of "
                            f"{MANIFEST} ({sorted(things)})")
        if not is_number(ann.get("area")):
            problems.append(f"{name}: annotation {aid} area {_short(ann.get('area'))} is not "
                            "a number")
        if not _is_box(ann.get("bbox")):
            problems.append(f"{name}: annotation {aid} bbox {_short(ann.get('bbox'))} is not "
                            "[x, y, w, h]")
        if ann.get("iscrowd") != 0:
            problems.append(f"{name}: annotation {aid} iscrowd {_short(ann.get('iscrowd'))} "
                            "is not 0")
        if not _is_int(ann.get("image_id")) or ann["image_id"] not in split_images:
            problems.append(f"{name}: annotation {aid} names image "
                            f"{_short(ann.get('image_id'))}, which {split} does not hold")
            continue
        if "grasps" in ann:
            _check_grasps(name, aid, ann["grasps"], split_images[ann["image_id"]], problems)
        by_image.setdefault(ann["image_id"], []).append(ann)
    for group in by_image.values():
        group.sort(key=lambda a: a["id"])
        _check_occluded_by(name, group, problems)

    if len(problems) == before:  # pycocotools needs the shape checked above
        _pycocotools_loads(inst, inst_path, problems)
    panoptic = _check_panoptic(pan, pan_path.name, split_images, by_image, categories,
                               problems) if pan is not None else {}
    return [(split, image, by_image.get(iid, []), panoptic.get(iid))
            for iid, image in split_images.items() if iid in sized]


def _new_id(where: str, kind: str, k: int, record: dict, seen: dict[int, str], split: str,
            problems: list[str]) -> int | None:
    """``record["id"]`` when it is an integer ≥ 1 not seen in any split (then noted in
    ``seen``); else a problem and None."""
    rid = record.get("id")
    if not _is_int(rid) or rid < 1:
        problems.append(f"{where}: {kind}s[{k}] id {_short(rid)} is not an integer >= 1")
        return None
    if rid in seen:
        problems.append(f"{where}: {kind} id {rid} repeated (also in {seen[rid]})")
        return None
    seen[rid] = split
    return rid


def _check_image_files(root: Path, where: str, image: dict, problems: list[str]) -> None:
    """``file_name`` under ``images/`` and each ``*_file`` under ``root`` exist."""
    iid = image["id"]
    named = [("file_name", root / "images", image.get("file_name"))]
    named += [(key, root, value) for key, value in image.items() if key.endswith("_file")]
    for key, base, relative in named:
        path = _inside(base, relative)
        if path is None:
            problems.append(f"{where}: image {iid} {key} {_short(relative)} is not a relative "
                            f"path inside {base}")
        elif not path.is_file():
            problems.append(f"{where}: image {iid} {key}: {path} missing")


def _check_occluded_by(where: str, anns: list[dict], problems: list[str]) -> None:
    """Each ``occluded_by`` entry is the id of another annotation of the same image."""
    ids = {a["id"] for a in anns}
    for ann in anns:
        if "occluded_by" not in ann:
            continue
        occluders = ann["occluded_by"]
        if not isinstance(occluders, list):
            problems.append(f"{where}: annotation {ann['id']} occluded_by is not a list")
            continue
        wrong = [o for o in occluders if not _is_int(o) or o not in ids or o == ann["id"]]
        if wrong:
            problems.append(f"{where}: annotation {ann['id']} occluded_by {_short(wrong)}: "
                            f"not other annotations of image {ann['image_id']}")


def _pycocotools_loads(data: dict, path: Path, problems: list[str]) -> None:
    from pycocotools.coco import COCO

    coco = COCO()
    coco.dataset = data
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            coco.createIndex()
    except Exception as err:  # pycocotools raises assorted errors on odd records
        problems.append(f"{path}: pycocotools cannot load it ({_short(err, 80)})")


def _check_panoptic(pan: dict, name: str, images: dict[int, dict],
                    anns_by_image: dict[int, list[dict]], categories: dict[int, dict],
                    problems: list[str]) -> dict[int, dict]:
    """Panoptic records vs the instances; returns the well-formed record of each image."""
    for key in ("info", "licenses"):
        if key not in pan:
            problems.append(f"{name}: missing {key!r}")
    _check_categories(_records(pan, "categories", name, problems), categories, name, problems,
                      things_only=False)
    pan_images = {img.get("id") for img in _records(pan, "images", name, problems)
                  if _is_int(img.get("id"))}
    if pan_images != set(images):
        problems.append(f"{name}: its images are not those of the instances file "
                        f"({len(pan_images)} vs {len(images)})")
    records: dict[int, dict] = {}
    seen: set[int] = set()
    for rec in _records(pan, "annotations", name, problems):
        iid = rec.get("image_id")
        if not _is_int(iid) or iid not in images:
            problems.append(f"{name}: record of unknown image {_short(iid)}")
            continue
        if iid in seen:
            problems.append(f"{name}: image {iid} has two records")
            records.pop(iid, None)
            continue
        seen.add(iid)
        if _segments_ok(name, rec, anns_by_image.get(iid, []), categories, problems):
            records[iid] = rec
    missing = [iid for iid in images if iid not in seen]
    if missing:
        problems.append(f"{name}: {len(missing)} image(s) have no panoptic record, e.g. "
                        f"image {missing[0]}")
    return records


def _segments_ok(name: str, rec: dict, anns: list[dict], categories: dict[int, dict],
                 problems: list[str]) -> bool:
    """The k-th annotation is segment k (category, area); the other segments are stuff."""
    iid = rec["image_id"]
    where = f"{name}: image {iid}"
    segments = rec.get("segments_info")
    if (not isinstance(rec.get("file_name"), str) or not isinstance(segments, list)
            or not all(isinstance(s, dict) and _is_int(s.get("id")) and s["id"] >= 1
                       for s in segments)):
        problems.append(f"{where} record needs file_name and segments_info with integer ids "
                        ">= 1")
        return False
    by_id = {s["id"]: s for s in segments}
    if len(by_id) != len(segments):
        problems.append(f"{where}: segment ids repeated")
    ok = True
    for k, ann in enumerate(anns, start=1):
        seg = by_id.get(k)
        if seg is None or seg.get("category_id") != ann.get("category_id") \
                or seg.get("area") != ann.get("area"):
            problems.append(f"{where}: segment {k} is not annotation {ann['id']} (category "
                            "and area must match)")
            ok = False
    for sid, seg in by_id.items():
        cat = categories.get(seg.get("category_id")) if _is_int(seg.get("category_id")) else None
        if cat is None:
            problems.append(f"{where}: segment {sid} category_id "
                            f"{_short(seg.get('category_id'))} is not a category of {MANIFEST}")
            ok = False
        elif sid > len(anns) and cat.get("isthing", 1):
            problems.append(f"{where}: segment {sid} is a thing but no annotation")
    return ok


# ----------------------------------------------------------------------------- pixels


def _run_jobs(jobs: list[tuple], workers: int, progress: Progress | None) -> list[str]:
    problems: list[str] = []
    total = len(jobs)
    if workers > 1 and total > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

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
    from pycocotools import mask as mask_utils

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
            problems.append(f"{where}: annotation {ann['id']} area {_short(ann.get('area'))} "
                            f"!= mask area {area}")
        if _is_box(ann.get("bbox")) and [round(v) for v in box] != [round(v) for v in ann["bbox"]]:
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
    files = [("file_name", _inside(root / "images", image.get("file_name")))]
    files += [(k, _inside(root, v)) for k, v in image.items() if k.endswith("_file")]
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
    path = _inside(root / "panoptic", pan["file_name"])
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
        return [f"{where}: panoptic PNG ids {_short(sorted(found), 60)} != JSON ids "
                f"{_short(sorted(listed), 60)}"]
    wrong = [sid for sid, area in listed.items() if found[sid] != area]
    if wrong:
        return [f"{where}: panoptic segment {wrong[0]} area {listed[wrong[0]]} != its "
                f"{found[wrong[0]]} PNG pixels"]
    return []
