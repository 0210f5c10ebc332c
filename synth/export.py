"""A clutterkit dataset in other tools' layouts: ultralytics YOLO segmentation and LabelMe.

Each export is check → claim → write (DESIGN.md): :func:`read_plan` reads the dataset and
tests every input (manifest, split, records, RLE strings, category ids, the chosen input's
files) before anything is written; :func:`clutterkit.outdir.claim_dir` claims the out folder
(``--overwrite`` replaces only an export of the same kind; a failed fresh one is discarded);
:func:`write_yolo` / :func:`write_labelme` write it. :func:`export_yolo` and
:func:`export_labelme` run the three and return :class:`ExportCounts` (``line``: the summary).

Polygons (:func:`trace_mask`). A visible mask (bool (H, W), from its compressed RLE through
pycocotools) is traced with OpenCV (``RETR_EXTERNAL``, ``CHAIN_APPROX_SIMPLE``) on its box
crop: vertices are boundary-pixel indices ``(x, y)`` (x right, y down). **Holes are not
kept**: only outer contours are traced, so a polygon covers its mask's holes (a ring exports
as a disc); the summary counts such instances, and their hole pixels lower the IoU. For YOLO
the parts of a mask become one polygon, joined as ultralytics' ``merge_multi_segment`` joins
segments: through the closest pair of points, by a zero-width bridge travelled there and
back (:func:`join_parts`). For LabelMe each part is a polygon shape of its own, the parts of
one instance sharing its ``group_id``. A part of 1–2 pixels traces to 1–2 points and is
repeated to 3 (YOLO would read a row of 2 points as a box; LabelMe needs 3).

YOLO (``Y``): ``images/{split}/NAME`` (symlinks with absolute targets, or copies),
``labels/{split}/STEM.txt`` (per instance: 0-based class index, then ``x y`` pairs
``(px + 0.5) / W``, ``(py + 0.5) / H`` for pixel index ``(px, py)``: the pixel centre where
pixel x covers [x, x + 1); ultralytics scales by W, H and truncates to int32 before
``cv2.fillPoly``, which gives ``(px, py)`` back exactly), ``data.yaml`` (``path``, split
folders, ``names``). Classes are the thing categories (``isthing`` 1) in the dataset's
order; stuff (``background``) is no instance. The summary's IoU rasterises each written line
as ultralytics does (:func:`yolo_line_mask`) against its RLE mask. ``input_kind``: ``rgb``
(``images/``), ``fused`` (``fused/``, 8-bit RGB) or ``depth``: YOLO reads 8-bit images, so
the uint16 mm depth is written as 8-bit grey (:func:`depth_to_uint8`, per image min–max of
the valid readings to 1..255, 0 = no reading: the per-image scaling clutterkit's own
``--input depth`` models see), never linked.

LabelMe (``L``): ``STEM.json`` beside a copy (or symlink) of its image, flat as the labelme
tool keeps a folder, so ``labelme L`` opens it and ``synth plants --source labelme:L`` reads
it back: ``imagePath`` the image's name, ``imageData`` null, points ``[x, y]`` pixel indices
(labelme's PIL rasteriser, which :mod:`clutterkit.synth.sources` copies), ``group_id`` the
annotation id. Crowd annotations and empty masks are skipped and counted; an image without
instances gets an empty label file (YOLO: a background image) or a JSON without shapes.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from clutterkit.dataset import (
    ANNOTATION_FIELDS,
    IMAGE_FIELDS,
    SPLITS,
    Dataset,
    coco_records,
    read_png,
)
from clutterkit.errors import UserError
from clutterkit.masks import decode_rle, rle_problems
from clutterkit.outdir import (
    atomic_write,
    atomic_write_json,
    atomic_write_text,
    check_dir,
    claim_dir,
    copy_file,
    inside_output,
    write_error,
)
from clutterkit.progress import ProgressBar

YOLO_KIND = "yolo-export"
"""The out-folder marker kind of ``clutterkit export yolo``."""
YOLO_OUTPUTS = ("images", "labels", "data.yaml")
"""The top-level names ``export yolo`` writes (and ``--overwrite`` may delete)."""
LABELME_KIND = "labelme-export"
"""The out-folder marker kind of ``clutterkit export labelme``."""
LABELME_VERSION = "5.5.0"
"""The labelme file-format version written (labelme 5.x's JSON)."""
EXPORT_INPUTS = ("rgb", "fused", "depth")
"""The images an export can carry: ``images/``, ``fused/`` or ``depth/`` (8-bit, see the
module doc)."""


# ----------------------------------------------------------------------------- polygons


def _closest_pair(a: np.ndarray, b: np.ndarray) -> tuple[int, int, int]:
    """``(squared distance, index in a, index in b)`` of the closest points of int (N, 2)
    ``a`` and (M, 2) ``b``; blocks of ``a`` keep the distance table under ~2M entries."""
    best = (np.iinfo(np.int64).max, 0, 0)
    step = max(1, 2_000_000 // len(b))
    for start in range(0, len(a), step):
        block = a[start:start + step, None, :] - b[None, :, :]
        dist = np.einsum("ijk,ijk->ij", block, block)
        k = int(dist.argmin())
        i, j = divmod(k, len(b))
        if int(dist[i, j]) < best[0]:
            best = (int(dist[i, j]), start + i, j)
    return best


def join_parts(parts: Sequence[np.ndarray]) -> np.ndarray:
    """One polygon through every part: int (N, 2) ``(x, y)`` from int (N_k, 2) ``parts``.

    Ultralytics' rule (``merge_multi_segment``): parts are connected through their closest
    pair of points by a zero-width bridge travelled there and back, so the joined outline
    rasterises (even-odd or nonzero) to the parts plus the bridge's line of pixels. Here
    the bridges form a minimum spanning tree of the parts by closest-point distance
    (ultralytics chains the parts in list order), rooted at ``parts[0]``; a part is walked
    from its entry vertex round to it again, detouring into each child part where that
    child's bridge lands. The bridge endpoints appear twice (going and coming back).
    """
    parts = [np.asarray(p, np.int64).reshape(-1, 2) for p in parts]
    n = len(parts)
    if n == 1:
        return parts[0].copy()
    pair = {(i, j): _closest_pair(parts[i], parts[j]) for i in range(n) for j in range(i + 1, n)}
    # Prim's tree from part 0: children[(part, vertex)] = [(child, child's entry vertex)]
    children: dict[tuple[int, int], list[tuple[int, int]]] = {}
    best = {j: (pair[(0, j)][0], 0) for j in range(1, n)}
    while best:
        child = min(best, key=lambda j: (best[j][0], j))
        parent = best.pop(child)[1]
        _, i_a, i_b = pair[(min(parent, child), max(parent, child))]
        at, entry = (i_a, i_b) if parent < child else (i_b, i_a)
        children.setdefault((parent, at), []).append((child, entry))
        for j in best:
            d_j = pair[(min(child, j), max(child, j))][0]
            if d_j < best[j][0]:
                best[j] = (d_j, child)
    out: list[np.ndarray] = []
    stack = [_walk(parts, children, 0, 0)]  # iterative: a chain of parts may be deep
    while stack:
        step = next(stack[-1], None)
        if step is None:
            stack.pop()
        elif isinstance(step, tuple):
            stack.append(_walk(parts, children, *step))
        else:
            out.append(step)
    return np.stack(out)


def _walk(parts: Sequence[np.ndarray], children: dict[tuple[int, int], list[tuple[int, int]]],
          part: int, entry: int) -> Iterator[np.ndarray | tuple[int, int]]:
    """The steps of walking ``part`` from vertex ``entry`` round to it again: its vertices
    (int (2,) arrays) and, where a child's bridge lands, ``(child, child's entry)`` to walk
    before this vertex comes again. A child part (``part`` > 0) ends back at its entry."""
    ring = parts[part]
    for step in range(len(ring)):
        vertex = (entry + step) % len(ring)
        yield ring[vertex]
        for child in children.get((part, vertex), []):
            yield child
            yield ring[vertex]
    if part != 0:
        yield ring[entry]


@dataclass
class Traced:
    """One mask traced: ``parts`` int (N_k, 2) ``(x, y)`` outer contours in image pixels,
    largest first, each of ≥ 3 points; ``holes``: whether the mask has holes (not kept)."""

    parts: list[np.ndarray]
    holes: bool


def trace_mask(mask: np.ndarray) -> Traced | None:
    """The outer contours of ``mask`` (bool or 0/1 (H, W)), or None for an empty mask.

    Traced on the mask's bounding-box crop (with a 1-pixel margin) and shifted back to image
    pixels. Vertices are boundary-pixel indices (module doc); a part of 1–2 points is
    repeated to 3. Parts come largest first (contour area, then the more points).
    """
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return None
    y0, x0 = int(ys.min()), int(xs.min())
    crop = np.zeros((int(ys.max()) - y0 + 3, int(xs.max()) - x0 + 3), np.uint8)
    crop[ys - y0 + 1, xs - x0 + 1] = 1
    contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    _, hierarchy = cv2.findContours(crop, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    holes = hierarchy is not None and bool((hierarchy[0, :, 3] >= 0).any())
    offset = np.array([x0 - 1, y0 - 1], np.int64)
    parts = []
    for contour in contours:
        points = contour.reshape(-1, 2).astype(np.int64) + offset
        if len(points) < 3:
            points = points[np.arange(3) % len(points)]
        parts.append(points)
    parts.sort(key=lambda p: (-abs(cv2.contourArea(p.astype(np.int32))), -len(p)))
    return Traced(parts, holes)


def polygons_mask(polygons: Sequence[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """bool (H, W) = ``shape``: ``polygons`` (int (N, 2) ``(x, y)`` pixel indices) filled
    with ``cv2.fillPoly`` (outline included), as ultralytics and the IoU check draw them."""
    canvas = np.zeros(shape, np.uint8)
    cv2.fillPoly(canvas, [np.asarray(p, np.int32).reshape(-1, 1, 2) for p in polygons], 1)
    return canvas.astype(bool)


def yolo_line(class_index: int, polygon: np.ndarray, width: int, height: int) -> str:
    """One YOLO segmentation label line: ``class x1 y1 x2 y2 …`` with ``x = (px + 0.5) / W``
    and ``y = (py + 0.5) / H`` (6 decimals) for the int (N, 2) pixel-index ``polygon``."""
    norm = (np.asarray(polygon, np.float64) + 0.5) / np.array([width, height], np.float64)
    return " ".join([str(int(class_index)), *(f"{v:.6f}" for v in norm.ravel())])


def yolo_line_mask(line: str, width: int, height: int) -> np.ndarray:
    """bool (H, W) of one YOLO label line, rasterised as ultralytics does (``polygon2mask``:
    points scaled by W, H as float32, truncated to int32, then ``cv2.fillPoly``)."""
    values = np.array(line.split()[1:], np.float32).reshape(-1, 2)
    pixels = (values * np.array([width, height], np.float32)).astype(np.int32)
    return polygons_mask([pixels], (height, width))


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of one shape (1.0 when both are empty)."""
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def depth_to_uint8(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 depth (H, W) in mm → uint8 (H, W): per image, valid readings (> 0) map
    linearly from their [min, max] to 1..255 (near dark); 0 (no reading) stays 0. An image
    whose valid readings are all one depth gets 1 there."""
    depth = np.asarray(depth_mm).astype(np.float64)
    valid = depth > 0
    out = np.zeros(depth.shape, np.uint8)
    if valid.any():
        lo, hi = float(depth[valid].min()), float(depth[valid].max())
        scaled = 1.0 + 254.0 * (depth[valid] - lo) / max(hi - lo, 1.0)
        out[valid] = np.clip(np.rint(scaled), 1, 255).astype(np.uint8)
    return out


# ----------------------------------------------------------------------------- check


@dataclass
class ExportPlan:
    """What an export will write, read and checked before anything is written.

    ``splits``: split → ``[(image record, its annotations)]``, images and annotations in id
    order; ``classes``: thing category id → 0-based class index (the dataset's category
    order); ``names``: the class names by index; ``input_kind``: one of
    :data:`EXPORT_INPUTS`.
    """

    dataset: Path
    out: Path
    generator: str
    splits: dict[str, list[tuple[dict, list[dict]]]]
    classes: dict[int, int]
    names: list[str]
    input_kind: str = "rgb"

    @property
    def num_images(self) -> int:
        """Images over all exported splits."""
        return sum(len(items) for items in self.splits.values())


def _source_file(dataset: Path, image: dict, input_kind: str) -> Path:
    """The file of ``image`` an export carries (``images/``, ``fused/`` or ``depth/``)."""
    if input_kind == "rgb":
        return dataset / "images" / str(image["file_name"])
    return dataset / str(image[f"{input_kind}_file"])


def _check_images(ds: Dataset, split: str, images: list[dict], input_kind: str) -> None:
    """Sizes and the chosen input's files of one split's images."""
    where = ds.instances_path(split)
    for image in images:
        if not all(isinstance(image[k], int) and image[k] >= 1 for k in ("height", "width")):
            raise UserError(f"{where}: image {image['id']} height/width are not integers >= 1")
        if input_kind != "rgb" and f"{input_kind}_file" not in image:
            raise UserError(f"--input {input_kind}: dataset {ds.root} (generator "
                            f"{ds.manifest['generator']!r}) has no {input_kind}/ images (image "
                            f"{image['id']} of {split} has no '{input_kind}_file'); use --input "
                            "rgb")
        source = _source_file(ds.root, image, input_kind)
        if not source.is_file():
            raise UserError(f"{where}: image {image['id']}: {source} is missing")


def _check_annotations(ds: Dataset, split: str, images: list[dict], anns: list[dict],
                       classes: dict[int, int]) -> dict[int, list[dict]]:
    """The annotations of one split by image id, each checked: known image, thing category,
    and (unless crowd) a compressed RLE of its image's size."""
    where = ds.instances_path(split)
    sizes = {img["id"]: (img["height"], img["width"]) for img in images}
    by_image: dict[int, list[dict]] = {img["id"]: [] for img in images}
    for ann in sorted(anns, key=lambda a: a["id"]):
        if ann["image_id"] not in sizes:
            raise UserError(f"{where}: annotation {ann['id']} names image {ann['image_id']}, "
                            "which is not in 'images'")
        if ann.get("iscrowd", 0):
            by_image[ann["image_id"]].append(ann)
            continue
        if not isinstance(ann["category_id"], int) or ann["category_id"] not in classes:
            raise UserError(f"{where}: annotation {ann['id']} category_id "
                            f"{str(ann['category_id'])[:30]!r} is not a thing category of "
                            f"{ds.root / 'dataset.json'}")
        by_image[ann["image_id"]].append(ann)
    for image_id, group in by_image.items():
        solid = [a for a in group if not a.get("iscrowd", 0)]
        problems = rle_problems([a["segmentation"] for a in solid], sizes[image_id])
        bad = next((k for k, p in enumerate(problems) if p), None)
        if bad is not None:
            raise UserError(f"{where}: annotation {solid[bad]['id']} field 'segmentation' "
                            f"{problems[bad]}")
    return by_image


def read_plan(dataset: Path | str, out: Path | str, *, splits: Sequence[str] | None = None,
              input_kind: str = "rgb") -> ExportPlan:
    """Read and check what an export of ``dataset`` needs (nothing is written).

    ``splits``: the splits to export (None: every split holding images). Raises
    :class:`UserError` (one line naming the file and field) for a folder that is not a
    clutterkit dataset, a split it lacks, a dataset without ``input_kind``'s images, an
    ``out`` inside another clutterkit output, and malformed records or masks.
    """
    dataset, out = Path(dataset), Path(out)
    if input_kind not in EXPORT_INPUTS:
        raise UserError(f"--input {input_kind!r}: expected one of {', '.join(EXPORT_INPUTS)}")
    ds = Dataset(dataset)  # "not a clutterkit dataset (no dataset.json)" when it is not
    counts = ds.manifest["splits"]
    chosen = ds.splits() if splits is None else list(splits)
    for split in chosen:
        if split not in SPLITS:
            raise UserError(f"--split {split!r}: expected one of {', '.join(SPLITS)}")
        if not counts.get(split):
            have = ", ".join(f"{s} {n}" for s, n in counts.items() if n) or "none"
            raise UserError(f"--split {split}: dataset {dataset} has no {split} images (it "
                            f"has: {have})")
    if not chosen:
        raise UserError(f"{dataset}: the dataset holds no images")
    owner = inside_output(out.parent)
    if owner is not None:
        raise UserError(f"--out {out}: inside the clutterkit {owner[1]} folder {owner[0]}; "
                        "write it elsewhere")
    things = [c for c in ds.categories if c.get("isthing", 1)]
    classes = {c["id"]: k for k, c in enumerate(things)}
    plan = ExportPlan(dataset, out, str(ds.manifest["generator"]), {}, classes,
                      [c["name"] for c in things], input_kind)
    for split in chosen:
        path, data = ds.instances_path(split), ds.load(split)
        images = sorted(coco_records(data, "images", path, "image", IMAGE_FIELDS),
                        key=lambda img: img["id"])
        anns = coco_records(data, "annotations", path, "annotation", ANNOTATION_FIELDS)
        _check_images(ds, split, images, input_kind)
        by_image = _check_annotations(ds, split, images, anns, classes)
        plan.splits[split] = [(img, by_image[img["id"]]) for img in images]
    seen: set[str] = set()
    for items in plan.splits.values():  # labels and LabelMe files are named by the stem
        for img, _ in items:
            stem = Path(str(img["file_name"])).stem
            if stem in seen:
                raise UserError(f"{dataset}: two images have the file stem {stem!r}; an "
                                "export names its files by the stem")
            seen.add(stem)
    return plan


# ----------------------------------------------------------------------------- write


@dataclass
class ExportCounts:
    """What an export wrote: ``images`` per split, ``instances`` (polygons written, one per
    instance), of them ``multipart`` (masks of several parts) and ``holes`` (masks whose
    holes the polygon covers); skipped ``crowd`` and ``empty`` annotations; ``ious``
    polygon-vs-mask IoU per written instance; ``line``: the command's summary."""

    images: dict[str, int] = field(default_factory=dict)
    instances: int = 0
    multipart: int = 0
    holes: int = 0
    crowd: int = 0
    empty: int = 0
    ious: list[float] = field(default_factory=list)
    line: str = ""

    def add(self, traced: Traced, iou: float) -> None:
        """Count one written instance."""
        self.instances += 1
        self.multipart += len(traced.parts) > 1
        self.holes += traced.holes
        self.ious.append(iou)

    def iou_text(self) -> str:
        """``polygon vs mask IoU median M, worst 1 % W`` (W: the 1st percentile)."""
        if not self.ious:
            return "polygon vs mask IoU: no instances"
        ious = np.asarray(self.ious)
        return (f"polygon vs mask IoU median {np.median(ious):.3f}, worst 1 % "
                f"{np.percentile(ious, 1):.3f} (min {ious.min():.3f})")

    def split_text(self) -> str:
        """``N images (train/val/test a/b/c)``."""
        per = "/".join(str(self.images.get(s, 0)) for s in SPLITS)
        return f"{sum(self.images.values())} images (train/val/test {per})"


def _instances(anns: list[dict], counts: ExportCounts
               ) -> Iterator[tuple[dict, np.ndarray, Traced]]:
    """``(annotation, visible mask bool (H, W), its trace)`` of each exportable annotation of
    ``anns``; crowd annotations and empty masks are skipped and counted in ``counts``."""
    for ann in anns:
        if ann.get("iscrowd", 0):
            counts.crowd += 1
            continue
        mask = decode_rle(ann["segmentation"])
        traced = trace_mask(mask)
        if traced is None:
            counts.empty += 1
            continue
        yield ann, mask, traced


def _place(source: Path, target: Path, how: str, within: Path) -> None:
    """Put ``source`` at ``target``: ``link`` (a symlink to its absolute path), ``copy``, or
    ``depth8`` (the uint16 depth PNG as 8-bit grey, :func:`depth_to_uint8`)."""
    if how == "copy":
        copy_file(source, target)
        return
    if how == "depth8":
        depth = read_png(source, color=False)
        ok, png = cv2.imencode(".png", depth_to_uint8(depth))
        if not ok:
            raise UserError(f"{source}: cannot encode it as PNG")
        atomic_write(target, lambda tmp: tmp.write_bytes(png.tobytes()), within=within)
        return
    temp = target.with_name(f".{target.name}.link")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        temp.unlink(missing_ok=True)
        os.symlink(source.resolve(), temp)
        os.replace(temp, target)
    except OSError as err:
        raise write_error(target, err) from None


def _placement(plan: ExportPlan, copy: bool) -> str:
    return "depth8" if plan.input_kind == "depth" else ("copy" if copy else "link")


def _data_yaml(plan: ExportPlan, out: Path) -> str:
    """The text of ``data.yaml`` (ultralytics' dataset file)."""
    folders = {s: f"images/{s}" for s in plan.splits}
    notes = []
    if "val" not in folders:  # ultralytics validates on val; a dataset may have none
        stand_in = "test" if "test" in folders else "train"
        folders["val"] = f"images/{stand_in}"
        notes.append(f"# the dataset has no val images: val reads the {stand_in} split\n")
    body = {"path": str(out.resolve()), **{s: folders[s] for s in SPLITS if s in folders},
            "names": dict(enumerate(plan.names))}
    header = (f"# ultralytics YOLO segmentation set, exported by `clutterkit export yolo` from "
              f"{plan.dataset.resolve()} ({plan.generator}, input {plan.input_kind})\n"
              f"# train: yolo segment train data={out / 'data.yaml'} model=yolo11n-seg.yaml\n"
              "# path: this folder (absolute); after moving the folder, delete the line and "
              "ultralytics uses the folder of this file\n")
    return header + "".join(notes) + yaml.safe_dump(body, sort_keys=False, allow_unicode=True)


def write_yolo(plan: ExportPlan, *, copy: bool = False,
               on_image: Callable[[], None] | None = None) -> ExportCounts:
    """Write the YOLO layout of ``plan`` into ``plan.out`` (claimed already; module doc).

    ``copy``: copy the images instead of linking them (depth is always written as 8-bit
    PNGs). ``data.yaml`` is written last. ``on_image`` is called after each image.
    """
    out, counts = plan.out, ExportCounts()
    how = _placement(plan, copy)
    for split, items in plan.splits.items():
        (out / "images" / split).mkdir(parents=True, exist_ok=True)
        (out / "labels" / split).mkdir(parents=True, exist_ok=True)
        for image, anns in items:
            width, height = image["width"], image["height"]
            source = _source_file(plan.dataset, image, plan.input_kind)
            stem = Path(str(image["file_name"])).stem
            _place(source, out / "images" / split / f"{stem}{source.suffix}", how, out)
            lines = []
            for ann, mask, traced in _instances(anns, counts):
                line = yolo_line(plan.classes[ann["category_id"]], join_parts(traced.parts),
                                 width, height)
                counts.add(traced, mask_iou(yolo_line_mask(line, width, height), mask))
                lines.append(line)
            atomic_write_text(out / "labels" / split / f"{stem}.txt",
                              "".join(f"{line}\n" for line in lines), within=out)
            counts.images[split] = counts.images.get(split, 0) + 1
            if on_image is not None:
                on_image()
    atomic_write_text(out / "data.yaml", _data_yaml(plan, out), within=out)
    return counts


def labelme_record(image: dict, shapes: list[dict]) -> dict:
    """One LabelMe file (labelme 5.x's JSON) for ``image`` (a COCO image record) with its
    ``shapes``: ``imagePath`` the image's name beside the JSON, ``imageData`` null."""
    return {"version": LABELME_VERSION, "flags": {}, "shapes": shapes,
            "imagePath": Path(str(image["file_name"])).name, "imageData": None,
            "imageHeight": image["height"], "imageWidth": image["width"]}


def labelme_shapes(label: str, group_id: int, traced: Traced) -> list[dict]:
    """The LabelMe polygon shapes of one instance: one per part, ``points`` ``[x, y]``
    pixel indices (floats), all sharing ``group_id`` so labelme and clutterkit's reader
    join them into one instance."""
    return [{"label": label, "points": part.astype(float).tolist(), "group_id": int(group_id),
             "description": "", "shape_type": "polygon", "flags": {}}
            for part in traced.parts]


def write_labelme(plan: ExportPlan, *, link: bool = False,
                  on_image: Callable[[], None] | None = None) -> ExportCounts:
    """Write one LabelMe JSON per image of ``plan`` into ``plan.out`` (claimed already),
    each beside a copy of its image (``link``: a symlink). ``on_image``: after each image."""
    out, counts = plan.out, ExportCounts()
    names = {cid: plan.names[k] for cid, k in plan.classes.items()}
    for split, items in plan.splits.items():
        for image, anns in items:
            shape = (image["height"], image["width"])
            source = _source_file(plan.dataset, image, "rgb")
            _place(source, out / source.name, "link" if link else "copy", out)
            shapes = []
            for ann, mask, traced in _instances(anns, counts):
                counts.add(traced, mask_iou(polygons_mask(traced.parts, shape), mask))
                shapes += labelme_shapes(names[ann["category_id"]], ann["id"], traced)
            atomic_write_json(out / f"{source.stem}.json", labelme_record(image, shapes),
                              within=out)
            counts.images[split] = counts.images.get(split, 0) + 1
            if on_image is not None:
                on_image()
    return counts


# ----------------------------------------------------------------------------- commands


def labelme_outputs(plan: ExportPlan) -> list[str]:
    """The top-level names ``export labelme`` writes for ``plan``: each image and its JSON."""
    names = []
    for items in plan.splits.values():
        for image, _ in items:
            name = Path(str(image["file_name"])).name
            names += [name, f"{Path(name).stem}.json"]
    return names


def _claimed_write(plan: ExportPlan, kind: str, owned: Sequence[str], overwrite: bool,
                   progress: bool, write: Callable[..., ExportCounts]) -> ExportCounts:
    """Claim ``plan.out`` and run ``write(plan, on_image=…)`` under a progress bar; a fresh
    claim whose write fails is discarded (no half export blocks the next try)."""
    claim = claim_dir(plan.out, kind, owned=owned, overwrite=overwrite, inputs=[plan.dataset])
    try:
        with ProgressBar("exporting", plan.num_images, enabled=progress) as bar:
            counts = write(plan, on_image=bar.advance)
    except BaseException:
        claim.discard()
        raise
    finally:
        claim.release()
    return counts


def check_yolo(dataset: Path | str, out: Path | str, *, input_kind: str = "rgb",
               overwrite: bool = False) -> ExportPlan:
    """Every check of ``export yolo`` (:func:`read_plan`, then ``out`` as a folder this
    export may write: new, empty, or with ``overwrite`` an earlier YOLO export)."""
    plan = read_plan(dataset, out, input_kind=input_kind)
    check_dir(plan.out, YOLO_KIND, owned=YOLO_OUTPUTS, overwrite=overwrite,
              inputs=[plan.dataset])
    return plan


def export_yolo(dataset: Path | str, out: Path | str, *, input_kind: str = "rgb",
                copy: bool = False, overwrite: bool = False,
                progress: bool = False) -> ExportCounts:
    """``clutterkit export yolo``: check, claim ``out``, write (module doc). Returns the
    counts; their ``line`` is the one-line summary."""
    plan = check_yolo(dataset, out, input_kind=input_kind, overwrite=overwrite)
    counts = _claimed_write(plan, YOLO_KIND, YOLO_OUTPUTS, overwrite, progress,
                            lambda p, on_image: write_yolo(p, copy=copy, on_image=on_image))
    how = {"link": "linked", "copy": "copied", "depth8": "depth as 8-bit per-image min-max"}
    counts.line = (f"wrote {counts.instances} instances of {counts.split_text()}, input "
                   f"{plan.input_kind} ({how[_placement(plan, copy)]}), to {plan.out}; "
                   f"{counts.multipart} multi-part joined, {counts.holes} with holes filled; "
                   f"skipped {counts.crowd} crowd, {counts.empty} empty; {counts.iou_text()}; "
                   f"train: yolo segment train data={plan.out / 'data.yaml'}")
    return counts


def check_labelme(dataset: Path | str, out: Path | str, *, split: str | None = None,
                  overwrite: bool = False) -> ExportPlan:
    """Every check of ``export labelme`` (``split`` None: every split with images)."""
    plan = read_plan(dataset, out, splits=None if split is None else [split])
    check_dir(plan.out, LABELME_KIND, owned=labelme_outputs(plan), overwrite=overwrite,
              inputs=[plan.dataset])
    return plan


def export_labelme(dataset: Path | str, out: Path | str, *, split: str | None = None,
                   link: bool = False, overwrite: bool = False,
                   progress: bool = False) -> ExportCounts:
    """``clutterkit export labelme``: check, claim ``out``, write (module doc)."""
    plan = check_labelme(dataset, out, split=split, overwrite=overwrite)
    counts = _claimed_write(plan, LABELME_KIND, labelme_outputs(plan), overwrite, progress,
                            lambda p, on_image: write_labelme(p, link=link, on_image=on_image))
    counts.line = (f"wrote {counts.split_text()} as LabelMe files ({counts.instances} "
                   f"instances, {counts.multipart} multi-part as shapes sharing a group_id, "
                   f"{counts.holes} with holes filled; images {'linked' if link else 'copied'}) "
                   f"to {plan.out}; skipped {counts.crowd} crowd, {counts.empty} empty; "
                   f"{counts.iou_text()}; read back: clutterkit synth plants --source "
                   f"labelme:{plan.out}")
    return counts
