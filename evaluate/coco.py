"""COCO AP: the one home of it (DESIGN.md, "One home per shared concept").

The results reader (``P/results.json``, checked against the ground truth) lives below every
package, in :mod:`clutterkit.results`, since ``grasp`` reads predictions too; :func:`coco_eval`
runs pycocotools' ``COCOeval`` on checked results and returns the headline numbers together with the
``precision`` array they come from, so every table (training validation, ``predict --ap``,
the report's seed 000 Table 1 rows and PR curves) is read from one COCOeval run.

Results are COCO result dicts (:mod:`clutterkit.results` documents and checks them).

:func:`coco_eval` returns a :class:`CocoMetrics` — a JSON-able dict (AP values are fractions
in [0, 1]) that also carries the arrays as attributes::

    {"iou_type": "segm" | "bbox",
     "mAP": float,                    # mean over IoU 0.50:0.95, classes, area "all", maxDets
     "AP50": float, "AP75": float,
     "AP_by_iou": {"0.50": float, "0.55": float, ..., "0.95": float},
     "AP_small": float, "AP_medium": float, "AP_large": float,
     "AR": float,                     # mean recall at maxDets over IoU and classes
     "per_class": [{"category_id": int, "name": str, "num_gt": int,
                    "AP": float, "AP50": float}, ...],
     "num_images": int, "num_gt": int, "num_results": int, "max_dets": int}

Every value is COCOeval's own: where COCOeval has no ground truth to score (a class or an
area range without GT; its ``-1``) the value is ``None``; with ground truth and no results
it is 0.0, the small/medium/large ranges included (an empty result list is scored by
COCOeval against an empty detection set, not special-cased).
"""

from __future__ import annotations

import contextlib
import copy
import io
from pathlib import Path
from typing import Any, Literal

import numpy as np

from clutterkit.dataset import read_json
from clutterkit.errors import UserError
from clutterkit.results import check_results

IOU_THRESHOLDS = tuple(round(0.5 + 0.05 * k, 2) for k in range(10))
"""The COCO IoU thresholds 0.50, 0.55, …, 0.95 (``COCOeval.params.iouThrs``)."""

ANY_CATEGORY = 0
"""The category id of the one row of a class-agnostic evaluation (no dataset uses id 0)."""

IouType = Literal["segm", "bbox"]
AREA_RANGES = ("all", "small", "medium", "large")
"""COCOeval's area ranges, the ``A`` axis of the precision array, in order."""


@contextlib.contextmanager
def _quiet():
    """Swallow pycocotools' stdout prints."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def as_coco(gt: Any):
    """A ``pycocotools.coco.COCO`` from a COCO object, a COCO dict or a JSON file path.

    A dict is deep-copied (the caller's dict is left as it was; COCOeval writes ``ignore``
    into GT entries); ``info`` and ``licenses`` are added when missing.
    """
    from pycocotools.coco import COCO  # start-up: defers pycocotools

    if isinstance(gt, COCO):
        gt.dataset.setdefault("info", {})
        gt.dataset.setdefault("licenses", [])
        return gt
    if isinstance(gt, (str, Path)):
        path = Path(gt)
        if not path.is_file():
            raise UserError(f"{path}: no such COCO annotation file")
        gt = read_json(path)
    if not isinstance(gt, dict) or "images" not in gt or "categories" not in gt:
        raise UserError("ground truth must be a COCO dict with 'images', 'annotations' and "
                        "'categories', a pycocotools COCO, or a path to such a JSON file")
    data = copy.deepcopy(gt)
    data.setdefault("annotations", [])
    data.setdefault("info", {})
    data.setdefault("licenses", [])
    coco = COCO()
    coco.dataset = data
    with _quiet():
        coco.createIndex()
    return coco


# ----------------------------------------------------------------------------- results


# ----------------------------------------------------------------------------- AP


class CocoMetrics(dict):
    """The JSON-able metrics of :func:`coco_eval` (module docstring), plus COCOeval's arrays.

    Attributes (not dict items, so ``json.dumps`` writes only the summary):
    ``precision`` float64 [T=10, R=101, K, A=4, M=3] and ``recall`` [T, K, A, M]
    (``COCOeval.eval``; -1 where there is no GT), ``cat_ids`` (the K category ids, in the
    array's order), ``iou_thresholds`` (T,), ``recall_thresholds`` (R,), ``area_ranges``
    (the A names) and ``max_dets`` (M,). The last maxDets entry is the one reported.
    """

    precision: np.ndarray
    recall: np.ndarray
    cat_ids: list[int]
    iou_thresholds: np.ndarray
    recall_thresholds: np.ndarray


def mean_valid(values: np.ndarray) -> float | None:
    """The mean of the entries > -1 of a COCOeval array (None when there are none)."""
    valid = values[values > -1]
    return float(valid.mean()) if valid.size else None


def _empty_detections(coco_gt):
    from pycocotools.coco import COCO  # start-up: defers pycocotools

    coco = COCO()
    coco.dataset = {"images": coco_gt.dataset["images"], "annotations": [],
                    "categories": coco_gt.dataset["categories"]}
    with _quiet():
        coco.createIndex()
    return coco


def _load_detections(coco_gt, results: list[dict], iou_type: IouType):
    """``loadRes`` on copies holding only the fields COCOeval reads. For ``"segm"`` the box
    is left out so pycocotools takes a detection's area from its mask (with a box,
    ``loadRes`` uses the box area for the area ranges)."""
    if not results:
        return _empty_detections(coco_gt)
    key = "segmentation" if iou_type == "segm" else "bbox"
    copies = []
    for k, r in enumerate(results):
        if key not in r:
            raise UserError(f"result {k}: no {key!r} field, needed for iou_type={iou_type!r}")
        copies.append({"image_id": r["image_id"], "category_id": r["category_id"],
                       "score": r["score"], key: r[key]})
    with _quiet():
        return coco_gt.loadRes(copies)


def _only_categories(coco_gt, category_ids: list[int]):
    """A copy of ``coco_gt`` whose GT of categories not in ``category_ids`` are crowd regions."""
    known = set(coco_gt.getCatIds())
    wanted = {int(c) for c in category_ids}
    if not wanted or wanted - known:
        raise UserError(f"gt_categories {sorted(wanted)}: give category ids of the ground truth "
                        f"({sorted(known)})")
    data = {**coco_gt.dataset, "annotations": [
        {**a, "iscrowd": 1} if a["category_id"] not in wanted else a
        for a in coco_gt.dataset["annotations"]]}
    return as_coco(data)


def coco_eval(gt: Any, results: list[dict], iou_type: IouType = "segm", *,
              max_dets: int = 100, img_ids: list[int] | None = None,
              class_agnostic: bool = False,
              gt_categories: list[int] | None = None) -> CocoMetrics:
    """COCO AP of ``results`` against ground truth ``gt`` (see the module docstring).

    ``gt``: a COCO dict, a ``pycocotools`` COCO, or a path to an instances JSON.
    ``results``: COCO result dicts (may be empty), checked by :func:`check_results`
    (an image id the GT lacks is an error). ``iou_type``: ``"segm"`` (mask AP) or
    ``"bbox"``. ``max_dets``: detections kept per image (COCO's 100 by default; cluttered
    bins may need more). ``img_ids``: evaluate only these GT images (default: all); results
    on other GT images are left out. ``class_agnostic``: COCOeval's ``useCats = 0``, every
    category one class ("is each object found, whatever it is named?"): a detection may match
    GT of any category, and two detections of one object under two names count as one hit
    and one false positive; ``per_class`` then holds one row, category id 0, "any category".
    ``gt_categories``: score against the GT of these category ids alone; every other GT
    object becomes a crowd region (COCO's ``iscrowd``), so a detection on it is neither a hit
    nor a false positive. With ``class_agnostic``: "of the objects of these kinds, how many
    are found?" (e.g. the plant seed's lone vs overlapping cuttings). Default: all GT.
    Returns a :class:`CocoMetrics`.
    """
    if iou_type not in ("segm", "bbox"):
        raise UserError(f"iou_type {iou_type!r}: expected 'segm' or 'bbox'")
    from pycocotools.cocoeval import COCOeval  # start-up: defers pycocotools

    coco_gt = as_coco(gt)
    if gt_categories is not None:
        coco_gt = _only_categories(coco_gt, gt_categories)
    check_results(results, coco_gt.dataset)
    known = set(coco_gt.getImgIds())
    images = sorted(known) if img_ids is None else list(img_ids)
    unknown = [i for i in images if i not in known]
    if unknown:
        raise UserError(f"img_ids: image id {unknown[0]!r} is not an image of the ground truth")
    image_set = set(images)
    results = [r for r in results if r["image_id"] in image_set]
    cat_ids = [ANY_CATEGORY] if class_agnostic else sorted(coco_gt.getCatIds())
    names = {c["id"]: c.get("name", str(c["id"])) for c in coco_gt.dataset["categories"]}
    names[ANY_CATEGORY] = "any category"
    num_gt = dict.fromkeys(cat_ids, 0)
    for a in coco_gt.dataset["annotations"]:
        if a["image_id"] in image_set and not a.get("iscrowd", 0):
            num_gt[ANY_CATEGORY if class_agnostic else a["category_id"]] += 1

    evaluator = COCOeval(coco_gt, _load_detections(coco_gt, results, iou_type), iouType=iou_type)
    evaluator.params.imgIds = images
    evaluator.params.useCats = 0 if class_agnostic else 1
    evaluator.params.maxDets = [1, 10, int(max_dets)]
    shape = (len(evaluator.params.iouThrs), len(evaluator.params.recThrs), len(cat_ids),
             len(AREA_RANGES), 3)
    if images:
        with _quiet():
            evaluator.evaluate()
            evaluator.accumulate()
        precision, recall = evaluator.eval["precision"], evaluator.eval["recall"]
    else:  # COCOeval's accumulate refuses an empty image list; nothing is scored
        precision = np.full(shape, -1.0)
        recall = np.full((shape[0], shape[2], shape[3], shape[4]), -1.0)
    thresholds = [round(float(t), 2) for t in evaluator.params.iouThrs]
    by_iou = {f"{t:.2f}": mean_valid(precision[i, :, :, 0, -1])
              for i, t in enumerate(thresholds)}
    i50 = thresholds.index(0.5)
    metrics = CocoMetrics({
        "iou_type": iou_type,
        "mAP": mean_valid(precision[:, :, :, 0, -1]),
        "AP50": by_iou["0.50"], "AP75": by_iou["0.75"], "AP_by_iou": by_iou,
        "AP_small": mean_valid(precision[:, :, :, 1, -1]),
        "AP_medium": mean_valid(precision[:, :, :, 2, -1]),
        "AP_large": mean_valid(precision[:, :, :, 3, -1]),
        "AR": mean_valid(recall[:, :, 0, -1]),
        "per_class": [{"category_id": int(c), "name": names.get(c, str(c)),
                       "num_gt": int(num_gt[c]),
                       "AP": mean_valid(precision[:, :, k, 0, -1]),
                       "AP50": mean_valid(precision[i50, :, k, 0, -1])}
                      for k, c in enumerate(cat_ids)],
        "num_images": len(images), "num_gt": int(sum(num_gt.values())),
        "num_results": len(results), "max_dets": int(max_dets)})
    metrics.precision, metrics.recall = precision, recall
    metrics.cat_ids = [int(c) for c in cat_ids]
    metrics.iou_thresholds = np.asarray(evaluator.params.iouThrs, np.float64)
    metrics.recall_thresholds = np.asarray(evaluator.params.recThrs, np.float64)
    return metrics


def format_ap_table(metrics: dict) -> str:
    """A plain-text table of one :func:`coco_eval` result: AP per IoU threshold, then classes.

    Values are printed as fractions with 4 decimals (``-`` where undefined).
    """

    def fmt(v: float | None) -> str:
        return "-" if v is None else f"{v:.4f}"

    lines = [f"{metrics['iou_type']} AP  (images {metrics['num_images']}, GT {metrics['num_gt']}, "
             f"detections {metrics['num_results']})"]
    lines.append("IoU   " + " ".join(f"{t:>6}" for t in metrics["AP_by_iou"]) + "    mAP")
    lines.append("AP    " + " ".join(f"{fmt(v):>6}" for v in metrics["AP_by_iou"].values())
                 + f" {fmt(metrics['mAP']):>6}")
    width = max([len(c["name"]) for c in metrics["per_class"]] + [5])
    lines.append(f"{'class':<{width}}  {'GT':>5}  {'AP':>6}  {'AP50':>6}")
    for c in metrics["per_class"]:
        lines.append(f"{c['name']:<{width}}  {c['num_gt']:>5}  {fmt(c['AP']):>6}  "
                     f"{fmt(c['AP50']):>6}")
    return "\n".join(lines)
