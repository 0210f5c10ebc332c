"""The results reader: ``P/results.json`` (COCO's result format) checked against the ground
truth, for every package that reads predictions (``evaluate``, ``grasp``, ``experiment``).

Results follow COCO's result format, one dict per detection::

    {"image_id": int,                 # an image id of the ground truth
     "category_id": int,              # the dataset's category id (not a model's 0..N-1 index)
     "score": float,                  # finite
     "bbox": [x, y, w, h],            # pixels, xywh, finite, w, h >= 0 (filled from the mask
                                      # when absent)
     "segmentation": {"size": [H, W], "counts": str}}   # compressed RLE of the image's size
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from clutterkit.dataset import read_json
from clutterkit.errors import UserError
from clutterkit.masks import rle_bbox, rle_problems
from clutterkit.values import is_int, is_number


def check_results(results: Any, gt: dict, *, where: str = "results",
                  need_masks: bool = False) -> list[dict]:
    """Check COCO results against the GT instances dict ``gt``; return them with ``bbox``
    filled from the mask where it is absent (the entries are updated in place).

    Each entry needs ``image_id`` (an image of ``gt``), ``category_id`` (a category of
    ``gt``), a finite ``score``, and ``bbox`` (4 finite numbers, w, h >= 0) or
    ``segmentation`` (compressed RLE of the image's size whose counts parse and cover the
    image: checked in numpy by :func:`clutterkit.masks.rle_problems` before pycocotools sees
    it, so a garbage string cannot hang it); ``segmentation`` is required when
    ``need_masks``. An empty list is valid (a model with no detections). Raises
    :class:`UserError` naming ``where``, the entry and the field.
    """
    if not isinstance(results, list):
        raise UserError(f"{where}: expected a JSON list of detections, got "
                        f"{type(results).__name__}")
    sizes = {img["id"]: (img["height"], img["width"]) for img in gt["images"]}
    cat_ids = {c["id"] for c in gt["categories"]}
    by_size: dict[tuple[int, int], list[int]] = {}
    for k, det in enumerate(results):
        if not isinstance(det, dict):
            raise UserError(f"{where}: entry {k} is not an object")
        for key in ("image_id", "category_id", "score"):
            if key not in det:
                raise UserError(f"{where}: entry {k} has no {key!r}")
        if not is_int(det["image_id"]) or det["image_id"] not in sizes:
            raise UserError(f"{where}: entry {k} has image_id {det['image_id']!r}, which is not "
                            f"an image of the ground truth ({len(sizes)} images); predict on "
                            "the same --data and --split")
        if not is_int(det["category_id"]) or det["category_id"] not in cat_ids:
            raise UserError(f"{where}: entry {k} has category_id {det['category_id']!r}; the "
                            f"ground truth's categories are {sorted(cat_ids)} (use the "
                            "dataset's ids, not 0-based indices)")
        if not is_number(det["score"]):
            raise UserError(f"{where}: entry {k} has score {det['score']!r}; expected a finite "
                            "number")
        seg = det.get("segmentation")
        if seg is None and need_masks:
            raise UserError(f"{where}: entry {k} has no 'segmentation' (compressed RLE); "
                            "write masks with clutterkit predict")
        if seg is not None:
            by_size.setdefault(sizes[det["image_id"]], []).append(k)
        if "bbox" in det:
            box = det["bbox"]
            if (not isinstance(box, list) or len(box) != 4
                    or not all(is_number(v) for v in box) or box[2] < 0 or box[3] < 0):
                raise UserError(f"{where}: entry {k} bbox {str(box)[:60]} is not [x, y, w, h] "
                                "of 4 finite numbers with w, h >= 0")
        elif seg is None:
            raise UserError(f"{where}: entry {k} has neither 'bbox' nor 'segmentation'")
    # Masks are checked in one batch per image size, before any of them is decoded.
    bad = []
    for size, entries in by_size.items():
        problems = rle_problems([results[k]["segmentation"] for k in entries], size)
        bad += [(k, p) for k, p in zip(entries, problems, strict=True) if p is not None]
    if bad:
        k, problem = min(bad)
        raise UserError(f"{where}: entry {k} segmentation {problem}")
    for det in results:
        if "bbox" not in det:
            det["bbox"] = rle_bbox(det["segmentation"])
    return results


def read_results(path: Path | str, gt: dict, *, need_masks: bool = False) -> list[dict]:
    """Read ``P/results.json`` and check it against the GT instances dict ``gt`` (see
    :func:`check_results`). Raises :class:`UserError` naming the file when it is missing,
    not JSON, or an entry is wrong."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: missing (expected the results.json `clutterkit predict` "
                        "writes)")
    return check_results(read_json(path), gt, where=str(path), need_masks=need_masks)
