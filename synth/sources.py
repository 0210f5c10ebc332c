"""Instances cut out of a user's annotated images: LabelMe folders and COCO files.

A *source* is ``labelme:DIR`` (or ``labelme:FILE.json``) or ``coco:FILE``. Each is read by
its format's own rules into :class:`~clutterkit.synth.cuttings.Cutout` crops (RGB uint8 and
bool mask, cropped to the mask's box, colour outside the mask zeroed) and one provenance
record for ``dataset.json``'s ``sources`` list.

LabelMe (the JSON the ``labelme`` tool writes, one file per image):

- shapes with the same ``label`` and the same non-null ``group_id`` are one instance (the
  union of their masks); ``group_id: null`` makes a shape its own instance;
- ``shape_type`` ``polygon`` (the default when missing; ≥ 3 points), ``rectangle`` (2 corner
  points, any order), ``circle`` (centre and a point on the rim) and ``mask`` (a base64 PNG
  in ``mask``, placed with its top-left at the first of the shape's 2 points, whose integer
  parts give the box ``[x1, y1]..[x2, y2]`` inclusive, as labelme's ``shapes_to_label``
  does) are rasterised as labelme does (PIL, outline included);
- ``line``, ``linestrip``, ``point`` and ``points`` have no area: skipped, and counted;
- shapes labelled ``__ignore__`` (labelme's convention) are not instances (counted);
- the image is ``imageData`` (base64 of the image file) when present, else ``imagePath``
  resolved relative to the JSON file's folder (``\\`` separators, as labelme writes them on
  Windows, are read as ``/``).

COCO: ``segmentation`` as polygons (one or more parts, unioned), uncompressed RLE (``counts``
a list) or compressed RLE (``counts`` a string); ``iscrowd: 1`` annotations are skipped
and counted; images are found beside the JSON file or in its ``images/`` folder.

Every source also counts what it skipped by reason: ``iscrowd``, ``no segmentation`` (an
empty COCO ``segmentation``), ``__ignore__``,
``shape type <t>``, ``label not selected`` (instances whose label is not taken, see
:func:`choose_labels`) and ``fewer than 20 pixels``. Errors name the file and the field.
"""

from __future__ import annotations

import base64
import binascii
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, ImageDraw
from pycocotools import mask as mask_utils

from clutterkit.dataset import read_json
from clutterkit.errors import UserError
from clutterkit.masks import decode_rle, rle_problem
from clutterkit.synth.backgrounds import read_rgb
from clutterkit.synth.cuttings import Cutout
from clutterkit.values import is_number

SOURCE_FORMATS = ("coco", "labelme")
IGNORE_LABEL = "__ignore__"
MIN_PIXELS = 20
"""Instances with fewer mask pixels than this are skipped (too small to paste)."""
AREA_SHAPES = ("polygon", "rectangle", "circle", "mask")
LINE_SHAPES = ("line", "linestrip", "point", "points")


@dataclass
class _Pending:
    """An instance found in a source, not yet rasterised: its label, the key of its image
    and a function giving its full-image bool (H, W) mask from the image's (H, W)."""

    label: str
    image_key: object
    mask: Callable[[tuple[int, int]], np.ndarray]


@dataclass
class SourceRead:
    """What one source gave: the cutouts and its provenance record.

    ``record``: ``format``, ``path``, ``use`` (``instances`` or ``distractors``),
    ``images`` (images that gave at least one instance), ``instances`` (cutouts read),
    ``labels`` (``{label: instances}``), ``skipped`` (``{reason: count}``) and, for COCO
    files that list them, ``licenses`` (the names of the licences of the images used).
    """

    cutouts: list[Cutout]
    record: dict
    labels_present: list[str] = field(default_factory=list)


def parse_spec(spec: str) -> tuple[str, Path]:
    """``"coco:FILE"`` / ``"labelme:DIR"`` → ``(format, path)``; :class:`UserError` when the
    format is unknown or the path does not exist."""
    kind, _, path_text = str(spec).partition(":")
    if kind not in SOURCE_FORMATS or not path_text:
        raise UserError(f"source {spec!r}: expected coco:FILE or labelme:DIR")
    path = Path(path_text)
    if not path.exists():
        raise UserError(f"source {spec!r}: {path} does not exist")
    return kind, path


SEED_CLASS_NAMES = ("Target Cutting", "Occluded Cutting", "Singularized Cutting", "Remains")
"""The plant seed's instance class names (002, 3.1)."""


def choose_labels(present: Sequence[str], categories: Sequence[str] | None,
                  complete_seed_classes: Sequence[str] = ()) -> set[str]:
    """The labels a source's instances are taken from.

    ``categories`` given: exactly those. None: every label ``present`` except
    ``__ignore__`` — but when ``complete_seed_classes`` is given and a present label is one of
    the seed's class names (:data:`SEED_CLASS_NAMES`), only ``complete_seed_classes`` (the
    seed cuts out complete instances only, 3.2; an Occluded Cutting is not one).
    """
    if categories is not None:
        return set(categories)
    labels = set(present) - {IGNORE_LABEL}
    if complete_seed_classes and labels & set(SEED_CLASS_NAMES):
        return labels & set(complete_seed_classes)
    return labels


def read_source(spec: str, categories: Sequence[str] | None, *, use: str = "instances",
                complete_seed_classes: Sequence[str] = ()) -> SourceRead:
    """Read one source (module doc); instances are taken from the labels
    :func:`choose_labels` picks. A source that gives no instance is an error that lists the
    labels it holds and says how to pick them."""
    kind, path = parse_spec(spec)
    skipped: dict[str, int] = {}
    licenses: dict[int, str] = {}
    if kind == "coco":
        pending, images, licenses = _coco_pending(path, skipped)
    else:
        pending, images = _labelme_pending(path, skipped)
    present = sorted({p.label for p in pending})
    wanted = choose_labels(present, categories, complete_seed_classes)
    cutouts: list[Cutout] = []
    labels: dict[str, int] = {}
    used_images: set = set()
    loaded_key, loaded = None, None
    for item in pending:
        if item.label not in wanted:
            _count(skipped, "label not selected")
            continue
        if item.image_key != loaded_key:
            loaded_key, loaded = item.image_key, images[item.image_key]()
        cut = _crop_cutout(loaded, item.mask(loaded.shape[:2]))
        if cut is None:
            _count(skipped, f"fewer than {MIN_PIXELS} pixels")
            continue
        cut.label = item.label
        cutouts.append(cut)
        labels[item.label] = labels.get(item.label, 0) + 1
        used_images.add(item.image_key)
    if not cutouts:
        found = ", ".join(repr(s) for s in present) or "none"
        asked = (f"no instances of {sorted(categories)}" if categories is not None
                 else "no complete instances")
        raise UserError(f"source {spec!r}: {asked} (labels found: {found}); set "
                        "source_categories=[...] to the labels to cut out (source_labels=keep "
                        "makes them the dataset's categories)")
    record = {"format": kind, "path": str(path), "use": use, "images": len(used_images),
              "instances": len(cutouts), "labels": dict(sorted(labels.items())),
              "skipped": dict(sorted(skipped.items()))}
    used_licenses = sorted({licenses[k] for k in used_images if k in licenses})
    if used_licenses:
        record["licenses"] = used_licenses
    return SourceRead(cutouts, record, present)


def _count(counts: dict[str, int], reason: str, n: int = 1) -> None:
    counts[reason] = counts.get(reason, 0) + n


def _need(obj: dict, key: str, where: str):
    if not isinstance(obj, dict) or key not in obj:
        raise UserError(f"{where}: missing field {key!r}")
    return obj[key]


def _crop_cutout(image: np.ndarray, mask: np.ndarray) -> Cutout | None:
    """The cutout of ``mask`` (bool (H, W)) in ``image`` (RGB uint8 (H, W, 3)), or None when
    the mask has fewer than :data:`MIN_PIXELS` pixels."""
    ys, xs = np.nonzero(mask)
    if ys.size < MIN_PIXELS:
        return None
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    crop_mask = mask[y0:y1, x0:x1].copy()
    rgb = image[y0:y1, x0:x1].copy()
    rgb[~crop_mask] = 0
    return Cutout(rgb=rgb, mask=crop_mask)


def _decode_image_bytes(data: bytes, where: str) -> np.ndarray:
    """Encoded image bytes (PNG, JPEG …) → RGB uint8 (H, W, 3)."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{where}: not a readable image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _b64(text: object, where: str) -> bytes:
    if not isinstance(text, str):
        raise UserError(f"{where}: expected a base64 string")
    try:
        return base64.b64decode(text, validate=False)
    except (binascii.Error, ValueError):
        raise UserError(f"{where}: not valid base64") from None


# ----------------------------------------------------------------------------- COCO


def _coco_pending(path: Path, skipped: dict[str, int]):
    """The instances of a COCO file (annotation order), loaders of its images, and each
    image's licence name where the file gives one."""
    if not path.is_file():
        raise UserError(f"coco source {path}: not a file")
    data = read_json(path)
    where = str(path)
    cats = {c.get("id"): c.get("name") for c in _need(data, "categories", where)}
    images = {img.get("id"): img for img in _need(data, "images", where)}
    license_names = {lic.get("id"): str(lic.get("name", lic.get("id")))
                     for lic in data.get("licenses") or [] if isinstance(lic, dict)}
    pending: list[_Pending] = []
    for k, ann in enumerate(_need(data, "annotations", where)):
        here = f"{where}: annotations[{k}]"
        if not isinstance(ann, dict):
            raise UserError(f"{here}: not an object")
        if ann.get("iscrowd", 0):
            _count(skipped, "iscrowd")
            continue
        cid = _need(ann, "category_id", here)
        if cid not in cats:
            raise UserError(f"{here}: category_id {cid} is not in 'categories'")
        image_id = _need(ann, "image_id", here)
        if image_id not in images:
            raise UserError(f"{here}: image_id {image_id} is not in 'images'")
        seg = _need(ann, "segmentation", here)
        if seg == [] or seg == {}:  # some exporters write box-only annotations this way
            _count(skipped, "no segmentation")
            continue
        pending.append(_Pending(str(cats[cid]), image_id,
                                lambda shape, seg=seg, here=here: _coco_mask(seg, shape, here)))
    position = {image_id: k for k, image_id in enumerate(images)}
    pending.sort(key=lambda p: position[p.image_key])  # stable: one image at a time

    def loader(image_id):
        img = images[image_id]
        here = f"{where}: images[id={image_id}]"
        name = _need(img, "file_name", here)
        candidates = [path.parent / name, path.parent / "images" / name]
        found = next((c for c in candidates if c.is_file()), candidates[0])

        def load() -> np.ndarray:
            image = read_rgb(found, here)
            expected = (img.get("height"), img.get("width"))
            if None not in expected and image.shape[:2] != expected:
                raise UserError(f"{here}: file {found} is {image.shape[0]}x{image.shape[1]}, "
                                f"the record says {expected[0]}x{expected[1]}")
            return image
        return load

    licenses = {i: license_names[img["license"]] for i, img in images.items()
                if img.get("license") in license_names}
    return pending, {i: loader(i) for i in images}, licenses


def _coco_mask(seg, shape: tuple[int, int], where: str) -> np.ndarray:
    """A COCO ``segmentation`` (polygons, uncompressed or compressed RLE) as bool (H, W)."""
    height, width = shape
    if isinstance(seg, list):
        rles = mask_utils.frPyObjects(_polygons(seg, where), height, width)
        return mask_utils.decode(mask_utils.merge(rles)).astype(bool)
    if isinstance(seg, dict) and "counts" in seg and "size" in seg:
        if list(seg["size"]) != [height, width]:
            raise UserError(f"{where}: RLE size {list(seg['size'])} differs from its image "
                            f"{height}x{width}")
        if not isinstance(seg["counts"], list):
            problem = rle_problem(seg, shape)
            if problem:
                raise UserError(f"{where}: field 'segmentation': {problem}")
        elif sum(seg["counts"]) != height * width:
            raise UserError(f"{where}: field 'segmentation': uncompressed counts cover "
                            f"{sum(seg['counts'])} pixels, not {height}x{width}")
        return decode_rle(seg)
    raise UserError(f"{where}: field 'segmentation' is neither polygons nor RLE")


def _polygons(seg: list, where: str) -> list[list[float]]:
    """COCO polygons ``[[x1, y1, x2, y2, …], …]`` as floats; :class:`UserError` naming the
    polygon and coordinate unless each is a list of an even number (>= 6) of finite numbers
    (a string such as ``"12"`` is not one: COCO writes numbers)."""
    polygons = []
    for k, polygon in enumerate(seg):
        if not isinstance(polygon, list) or len(polygon) < 6 or len(polygon) % 2:
            raise UserError(f"{where}: field 'segmentation' polygons need an even number "
                            "(>= 6) of coordinates each")
        for j, value in enumerate(polygon):
            if not is_number(value):
                raise UserError(f"{where}: field 'segmentation' polygon {k} coordinate {j} is "
                                f"{str(value)[:30]!r}, not a finite number (polygons are "
                                "[x1, y1, x2, y2, ...] in pixels)")
        polygons.append([float(v) for v in polygon])
    return polygons


# ----------------------------------------------------------------------------- LabelMe


def _labelme_pending(path: Path, skipped: dict[str, int]):
    """The instances of a LabelMe folder (files sorted by name; per file, instances in the
    order of their first shape) and loaders of its images."""
    files = [path] if path.is_file() else sorted(  # hidden ones: .clutterkit.json, macOS ._*
        p for p in path.glob("*.json") if not p.name.startswith("."))
    if not files:
        raise UserError(f"labelme source {path}: no .json files")
    pending: list[_Pending] = []
    loaders: dict[Path, Callable[[], np.ndarray]] = {}
    for file in files:
        data = read_json(file)
        where = str(file)
        groups: dict[tuple, list[tuple[str, dict, str]]] = {}
        for k, shape in enumerate(_need(data, "shapes", where)):
            here = f"{where}: shapes[{k}]"
            label = str(_need(shape, "label", here))
            kind = shape.get("shape_type") or "polygon"
            if label == IGNORE_LABEL:
                _count(skipped, IGNORE_LABEL)
                continue
            if kind in LINE_SHAPES:
                _count(skipped, f"shape type {kind}")
                continue
            if kind not in AREA_SHAPES:
                raise UserError(f"{here}: shape_type {kind!r} is not one of "
                                f"{', '.join(AREA_SHAPES + LINE_SHAPES)}")
            group = shape.get("group_id")
            key = (label, group) if group is not None else (label, "shape", k)
            groups.setdefault(key, []).append((kind, shape, here))
        if not groups:
            continue
        loaders[file] = _labelme_loader(file, data)
        for (label, *_), members in groups.items():
            pending.append(_Pending(label, file, lambda shape, m=members: _union(m, shape)))
    return pending, loaders


def _labelme_loader(file: Path, data: dict) -> Callable[[], np.ndarray]:
    where = str(file)

    def load() -> np.ndarray:
        if data.get("imageData"):
            image = _decode_image_bytes(_b64(data["imageData"], f"{where}: imageData"),
                                        f"{where}: imageData")
        else:
            image_path = file.parent / str(_need(data, "imagePath", where))
            if not image_path.is_file() and "\\" in str(image_path):  # written on Windows
                image_path = file.parent / str(data["imagePath"]).replace("\\", "/")
            image = read_rgb(image_path, f"{where}: imagePath")
        expected = (data.get("imageHeight"), data.get("imageWidth"))
        if None not in expected and image.shape[:2] != tuple(expected):
            raise UserError(f"{where}: the image is {image.shape[0]}x{image.shape[1]}, "
                            f"imageHeight/imageWidth say {expected[0]}x{expected[1]}")
        return image
    return load


def _union(members: list[tuple[str, dict, str]], shape: tuple[int, int]) -> np.ndarray:
    out = np.zeros(shape, bool)
    for kind, record, here in members:
        out |= labelme_shape_mask(kind, record, shape, here)
    return out


def labelme_shape_mask(kind: str, shape: dict, image_shape: tuple[int, int],
                       where: str) -> np.ndarray:
    """One LabelMe shape's mask, bool (H, W), rasterised as labelme does.

    ``points`` are image ``[x, y]`` pixels (x right, y down; pixel centres at integers).
    polygon: filled, outline included; rectangle: the box of its 2 corners; circle: the
    disc through the rim point around the centre; mask: the base64 PNG ``mask`` pasted at
    ``int(points[0])``, its size ``int(points[1]) - int(points[0]) + 1``; the part outside
    the image is dropped.
    """
    points = np.asarray(_need(shape, "points", where), dtype=object)
    try:
        pts = np.asarray(points.tolist(), float)
    except (TypeError, ValueError):
        raise UserError(f"{where}: field 'points' must be a list of [x, y] pairs") from None
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.isfinite(pts).all():
        raise UserError(f"{where}: field 'points' must be a list of [x, y] pairs")
    need = 3 if kind == "polygon" else 2
    if len(pts) < need or (kind != "polygon" and len(pts) != 2):
        raise UserError(f"{where}: a {kind} needs {'at least 3' if need == 3 else 'exactly 2'} "
                        f"points, got {len(pts)}")
    height, width = image_shape
    if kind == "mask":
        return _labelme_mask(shape, pts, image_shape, where)
    canvas = Image.new("L", (width, height), 0)
    draw = ImageDraw.Draw(canvas)
    if kind == "polygon":
        draw.polygon([tuple(p) for p in pts.tolist()], outline=1, fill=1)
    elif kind == "rectangle":
        (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
        draw.rectangle([x0, y0, x1, y1], outline=1, fill=1)
    else:  # circle
        (cx, cy), (px, py) = pts
        r = float(np.hypot(cx - px, cy - py))
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], outline=1, fill=1)
    return np.asarray(canvas, dtype=bool)


def _labelme_mask(shape: dict, pts: np.ndarray, image_shape: tuple[int, int],
                  where: str) -> np.ndarray:
    raw = _b64(_need(shape, "mask", where), f"{where}: field 'mask'")
    small = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if small is None:
        raise UserError(f"{where}: field 'mask' is not a PNG image")
    if small.ndim == 3:
        small = small[..., 0]
    (x1, y1), (x2, y2) = pts.astype(int)
    if small.shape != (y2 - y1 + 1, x2 - x1 + 1):
        raise UserError(f"{where}: field 'mask' is {small.shape[0]}x{small.shape[1]} but its "
                        f"points span {y2 - y1 + 1}x{x2 - x1 + 1}")
    out = np.zeros(image_shape, bool)
    height, width = image_shape
    top, left = max(y1, 0), max(x1, 0)
    bottom, right = min(y2 + 1, height), min(x2 + 1, width)
    if bottom > top and right > left:
        out[top:bottom, left:right] = small[top - y1:bottom - y1, left - x1:right - x1] > 0
    return out


def read_sources(specs: Sequence[str], categories: Sequence[str] | None, *,
                 use: str = "instances", complete_seed_classes: Sequence[str] = (),
                 first_index: int = 0) -> tuple[list[Cutout], list[dict]]:
    """Read every source in ``specs``: all cutouts (each with ``source`` = its source's index
    from ``first_index`` on) and the provenance records, in order."""
    cutouts, records = [], []
    for k, spec in enumerate(specs):
        read = read_source(spec, categories, use=use, complete_seed_classes=complete_seed_classes)
        for cut in read.cutouts:
            cut.source = first_index + k
        cutouts += read.cutouts
        records.append(read.record)
    return cutouts, records
