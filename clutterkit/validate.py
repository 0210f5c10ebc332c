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
from pathlib import Path
from typing import Any

from clutterkit.dataset import (
    MANIFEST,
    SPLITS,
    DatasetError,
    read_json,
    read_manifest,
)
from clutterkit.validate_pixels import Progress, run_pixel_checks
from clutterkit.values import inside_root, is_box, is_int, is_number, short_repr

SHOWN = 5
"""How many problems :func:`validate`'s one-line error lists before counting the rest."""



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
    problems.extend(run_pixel_checks(jobs, workers, progress))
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
        problems.append(f"{where}: annotation {aid} grasps {short_repr(grasps)} is not a list of "
                        "rectangles")
        return
    w, h = image.get("width"), image.get("height")
    size = (w, h) if is_int(w) and is_int(h) else (None, None)
    for k, rect in enumerate(grasps):
        problem = grasp_rect_problem(rect, *size)
        if problem is not None:
            problems.append(f"{where}: annotation {aid} grasps[{k}] {short_repr(rect)}: {problem}")


def _check_manifest(manifest: dict, problems: list[str]) -> None:
    """Category fields and image counts of a manifest that :func:`read_manifest` accepted."""
    for cat in manifest["categories"]:
        if cat.get("isthing") not in (0, 1):
            problems.append(f"{MANIFEST}: category {cat['id']} has no 'isthing' (0 or 1)")
    total = sum(manifest["splits"].get(s, 0) for s in SPLITS)
    if "num_images" in manifest and manifest["num_images"] != total:
        problems.append(f"{MANIFEST}: num_images {short_repr(manifest['num_images'])} != "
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


def _check_categories(cats: list[dict], manifest_cats: dict[int, dict], where: str,
                      problems: list[str], things_only: bool) -> None:
    for cat in cats:
        cid = cat.get("id")
        known = manifest_cats.get(cid) if is_int(cid) else None
        if known is None:
            problems.append(f"{where}: category id {short_repr(cid)} is not a category of {MANIFEST}")
        elif cat.get("name") != known.get("name"):
            problems.append(f"{where}: category {cid} is named {short_repr(cat.get('name'))}, "
                            f"{MANIFEST} says {short_repr(known.get('name'))}")
        elif things_only and not known.get("isthing", 1):
            problems.append(f"{where}: category {cid} is stuff; instances files list things only")
        if "isthing" not in cat:
            problems.append(f"{where}: category {short_repr(cid)} has no 'isthing'")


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
        if not (is_int(h) and is_int(w) and h >= 1 and w >= 1):
            problems.append(f"{name}: image {iid} height/width {short_repr(h)}x{short_repr(w)} are "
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
        if not is_int(ann.get("category_id")) or ann["category_id"] not in things:
            problems.append(f"{name}: annotation {aid} category_id "
                            f"{short_repr(ann.get('category_id'))} is not a thing category of "
                            f"{MANIFEST} ({sorted(things)})")
        if not is_number(ann.get("area")):
            problems.append(f"{name}: annotation {aid} area {short_repr(ann.get('area'))} is not "
                            "a number")
        if not is_box(ann.get("bbox")):
            problems.append(f"{name}: annotation {aid} bbox {short_repr(ann.get('bbox'))} is not "
                            "[x, y, w, h]")
        if ann.get("iscrowd") != 0:
            problems.append(f"{name}: annotation {aid} iscrowd {short_repr(ann.get('iscrowd'))} "
                            "is not 0")
        if not is_int(ann.get("image_id")) or ann["image_id"] not in split_images:
            problems.append(f"{name}: annotation {aid} names image "
                            f"{short_repr(ann.get('image_id'))}, which {split} does not hold")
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
    if not is_int(rid) or rid < 1:
        problems.append(f"{where}: {kind}s[{k}] id {short_repr(rid)} is not an integer >= 1")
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
        path = inside_root(base, relative)
        if path is None:
            problems.append(f"{where}: image {iid} {key} {short_repr(relative)} is not a relative "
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
        wrong = [o for o in occluders if not is_int(o) or o not in ids or o == ann["id"]]
        if wrong:
            problems.append(f"{where}: annotation {ann['id']} occluded_by {short_repr(wrong)}: "
                            f"not other annotations of image {ann['image_id']}")


def _pycocotools_loads(data: dict, path: Path, problems: list[str]) -> None:
    from pycocotools.coco import COCO  # start-up: defers pycocotools

    coco = COCO()
    coco.dataset = data
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            coco.createIndex()
    except Exception as err:  # pycocotools raises assorted errors on odd records
        problems.append(f"{path}: pycocotools cannot load it ({short_repr(err, 80)})")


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
                  if is_int(img.get("id"))}
    if pan_images != set(images):
        problems.append(f"{name}: its images are not those of the instances file "
                        f"({len(pan_images)} vs {len(images)})")
    records: dict[int, dict] = {}
    seen: set[int] = set()
    for rec in _records(pan, "annotations", name, problems):
        iid = rec.get("image_id")
        if not is_int(iid) or iid not in images:
            problems.append(f"{name}: record of unknown image {short_repr(iid)}")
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
            or not all(isinstance(s, dict) and is_int(s.get("id")) and s["id"] >= 1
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
        cat = categories.get(seg.get("category_id")) if is_int(seg.get("category_id")) else None
        if cat is None:
            problems.append(f"{where}: segment {sid} category_id "
                            f"{short_repr(seg.get('category_id'))} is not a category of {MANIFEST}")
            ok = False
        elif sid > len(anns) and cat.get("isthing", 1):
            problems.append(f"{where}: segment {sid} is a thing but no annotation")
    return ok


