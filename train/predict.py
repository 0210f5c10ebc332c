"""Prediction: a trained run (or checkpoint) on a dataset split → COCO results, panoptic, timing.

``clutterkit predict R --data D --split test --out P`` writes::

    P/results.json     COCO results: image_id, category_id (the dataset's ids), score,
                       bbox [x, y, w, h] pixels of the stored image, compressed-RLE
                       segmentation (counts as str)
    P/panoptic/*.png   COCO panoptic PNGs (id = R + 256 G + 256² B, 0 = void): detections
                       with score ≥ the panoptic threshold painted in score order, each pixel
                       kept by the highest-scoring mask; with exactly one stuff category in the
                       dataset, the pixels no thing covers form one segment of it
    P/panoptic.json    COCO panoptic JSON of those PNGs (categories of the dataset)
    P/timing.json      images, mean / p50 / p90 ms per image at batch 1 (model forward incl.
                       host→device copy and output post-processing), FPS, device, input size
                       (0 = whole images at their stored size)
    P/predict.json     what was run: checkpoint, step, split, thresholds

Models run on the training input (``input`` channels at ``input_size``²); boxes are scaled
and masks (probabilities) bilinearly resized back to the stored image size, then
thresholded at 0.5. A run trained with ``input_size`` 0 (the native-resolution presets, e.g.
``configs/train/maskrcnn_plants.yaml``, which train on ``crop_size`` crops) sees each whole
image at its stored size: nothing is resampled, boxes and masks come back in stored pixels.
An image without detections is a valid result.

One scoring rule: ``predict`` keeps detections scoring ≥ the run's ``score_threshold``
(unless ``--score-threshold`` says otherwise), runs the model as validation did (float16
autocast only on CUDA for a run trained with ``amp``) and computes AP with
:func:`score_results`, the function validation uses; so ``predict --split val --ap`` on a
checkpoint prints the AP ``train`` logged for that checkpoint's step.

One path for every source: :func:`predict_source` runs a :class:`PredictSource` (the model and
what it was trained with); :func:`predict_run` makes it from a checkpoint and
``clutterkit predict M.onnx`` from an exported file (:mod:`clutterkit.train.onnx_predict`:
an onnxruntime session behind the model's call), so both read, resize, threshold, write and
time alike.

Every check (checkpoint readable and intact, split readable, first image readable, categories
as trained) runs before ``P`` is claimed (:func:`clutterkit.outdir.claim_dir`, kind
``predictions``); ``--overwrite`` replaces only a predictions folder.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from clutterkit.dataset import encode_panoptic_png
from clutterkit.errors import UserError
from clutterkit.evaluate.coco import coco_eval
from clutterkit.masks import encode_rle, mask_bbox
from clutterkit.outdir import atomic_write_bytes, atomic_write_json, claim_dir
from clutterkit.progress import ProgressBar
from clutterkit.train.checkpoint import load_checkpoint
from clutterkit.train.data import SegmentationDataset, checkpoint_input_spec
from clutterkit.train.dist import resolve_device

PREDICTIONS_OWNED = ("results.json", "panoptic", "panoptic.json", "timing.json", "predict.json")
"""What ``clutterkit predict`` writes in its folder (``--overwrite`` deletes these only)."""


def to_numpy_detections(output: dict, orig_hw: tuple[int, int], input_hw: tuple[int, int],
                        label_to_category: dict[int, int]) -> dict:
    """One model output (input pixels) → numpy arrays in stored-image pixels.

    Returns ``{"boxes": (N, 4) float32 xyxy, "scores": (N,), "category_ids": (N,) int64,
    "masks": (N, H0, W0) bool}`` sorted by descending score.
    """
    h0, w0 = orig_hw
    hi, wi = input_hw
    scores = output["scores"].detach().float()
    order = torch.argsort(scores, descending=True)
    scores = scores[order]
    boxes = output["boxes"].detach().float()[order]
    boxes = boxes * torch.tensor([w0 / wi, h0 / hi, w0 / wi, h0 / hi], device=boxes.device)
    labels = output["labels"].detach()[order]
    masks = output.get("masks")
    if masks is None or len(order) == 0:
        probs = torch.zeros((len(order), h0, w0), device=scores.device)
    else:
        masks = masks.detach().float()[order]
        if masks.ndim == 3:
            masks = masks[:, None]
        probs = masks[:, 0] if masks.shape[-2:] == (h0, w0) else \
            F.interpolate(masks, size=(h0, w0), mode="bilinear", align_corners=False)[:, 0]
    unknown = [int(v) for v in labels.unique().tolist() if int(v) not in label_to_category]
    if unknown:
        raise ValueError(f"model returned labels {unknown} outside 1..{len(label_to_category)}")
    cats = np.array([label_to_category[int(v)] for v in labels.tolist()], np.int64)
    return {"boxes": boxes.cpu().numpy(), "scores": scores.cpu().numpy(), "category_ids": cats,
            "masks": (probs > 0.5).cpu().numpy()}


@torch.no_grad()
def iter_predictions(model: nn.Module, dataset, device: torch.device, *,
                     score_threshold: float = 0.05, max_images: int = 0, amp: bool = False,
                     warmup: int = 0) -> Iterator[tuple[dict, dict, float]]:
    """Run ``model`` (eval mode, batch 1) over a SegmentationDataset.

    Yields ``(image_record, detections, milliseconds)`` per image: detections as in
    :func:`to_numpy_detections` restricted to scores ≥ ``score_threshold``; milliseconds of
    copy + forward + post-processing (CUDA synchronised). ``warmup`` untimed forwards on the
    first image come first.
    """
    model.eval()
    model.to(device)
    count = len(dataset) if not max_images else min(max_images, len(dataset))
    autocast = torch.autocast(device.type, dtype=torch.float16, enabled=amp)
    for k in range(count):
        sample = dataset[k]
        record = dataset.images[k]
        image = sample["image"]
        for _ in range(warmup if k == 0 else 0):
            with autocast:
                model([image.to(device)])
        start = time.perf_counter()
        with autocast:
            output = model([image.to(device, non_blocking=True)])[0]
        dets = to_numpy_detections(output, (record["height"], record["width"]),
                                   tuple(image.shape[-2:]), dataset.label_to_category)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        ms = (time.perf_counter() - start) * 1000.0
        keep = dets["scores"] >= score_threshold
        yield record, {key: value[keep] for key, value in dets.items()}, ms


def coco_results(image_id: int, dets: dict) -> list[dict]:
    """COCO result dicts of one image's detections (bbox xywh pixels, compressed RLE)."""
    results = []
    for box, score, cat, mask in zip(dets["boxes"], dets["scores"], dets["category_ids"],
                                     dets["masks"], strict=True):
        x0, y0, x1, y1 = (float(v) for v in box)
        results.append({"image_id": int(image_id), "category_id": int(cat),
                        "score": round(float(score), 6),
                        "bbox": [round(x0, 2), round(y0, 2), round(x1 - x0, 2), round(y1 - y0, 2)],
                        "segmentation": encode_rle(mask)})
    return results


def predict_dataset(model: nn.Module, dataset, device: torch.device, *,
                    score_threshold: float = 0.05, max_images: int = 0,
                    amp: bool = False) -> tuple[list[dict], list[float]]:
    """COCO results of ``model`` on ``dataset`` and the per-image milliseconds."""
    results, times = [], []
    for record, dets, ms in iter_predictions(model, dataset, device,
                                             score_threshold=score_threshold,
                                             max_images=max_images, amp=amp):
        results.extend(coco_results(record["id"], dets))
        times.append(ms)
    return results, times


def score_results(gt, results: list[dict], img_ids: list[int]) -> dict:
    """The one AP rule of validation and ``predict --ap``: ``{"segm": ..., "bbox": ...}``, each
    :func:`clutterkit.evaluate.coco.coco_eval` of ``results`` (COCO result dicts, as
    :func:`coco_results` makes them) on the images ``img_ids`` of ``gt`` (a COCO dict, a
    pycocotools COCO or an instances JSON path)."""
    return {"segm": coco_eval(gt, results, "segm", img_ids=img_ids),
            "bbox": coco_eval(gt, results, "bbox", img_ids=img_ids)}


def panoptic_segments(dets: dict, shape: tuple[int, int], *, threshold: float,
                      stuff_category_id: int | None) -> tuple[np.ndarray, list[dict]]:
    """Non-overlapping panoptic ids (H, W) int32 and segments_info from score-sorted detections.

    Detections with score ≥ ``threshold`` are painted in score order; a pixel keeps the first
    (highest-scoring) mask covering it; a detection left with no pixel is dropped. Pixels no
    thing covers become one ``stuff_category_id`` segment (or void when None).
    """
    ids = np.zeros(shape, np.int32)
    segments = []
    for score, cat, mask in zip(dets["scores"], dets["category_ids"], dets["masks"], strict=True):
        if score < threshold:
            continue
        free = mask & (ids == 0)
        if not free.any():
            continue
        segment_id = len(segments) + 1
        ids[free] = segment_id
        segments.append({"id": segment_id, "category_id": int(cat), "area": int(free.sum()),
                         "bbox": mask_bbox(free), "iscrowd": 0, "score": round(float(score), 6)})
    if stuff_category_id is not None:
        stuff = ids == 0
        if stuff.any():
            segment_id = len(segments) + 1
            ids[stuff] = segment_id
            segments.append({"id": segment_id, "category_id": int(stuff_category_id),
                             "area": int(stuff.sum()), "bbox": mask_bbox(stuff), "iscrowd": 0})
    return ids, segments


def timing_summary(times_ms: list[float], device: torch.device, input_size: int) -> dict:
    """``{"images", "mean_ms", "p50_ms", "p90_ms", "fps", "device", "input_size", "batch"}``;
    ``input_size`` 0 = whole images at their stored size (native-resolution runs)."""
    arr = np.asarray(times_ms, np.float64)
    mean = float(arr.mean()) if arr.size else None
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    return {"images": int(arr.size), "batch": 1, "mean_ms": mean,
            "p50_ms": float(np.percentile(arr, 50)) if arr.size else None,
            "p90_ms": float(np.percentile(arr, 90)) if arr.size else None,
            "fps": 1000.0 / mean if mean else None, "device": str(device), "device_name": name,
            "input_size": int(input_size)}


def resolve_checkpoint(run: Path, choice: str) -> Path:
    """``best`` | ``last`` | ``auto`` (best when present, else last) | a file path."""
    if choice in ("best", "last", "auto"):
        if not run.is_dir():
            raise UserError(f"{run}: no such run folder")
        best, last = run / "checkpoints" / "best.pt", run / "checkpoints" / "last.pt"
        path = {"best": best, "last": last, "auto": best if best.is_file() else last}[choice]
        if not path.is_file():
            raise UserError(f"--checkpoint {choice}: {path} does not exist "
                            f"(choose {'last' if choice == 'best' else 'a checkpoint FILE'})")
        return path
    path = Path(choice)
    if not path.is_file():
        raise UserError(f"--checkpoint {choice}: no such file (use best, last or a FILE)")
    return path


def model_from_checkpoint(ckpt: dict) -> nn.Module:
    """Rebuild the model of a clutterkit checkpoint (its ``weights`` field is not reloaded)."""
    from clutterkit.train.models import BUILDERS  # start-up: defers numpy, torch, torchvision

    meta = ckpt.get("meta") or {}
    name = meta.get("model_name")
    if name not in BUILDERS:
        raise UserError(f"checkpoint names model {name!r}, which this clutterkit does not have "
                        f"(known: {', '.join(sorted(BUILDERS))})")
    model_cfg = dict(ckpt["config"].get("model") or {})
    # The checkpoint holds every weight: never reload (or download) the initial ones.
    for key in ("weights", "backbone_weights"):
        if key in model_cfg:
            model_cfg[key] = None

    model = BUILDERS[name](meta["num_classes"], checkpoint_input_spec(meta), model_cfg)
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as err:
        raise UserError(f"checkpoint of {name!r}: its weights do not fit the model its config "
                        f"describes ({str(err).splitlines()[0]})") from None
    return model


def default_score_threshold(ckpt: dict) -> float:
    """The score threshold ``predict`` uses unless told: the one the run validated with
    (``score_threshold`` of its config; 0 for runs from before it existed, whose validation
    kept every detection)."""
    return float((ckpt.get("config") or {}).get("score_threshold", 0.0))


def _prediction_dataset(meta: dict, data: str | Path | None, split: str):
    """``(data, SegmentationDataset)`` of the split to predict: ``data`` or the run's own
    dataset, read with the run's input kind and size; UserError when its thing categories
    are not the ones the model learned."""
    if data is None:
        data = meta.get("data")
        if not data:
            raise UserError("--data: not given and the checkpoint records no dataset")
    dataset = SegmentationDataset(data, split, input_kind=meta["input"],
                                  input_size=meta["input_size"])
    trained = [c["id"] for c in meta["categories"]]
    if [c["id"] for c in dataset.categories] != trained:
        raise UserError(f"--data {data}: thing categories {[c['id'] for c in dataset.categories]} "
                        f"differ from the ones the model was trained on {trained}")
    return data, dataset


def _write_panoptic(stream, out: Path, threshold: float, stuff_id: int | None,
                    advance) -> tuple[list[dict], list[float], list[dict]]:
    """Consume :func:`iter_predictions`' ``stream``: each image's panoptic PNG into
    ``out/panoptic/``; returns its COCO results, milliseconds and panoptic records."""
    results, times, pan_records = [], [], []
    for record, dets, ms in stream:
        results.extend(coco_results(record["id"], dets))
        times.append(ms)
        ids, segments = panoptic_segments(dets, (record["height"], record["width"]),
                                          threshold=threshold, stuff_category_id=stuff_id)
        name = Path(record["file_name"]).with_suffix(".png").name
        atomic_write_bytes(out / "panoptic" / name, encode_panoptic_png(ids))
        pan_records.append({"image_id": record["id"], "file_name": name,
                            "segments_info": segments})
        advance()
    return results, times, pan_records


@dataclass
class PredictSource:
    """What ``predict`` runs: a trained model and the facts about it that predict needs.

    ``load()`` returns the model in torchvision's eval contract (``.eval()``, ``.to(device)``,
    ``model([image (C, H, W) float in [0, 1]]) -> [{"boxes", "labels", "scores", "masks"}]``,
    see :mod:`clutterkit.train.models`): a torch module or an onnxruntime session behind the
    same interface (:class:`clutterkit.train.onnx_predict.OnnxDetector`); it is called after
    the dataset is checked. ``meta``: the checkpoint meta fields predict reads
    (``model_name``, ``input``, ``input_size``, ``categories``, ``crop_size``, ``data``).
    ``score_threshold``: the default (:func:`default_score_threshold`). ``device``: where
    inputs go; ``amp``: float16 autocast on CUDA. ``record``: predict.json's fields naming the
    source (``checkpoint``, ``step``, …). ``inputs``: paths ``--out`` must not be or hold.
    ``timing``: extra fields of timing.json (e.g. the ONNX runtime).
    """

    load: Callable[[], Any]
    meta: dict
    score_threshold: float
    device: torch.device
    record: dict
    inputs: list[Path]
    amp: bool = False
    timing: dict = field(default_factory=dict)


def checkpoint_source(run: str | Path, checkpoint: str = "auto",
                      device: str = "auto") -> PredictSource:
    """The :class:`PredictSource` of a run's checkpoint (``best|last|auto|FILE``, see
    :func:`resolve_checkpoint`) on ``device`` (cpu|cuda|auto)."""
    run = Path(run)
    ckpt_path = resolve_checkpoint(run, checkpoint)
    ckpt = load_checkpoint(ckpt_path)
    torch_device = resolve_device(device)
    amp = bool((ckpt.get("config") or {}).get("amp")) and torch_device.type == "cuda"
    return PredictSource(load=lambda: model_from_checkpoint(ckpt), meta=ckpt.get("meta") or {},
                         score_threshold=default_score_threshold(ckpt), device=torch_device,
                         record={"checkpoint": str(ckpt_path), "step": ckpt.get("step")},
                         inputs=[run, ckpt_path], amp=amp)


def predict_run(run: str | Path, data: str | Path | None, split: str, out: str | Path, *,
                checkpoint: str = "auto", score_threshold: float | None = None,
                panoptic_threshold: float | None = None, device: str = "auto",
                overwrite: bool = False, max_images: int = 0, progress: bool = False,
                ap: bool = False) -> dict:
    """``clutterkit predict``: write results.json, panoptic/, panoptic.json, timing.json to ``out``.

    ``data`` defaults to the dataset the run trained on. ``score_threshold`` defaults to the
    run's (:func:`default_score_threshold`). ``panoptic_threshold`` defaults to the model's
    (:class:`clutterkit.train.models.ModelInfo`: 0.5; AdaptIS, whose masks are already
    selected and non-overlapping, 0). ``max_images`` 0 = the whole split. Returns
    ``{"images", "detections", "timing", "out", "data", "score_threshold"}`` and, with ``ap``,
    ``"metrics"``: :func:`score_results` of the predicted images.
    """
    return predict_source(checkpoint_source(run, checkpoint, device), data, split, out,
                          score_threshold=score_threshold, panoptic_threshold=panoptic_threshold,
                          overwrite=overwrite, max_images=max_images, progress=progress, ap=ap)


def predict_source(source: PredictSource, data: str | Path | None, split: str,
                   out: str | Path, *, score_threshold: float | None = None,
                   panoptic_threshold: float | None = None, overwrite: bool = False,
                   max_images: int = 0, progress: bool = False, ap: bool = False) -> dict:
    """:func:`predict_run` of any :class:`PredictSource` (a checkpoint, an ONNX file): the
    one prediction path, from the dataset check to predict.json (same arguments and return)."""
    out, meta = Path(out), source.meta
    data, dataset = _prediction_dataset(meta, data, split)
    if score_threshold is None:
        score_threshold = source.score_threshold
    model = source.load()
    if panoptic_threshold is None:
        from clutterkit.train.models import model_info  # start-up: defers numpy, torch, torchvision

        panoptic_threshold = model_info(meta["model_name"]).panoptic_threshold
    stuff = [c["id"] for c in dataset.ds.categories if not c.get("isthing", 1)]
    stuff_id = stuff[0] if len(stuff) == 1 else None
    dataset[0]  # the first image decodes: a broken dataset fails before --out is touched
    claim = claim_dir(out, "predictions", owned=PREDICTIONS_OWNED, overwrite=overwrite,
                      inputs=[data, *source.inputs], legacy="results.json")
    try:
        count = len(dataset) if not max_images else min(max_images, len(dataset))
        stream = iter_predictions(model, dataset, source.device,
                                  score_threshold=score_threshold, max_images=max_images,
                                  amp=source.amp, warmup=2)
        with ProgressBar("predicting", count, enabled=progress) as bar:
            results, times, pan_records = _write_panoptic(stream, out, panoptic_threshold,
                                                          stuff_id, bar.advance)
        atomic_write_json(out / "results.json", results)
        images = dataset.images[: len(pan_records)]
        atomic_write_json(out / "panoptic.json", {
            "info": {"description": "clutterkit predictions"}, "licenses": [], "images": images,
            "annotations": pan_records, "categories": dataset.ds.categories})
        timing = {**timing_summary(times, source.device, meta["input_size"]), **source.timing}
        atomic_write_json(out / "timing.json", timing)
        atomic_write_json(out / "predict.json", {
            **source.record, "model": meta.get("model_name"), "data": str(data),
            "split": split, "score_threshold": score_threshold,
            "panoptic_threshold": panoptic_threshold, "input": meta["input"],
            "input_size": meta["input_size"], "crop_size": meta.get("crop_size"),
            "amp": source.amp})
    finally:
        claim.release()
    summary = {"images": len(pan_records), "detections": len(results), "timing": timing,
               "out": str(out), "data": str(data), "score_threshold": score_threshold}
    if ap:
        summary["metrics"] = score_results(dataset.gt, results, [im["id"] for im in images])
    return summary
