"""A trained GR-ConvNet: predicting grasp rectangles from its maps, scoring a run with the
rectangle metric, and ``sim grasp``'s network grasper.

GR-ConvNet trains on the shared engine: ``clutterkit train grconvnet --data D --out R``
(:mod:`clutterkit.train.grasp_data`; D from ``clutterkit synth ycb --set
grasps.enabled=true``); ``R`` is an engine run folder (``checkpoints/{best,last}.pt``,
``run.json``, ``log.jsonl``). This module only reads such runs.

Prediction for one object (the thesis's gating): the quality map, Gaussian-smoothed (σ 2 px),
kept only inside the object's visible mask; its highest peaks (at least 6 px apart) give
rectangles ``[cx, cy, w, h, theta_deg]`` (:mod:`clutterkit.grasp.rects`): centre at the peak,
θ = atan2(sin, cos)/2, w = width × ``width_scale`` px (the run's ``model.width_scale``), h =
the jaw size projected at the peak's depth (w / 2, GG-CNN's convention, without depth or
intrinsics). The rectangle metric (IoU > 0.25, angle < 30°, and the full grid) is
:func:`clutterkit.evaluate.grasps.rectangle_metric_grid` on the top-1 rectangle of every
annotation that has ground-truth ``grasps``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from clutterkit.camera import pixels_at_depth
from clutterkit.errors import UserError
from clutterkit.evaluate.grasps import rectangle_metric_grid
from clutterkit.inputs import INPUT_KINDS
from clutterkit.outdir import atomic_write_json, check_dir, claim_dir

INPUTS = tuple(kind for kind in INPUT_KINDS if kind != "fused")
"""Input kinds a simulated camera can feed (it has no F-RGBD image)."""


def predict_rects(outputs: dict[str, np.ndarray], mask: np.ndarray, depth: np.ndarray | None,
                  fx: float | None, jaw_size: float, count: int = 1,
                  width_scale: float = 112.0) -> list[tuple[list[float], float]]:
    """Up to ``count`` (rect, quality) of one object, best first (module doc).

    ``outputs``: the four (H, W) float maps (``quality``, ``cos``, ``sin``, ``width`` in
    units of ``width_scale`` px); ``mask``: (H, W) bool visible pixels of the object;
    ``depth``: (H, W) metres along the optical axis (0 = no reading) or None; ``fx``: focal
    length in px or None; ``jaw_size``: finger width in metres.
    """
    q = cv2.GaussianBlur(np.asarray(outputs["quality"], np.float32), (0, 0), 2.0)
    q = np.where(mask, q, -np.inf)
    hits = depth[depth > 0] if depth is not None else np.zeros(0)
    out = []
    yy, xx = np.ogrid[: q.shape[0], : q.shape[1]]
    for _ in range(count):
        v, u = np.unravel_index(int(np.argmax(q)), q.shape)
        if not np.isfinite(q[v, u]):
            break
        theta = math.degrees(0.5 * math.atan2(float(outputs["sin"][v, u]),
                                              float(outputs["cos"][v, u]))) % 180.0
        width = float(np.clip(outputs["width"][v, u], 0.0, 1.0)) * width_scale
        d = float(depth[v, u]) if depth is not None else 0.0
        d = d or (float(np.median(hits)) if len(hits) else 0.0)
        h = pixels_at_depth(jaw_size, d, fx) if fx and d > 0 else width / 2
        out.append(([float(u), float(v), width, h, theta], float(q[v, u])))
        q[(yy - v) ** 2 + (xx - u) ** 2 < 36] = -np.inf
    return out


def accuracy_at(grid: dict, iou: float = 0.25, angle: float = 30.0) -> float | None:
    """The accuracy cell of a :func:`~clutterkit.evaluate.grasps.rectangle_metric_grid` at
    (``iou``, ``angle``°): the Cornell/Jacquard criterion by default."""
    i, j = grid["iou_thresholds"].index(iou), grid["angle_thresholds_deg"].index(angle)
    return grid["accuracy"][i][j]


def grasp_predictions(model, dataset, device, max_images: int = 0
                      ) -> tuple[list[dict], dict[int, list]]:
    """(predictions, ground truth) of ``model`` (a
    :class:`~clutterkit.train.models.grconvnet.GraspModel`) on a
    :class:`~clutterkit.train.grasp_data.GraspDataset` of whole images, on its first
    ``max_images`` images (0: all): per annotation with ground-truth ``grasps``, the top-1
    rectangle inside its visible mask (module doc) as ``{"image_id", "annotation_id",
    "rect", "score"}``, and annotation id → its ``grasps``. Leaves the model in eval mode."""
    import torch  # start-up: defers torch

    from clutterkit.masks import decode_rle  # start-up: defers pycocotools

    model.eval()
    predictions, truth = [], {}
    for index, image in enumerate(dataset.images[: max_images or None]):
        array, _, _ = dataset.read(index)
        x = torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1))).to(device)
        with torch.no_grad():
            maps = {k: v.float().cpu().numpy() for k, v in model([x])[0].items()}
        depth, fx = dataset.camera(image)
        for ann in dataset.anns[image["id"]]:
            if not ann.get("grasps"):
                continue
            truth[ann["id"]] = ann["grasps"]
            mask = decode_rle(ann["segmentation"]).astype(bool)
            for rect, score in predict_rects(maps, mask, depth, fx, dataset.jaw_size,
                                             width_scale=model.config.width_scale):
                predictions.append({"image_id": image["id"], "annotation_id": ann["id"],
                                    "rect": [round(v, 3) for v in rect],
                                    "score": round(score, 6)})
    return predictions, truth


def score_grasps(model, dataset, device, max_images: int = 0) -> dict:
    """The rectangle metric grid (:func:`~clutterkit.evaluate.grasps.rectangle_metric_grid`)
    of :func:`grasp_predictions`."""
    return rectangle_metric_grid(*grasp_predictions(model, dataset, device, max_images))


def is_grasp_run(run: str | Path) -> bool:
    """True when ``run`` is a ``clutterkit train grconvnet`` run folder with a checkpoint."""
    run = Path(run)
    try:
        meta = json.loads((run / "run.json").read_text())
    except (OSError, ValueError):
        return False
    return meta.get("model_name") == "grconvnet" and (run / "checkpoints" / "last.pt").is_file()


def load_run(run: str | Path, checkpoint: str = "auto"):
    """(model in eval mode on CPU, checkpoint dict) of a GR-ConvNet run folder;
    ``checkpoint``: best|last|auto (best when present)|FILE. UserError when ``run`` is not
    a GR-ConvNet run."""
    from clutterkit.train.checkpoint import load_checkpoint  # start-up: defers torch

    # start-up: defers torch, pycocotools
    from clutterkit.train.predict import model_from_checkpoint, resolve_checkpoint

    ckpt = load_checkpoint(resolve_checkpoint(Path(run), checkpoint))
    name = (ckpt.get("meta") or {}).get("model_name")
    if name != "grconvnet":
        raise UserError(f"{run}: a {name!r} run, not a GR-ConvNet one (clutterkit train "
                        "grconvnet)")
    model = model_from_checkpoint(ckpt)
    model.eval()
    return model, ckpt


PREDICT_KIND = "grasp-predictions"
"""The outdir kind of ``clutterkit predict`` on a GR-ConvNet run."""
PREDICT_OWNED = ("grasps.json", "metrics.json")
"""What it writes."""


def evaluate_run(run: str | Path, data: str | Path | None = None, split: str = "test",
                 checkpoint: str = "auto", device: str = "cpu", max_images: int = 0,
                 out: str | Path | None = None, overwrite: bool = False) -> dict:
    """Score a GR-ConvNet run on split ``split`` of ``data`` (default: the dataset it trained
    on; its first ``max_images`` images, 0: all) with the rectangle metric: ``{"rectangle_
    accuracy"`` (IoU > 0.25, angle < 30°), ``"grid"`` (the full grid, its ``instances`` left
    out), ``"run"``, ``"step"``, ``"data"``, ``"split"``, ``"images"}``. With ``out``
    (``clutterkit predict R --out P`` on a GR-ConvNet run) it also writes, claimed through
    :mod:`clutterkit.outdir` (kind ``grasp-predictions``), ``P/grasps.json`` (the
    :func:`grasp_predictions`, the rectangle metric's input format) and ``P/metrics.json``
    (this dict, with the per-instance records)."""
    model, ckpt = load_run(run, checkpoint)
    return evaluate_grasp_model(model, ckpt["meta"], data, split, device,
                                record={"run": str(run), "step": int(ckpt["step"])},
                                inputs=[run], max_images=max_images, out=out,
                                overwrite=overwrite)


def evaluate_grasp_model(model, meta: dict, data: str | Path | None, split: str, device: str,
                         *, record: dict, inputs: list, max_images: int = 0,
                         out: str | Path | None = None, overwrite: bool = False) -> dict:
    """:func:`evaluate_run` of a model already loaded (a GraspModel, or an ONNX session in its
    contract: :class:`clutterkit.train.onnx_predict.OnnxGrasper`): ``meta`` holds the run's
    ``input`` and ``data``; ``record`` (``run``, ``step``, …) goes into the result;
    ``inputs``: paths ``out`` must not be or hold."""
    from clutterkit.train.dist import resolve_device  # start-up: defers torch
    from clutterkit.train.grasp_data import GraspDataset  # start-up: defers torch, pycocotools

    root = data if data is not None else meta["data"]
    dev = resolve_device(device)
    dataset = GraspDataset(root, split, input_kind=meta["input"],
                           width_scale=model.config.width_scale)
    if out is not None:
        check_dir(Path(out), PREDICT_KIND, owned=PREDICT_OWNED, overwrite=overwrite,
                  inputs=[*inputs, root])
    predictions, truth = grasp_predictions(model.to(dev), dataset, dev, max_images)
    grid = rectangle_metric_grid(predictions, truth)
    result = {"rectangle_accuracy": accuracy_at(grid),
              "grid": {k: v for k, v in grid.items() if k != "instances"},
              **record, "data": str(root), "split": split,
              "images": len(dataset.images[: max_images or None])}
    if out is not None:
        claim = claim_dir(Path(out), PREDICT_KIND, owned=PREDICT_OWNED, overwrite=overwrite,
                          inputs=[*inputs, root])
        try:
            atomic_write_json(Path(out) / "grasps.json", predictions)
            atomic_write_json(Path(out) / "metrics.json",
                              {**result, "instances": grid["instances"]})
        finally:
            claim.release()
    return result


class GRConvGrasper:
    """``sim grasp --grasper RUN``: a trained GR-ConvNet (engine run folder) proposing grasps
    inside a mask of the simulated camera's image."""

    def __init__(self, run: str | Path, checkpoint: str = "auto"):
        import torch  # start-up: defers torch

        torch.set_num_threads(1)  # one image at a time on a shared CPU
        self.model, ckpt = load_run(run, checkpoint)
        self.kind = self.model.input_spec.kind
        if self.kind not in INPUTS:
            raise UserError(f"--grasper {run}: trained on --input {self.kind}, which the "
                            f"simulated camera cannot give ({', '.join(INPUTS)})")
        grasps = ((ckpt.get("meta") or {}).get("grasps") or {})
        self.jaw_size = float(grasps.get("jaw_size", 0.02))

    def rects(self, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, fx: float,
              count: int = 5) -> list[tuple[list[float], float]]:
        """Up to ``count`` (rect, quality) inside ``mask`` (H, W bool) on this camera image:
        ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float metres; ``fx`` px."""
        import torch  # start-up: defers torch

        from clutterkit.train.data import frame_input  # start-up: defers torch, pycocotools

        array = frame_input(self.kind, rgb, depth)
        with torch.no_grad():
            out = self.model([torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1)))])
        maps = {k: v.numpy() for k, v in out[0].items()}
        return predict_rects(maps, mask, depth, fx, self.jaw_size, count,
                             self.model.config.width_scale)
