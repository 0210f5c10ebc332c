"""``clutterkit export onnx R --out M.onnx``: a trained run as one ONNX file (issue 29).

The file is one graph at batch 1, exported with torch's TorchScript exporter
(``torch.onnx.export(..., dynamo=False)``, opset :data:`OPSET`; the dynamo exporter stops in
torchvision's ``batched_nms`` on a data-dependent guard), that onnxruntime runs without
torch. ``clutterkit predict M.onnx --data D --split test --out P``
(:mod:`clutterkit.train.onnx_predict`) runs it with predict's own pre- and post-processing.

Input ``image``: float32 (1, C, H, W), NCHW, values in [0, 1] exactly as
:func:`clutterkit.train.data.to_input` makes them (the channels of the input kind, in the
order of metadata ``input_channels``): **not normalised** — the graph applies ``(x − mean) /
std`` per channel itself, with the ``input_mean`` / ``input_std`` of the metadata, as the
torch model does. H and W are dynamic. ``clutterkit predict`` resizes each stored image to
``input_size``² (bilinear, aspect not kept; 0 = the stored size) before feeding it, as for
the checkpoint; YOLACT++ resizes again inside the graph to its own ``model.input_size``.

Outputs, detectors (``maskrcnn``, ``yolact``): ``boxes`` float32 (N, 4) xyxy in pixels of the
graph's input image (x right, y down, x2/y2 the far edges), ``labels`` int64 (N,) in 1..K
(metadata ``label_to_category`` maps them to the dataset's category ids), ``scores`` float32
(N,), ``masks`` float32 (N, 1, H, W) probabilities in [0, 1] (> 0.5 = the instance), N ≤ the
model's cap. GR-ConvNet (``grconvnet``): ``quality``, ``cos``, ``sin``, ``width`` float32
(1, 1, H, W): grasp quality, cos 2θ, sin 2θ and the opening in units of ``width_scale`` px.

Metadata (``metadata_props``, string values, JSON where structured): :func:`onnx_metadata`.

Exportable: Mask R-CNN (torchvision's own tracing path), YOLACT++ without DCN (the graph
reproduces ``Yolact._detect`` with fixed-shape candidate lists: :class:`YolactGraph`) and
GR-ConvNet. Refused in one line: YOLACT++ with DCN (torchvision's ``deform_conv2d`` has no
ONNX export), the AdaptIS-like model (its inference is a loop over point proposals whose
count and order depend on the masks found so far).

Every check (run, checkpoint, model, ``--input-size``, ``--out``) runs before ``--out`` is
claimed (:func:`clutterkit.outdir.claim_file`); the file is written atomically.
"""

from __future__ import annotations

import inspect
import io
import json
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.ops import batched_nms

from clutterkit import __version__
from clutterkit.errors import UserError
from clutterkit.outdir import atomic_write_bytes, claim_file
from clutterkit.progress import ProgressBar
from clutterkit.train.checkpoint import load_checkpoint
from clutterkit.train.data import checkpoint_input_spec
from clutterkit.train.models.grconvnet import MAPS
from clutterkit.train.models.yolact_boxes import crop_masks, decode_boxes, fast_nms_matrix
from clutterkit.train.predict import (
    default_score_threshold,
    model_from_checkpoint,
    resolve_checkpoint,
)

ONNX_FORMAT = "clutterkit-onnx/1"
"""Metadata ``clutterkit_format`` of the files this module writes."""
OPSET = 17
"""ONNX opset of the exported graphs (RoIAlign's ``aligned`` needs 16)."""
INSTALL_HINT = "pip install 'clutterkit[onnx]'"
"""How to get onnx and onnxruntime."""
EXPORTABLE = ("maskrcnn", "yolact", "grconvnet")
"""Models :func:`export_run` writes."""
DETECTION_OUTPUTS = ("boxes", "labels", "scores", "masks")
"""Output names of a detector graph, in order."""
TRACE_SIZE = 128
"""Side of the example image traced when the graph's ``input_size`` is 0 (whole images)."""


def require_onnx(*names: str):
    """The modules ``names`` (default ``onnx``; ``onnxruntime``), one module for one name, else
    a tuple; UserError naming the ``clutterkit[onnx]`` extra when one is not installed."""
    modules, missing = [], []
    for name in names or ("onnx",):
        try:
            if name == "onnx":
                import onnx as module  # start-up: defers onnx
            else:
                import onnxruntime as module  # start-up: defers onnxruntime
        except ImportError:
            missing.append(name)
            continue
        modules.append(module)
    if missing:
        raise UserError(f"{' and '.join(missing)} not installed: ONNX export and inference "
                        f"need the onnx extra ({INSTALL_HINT})")
    return modules[0] if len(modules) == 1 else tuple(modules)


# ----------------------------------------------------------------------------- graphs


class MaskRCNNGraph(nn.Module):
    """torchvision's Mask R-CNN as a tensor graph: ``image`` (1, C, H, W) float in [0, 1] →
    (boxes (N, 4), labels (N,), scores (N,), masks (N, 1, H, W)), the model's own eval output."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        out = self.model([image[0]])[0]
        return tuple(out[k] for k in DETECTION_OUTPUTS)


class YolactGraph(nn.Module):
    """YOLACT++ (no DCN) inference as a traceable graph, equal to ``Yolact.forward`` in eval
    (less its ``class_scores`` output).

    ``Yolact._detect`` first keeps the anchors whose best class score passes
    ``score_threshold`` (a data-dependent count) and then takes each class's ``top_k``
    of them. Here every anchor stays and the others' scores become −1, so each class's
    ``min(top_k, A)`` best form a fixed-shape (C, k) list whose valid entries (score ≥ 0)
    are the same candidates, in the same order, ahead of the invalid ones; Fast NMS on it keeps
    the same boxes. The anchors (A, 4) cxcywh are fixed by ``model.cfg.input_size`` and
    computed once here. ``image`` (1, C, H, W) float in [0, 1] → (boxes (N, 4) xyxy pixels of
    the image, labels (N,) int64 1..K, scores (N,), masks (N, 1, H, W) in [0, 1]).
    """

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        size = model.cfg.input_size
        with torch.no_grad():
            x = torch.zeros(1, model.in_channels, size, size)
            levels = list(model.backbone(x).values())
            proto_hw = tuple(model.protonet(levels[0]).shape[-2:])
            anchors = model._anchors(levels).clone()
        self.register_buffer("anchors", anchors, persistent=False)
        self.proto_hw = proto_hw

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        m = self.model
        size = m.cfg.input_size
        x = m.normalize(F.interpolate(image.float(), size=(size, size), mode="bilinear",
                                      align_corners=False))
        levels = list(m.backbone(x).values())
        protos = m.protonet(levels[0])
        offsets, logits, coefs = m.head(levels)
        return self.detect(image, protos[0], offsets[0], logits[0], coefs[0])

    def _candidates(self, boxes: Tensor, probs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Per-class suppression on all anchors: boxes (A, 4) xyxy, probs (A, C) → kept
        (anchor index, class 0..C−1, score), at most ``max_detections``, best first."""
        cfg = self.model.cfg
        candidate = probs.max(1).values > cfg.score_threshold
        masked = torch.where(candidate[:, None], probs, torch.full_like(probs, -1.0)).t()
        scores, idx = masked.topk(min(cfg.top_k, self.anchors.shape[0]), dim=1)  # C×k
        classes = torch.arange(probs.shape[1], device=probs.device)[:, None].expand_as(idx)
        keep = scores >= 0
        if cfg.second_threshold:
            keep = keep & (scores > cfg.score_threshold)
        if cfg.nms == "fast":
            keep = keep & fast_nms_matrix(boxes[idx], cfg.nms_iou)
            idx, classes, scores = idx[keep], classes[keep], scores[keep]
        else:
            idx, classes, scores = idx[keep], classes[keep], scores[keep]
            kept = batched_nms(boxes[idx], scores, classes, cfg.nms_iou)
            idx, classes, scores = idx[kept], classes[kept], scores[kept]
        top = scores.argsort(descending=True)[: cfg.max_detections]
        return idx[top], classes[top], scores[top]

    def detect(self, image: Tensor, protos: Tensor, offsets: Tensor, logits: Tensor,
               coefs: Tensor) -> tuple[Tensor, ...]:
        """One image's detections from the heads: protos (k, hp, wp), offsets (A, 4), logits
        (A, C+1), coefs (A, k) → the graph's four outputs (class doc)."""
        m = self.model
        size = m.cfg.input_size
        boxes_all = decode_boxes(offsets, self.anchors)
        idx, classes, scores = self._candidates(boxes_all, logits.softmax(-1)[:, 1:])
        boxes = boxes_all[idx]
        hp, wp = self.proto_hw
        to_proto = torch.tensor([wp, hp, wp, hp], dtype=boxes.dtype) / size
        masks = torch.sigmoid(coefs[idx] @ protos.flatten(1)).reshape(-1, hp, wp)
        masks = crop_masks(masks, boxes * to_proto)
        final = scores
        if m.mask_iou is not None:
            final = scores * m.mask_iou(masks[:, None]).gather(1, classes[:, None])[:, 0]
        order = final.argsort(descending=True)
        h, w = image.shape[-2:]
        h, w = torch.as_tensor(h, dtype=boxes.dtype), torch.as_tensor(w, dtype=boxes.dtype)
        scale = torch.stack([w, h, w, h]) / size
        limit = torch.stack([w, h, w, h])
        out_boxes = torch.minimum((boxes[order] * scale).clamp(min=0), limit)
        full = F.interpolate(masks[order][:, None], size=image.shape[-2:], mode="bilinear",
                             align_corners=False)
        return out_boxes, classes[order] + 1, final[order], full.clamp(0, 1)


class GraspGraph(nn.Module):
    """GR-ConvNet's maps as a graph: ``image`` (1, C, H, W) float in [0, 1] → quality, cos,
    sin, width, each (1, 1, H, W). The same replicate padding to multiples of 4 as
    ``GraspModel.maps``, done unconditionally (a zero pad is a no-op) so H, W stay dynamic."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        h, w = image.shape[-2:]
        x = F.pad(self.model.normalize(image), (0, (-w) % 4, 0, (-h) % 4), mode="replicate")
        maps = self.model.net(x)
        return tuple(maps[k][..., :h, :w] for k in MAPS)


def check_exportable(ckpt: dict, where: Path) -> str:
    """The model name of checkpoint ``ckpt`` (read from ``where``) when it can be exported;
    UserError saying why not otherwise (AdaptIS, YOLACT++ with DCN, an unknown model)."""
    meta = ckpt.get("meta") or {}
    name = meta.get("model_name")
    if name == "adaptis":
        raise UserError(f"{where}: the AdaptIS-like model cannot be exported to ONNX: its "
                        "inference is an iterative loop over point proposals (how many and "
                        "which depend on the masks already accepted), not one fixed graph")
    if name == "maskrcnn" and ((ckpt.get("config") or {}).get("model") or {}).get(
            "occlusion_order", False):
        raise UserError(f"{where}: a Mask R-CNN with model.occlusion_order cannot be exported "
                        "to ONNX: its roles come from a loop over the pairs of detections that "
                        "touch (how many depends on the image), not one fixed graph")
    if name not in EXPORTABLE:
        raise UserError(f"{where}: model {name!r} has no ONNX export (exportable: "
                        f"{', '.join(EXPORTABLE)})")
    if name == "yolact" and ((ckpt.get("config") or {}).get("model") or {}).get("dcn", True):
        raise UserError(f"{where}: YOLACT++ with DCN (model.dcn true) cannot be exported to "
                        "ONNX: torchvision's deform_conv2d has no ONNX operator; train with "
                        "--set model.dcn=false")
    return name


def graph_of(name: str, model: nn.Module) -> tuple[nn.Module, tuple[str, ...]]:
    """(traceable wrapper of ``model`` (eval mode), its output names) for model ``name``."""
    model.eval()
    if name == "maskrcnn":
        return MaskRCNNGraph(model).eval(), DETECTION_OUTPUTS
    if name == "yolact":
        return YolactGraph(model).eval(), DETECTION_OUTPUTS
    return GraspGraph(model).eval(), MAPS


def export_graph(graph: nn.Module, outputs: tuple[str, ...], example: Tensor) -> bytes:
    """The serialized ONNX model of ``graph`` traced on ``example`` (1, C, H, W) float:
    input ``image`` with dynamic H, W; ``outputs`` named, their first axis dynamic for
    detectors. TorchScript exporter, opset :data:`OPSET`."""
    dynamic = {"image": {2: "height", 3: "width"}}
    for name in outputs:
        dynamic[name] = {0: "detections"} if name in DETECTION_OUTPUTS else {2: "height",
                                                                             3: "width"}
    # torch < 2.5 has only the TorchScript exporter and no ``dynamo`` argument
    legacy = {"dynamo": False} if "dynamo" in inspect.signature(torch.onnx.export).parameters \
        else {}
    buffer = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the tracer's warnings about constant shapes
        torch.onnx.export(graph, (example,), buffer, opset_version=OPSET,
                          input_names=["image"], output_names=list(outputs),
                          dynamic_axes=dynamic, do_constant_folding=True, **legacy)
    return buffer.getvalue()


def onnx_metadata(ckpt: dict, ckpt_path: Path, run: Path, input_size: int) -> dict[str, str]:
    """The ``metadata_props`` of an exported run, every value a str (JSON where structured):

    ``clutterkit_format`` (:data:`ONNX_FORMAT`), ``clutterkit_version``, ``model``
    (maskrcnn|yolact|grconvnet), ``task`` (segmentation|grasp), ``input_kind`` (rgb|fused|
    depth|rgbd), ``input_channels`` (JSON list of channel names, tensor order),
    ``input_mean`` / ``input_std`` (JSON lists, [0, 1] units, applied inside the graph),
    ``input_colour_channels``, ``input_size`` (side predict resizes to; 0 = stored size),
    ``input_layout`` (words), ``categories`` (JSON list of the dataset's thing categories:
    id, name, supercategory), ``label_to_category`` (JSON {"label": category id}),
    ``num_classes``, ``score_threshold`` (the run's), ``crop_size``, ``grasps`` (JSON
    {jaw_size m, width_scale px}; GR-ConvNet), ``run``, ``checkpoint``, ``step``, ``data``
    (the training dataset), ``exporter``.
    """
    meta = ckpt.get("meta") or {}
    spec = checkpoint_input_spec(meta)
    model_cfg = (ckpt.get("config") or {}).get("model") or {}
    grasps = dict(meta.get("grasps") or {})
    if meta.get("model_name") == "grconvnet":
        grasps.setdefault("width_scale", float(model_cfg.get("width_scale", 112.0)))
    props = {
        "clutterkit_format": ONNX_FORMAT, "clutterkit_version": __version__,
        "model": meta["model_name"], "task": meta.get("task", "segmentation"),
        "input_kind": spec.kind, "input_channels": json.dumps(list(spec.channels)),
        "input_mean": json.dumps(list(spec.mean)), "input_std": json.dumps(list(spec.std)),
        "input_colour_channels": str(spec.colour_channels), "input_size": str(input_size),
        "input_layout": "image: float32 (1, C, H, W) in [0, 1], not normalised (the graph "
                        "applies (x - input_mean) / input_std); H, W dynamic",
        "categories": json.dumps([{k: c[k] for k in ("id", "name", "supercategory") if k in c}
                                  for c in meta.get("categories") or []]),
        "label_to_category": json.dumps(meta.get("label_to_category") or {}),
        "num_classes": str(meta.get("num_classes", 1)),
        "score_threshold": repr(default_score_threshold(ckpt)),
        "crop_size": json.dumps(meta.get("crop_size")), "grasps": json.dumps(grasps),
        "run": str(run.resolve()), "checkpoint": str(ckpt_path.resolve()),
        "step": str(ckpt.get("step")),
        "data": str(meta.get("data") or ""),
        "exporter": f"torch.onnx.export TorchScript (dynamo=False), opset {OPSET}, "
                    f"torch {torch.__version__}",
    }
    return props


def _graph_input_size(name: str, meta: dict, input_size: int | None) -> int:
    """The ``input_size`` recorded for the graph (module doc); UserError for a bad one."""
    if name == "grconvnet":
        if input_size:
            raise UserError(f"--input-size {input_size}: GR-ConvNet takes whole images at "
                            "their stored size (drop --input-size)")
        return 0
    if input_size is None:
        return int(meta.get("input_size") or 0)
    if input_size != 0 and input_size < 32:
        raise UserError(f"--input-size {input_size}: expected 0 (stored size) or ≥ 32 px")
    return int(input_size)


def export_run(run: str | Path, out: str | Path, *, checkpoint: str = "auto",
               input_size: int | None = None, overwrite: bool = False,
               progress: bool = False) -> dict:
    """``clutterkit export onnx``: write the ONNX file of a run's checkpoint to ``out``.

    ``checkpoint``: best|last|auto|FILE (:func:`clutterkit.train.predict.resolve_checkpoint`);
    ``input_size``: the side ``predict`` resizes images to before the graph (None = the run's
    ``input_size``; GR-ConvNet always 0, whole images). Checks first (onnx installed, a
    clutterkit run, an exportable model, ``out`` free unless ``overwrite``), then claims
    ``out``, traces and writes atomically. Returns ``{"out", "model", "step", "input_size",
    "opset", "bytes", "checkpoint"}``.
    """
    onnx = require_onnx()
    run, out = Path(run), Path(out)
    if run.is_dir() and not (run / "checkpoints").is_dir():
        raise UserError(f"{run}: not a clutterkit run folder (no checkpoints/; make one with "
                        "`clutterkit train`)")
    ckpt_path = resolve_checkpoint(run, checkpoint)
    ckpt = load_checkpoint(ckpt_path)
    name = check_exportable(ckpt, ckpt_path)
    meta = ckpt["meta"]
    size = _graph_input_size(name, meta, input_size)
    model = model_from_checkpoint(ckpt)
    graph, outputs = graph_of(name, model)
    path = claim_file(out, overwrite=overwrite, inputs=[run, ckpt_path])
    spec = checkpoint_input_spec(meta)
    example = torch.rand(1, spec.num_channels, size or TRACE_SIZE, size or TRACE_SIZE,
                         generator=torch.Generator().manual_seed(0))
    with ProgressBar("exporting", 3, enabled=progress) as bar:
        data = export_graph(graph, outputs, example)
        bar.advance()
        proto = onnx.load_from_string(data)
        onnx.checker.check_model(proto)
        for key, value in onnx_metadata(ckpt, ckpt_path, run, size).items():
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, value
        proto.producer_name, proto.producer_version = "clutterkit", __version__
        bar.advance()
        blob = proto.SerializeToString()
        atomic_write_bytes(path, blob)
        bar.advance()
    return {"out": str(path), "model": name, "step": ckpt.get("step"), "input_size": size,
            "opset": OPSET, "bytes": len(blob), "checkpoint": str(ckpt_path)}
