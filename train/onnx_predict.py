"""``clutterkit predict M.onnx --data D --split test --out P``: an exported run on onnxruntime.

``M.onnx`` is a file of ``clutterkit export onnx`` (:mod:`clutterkit.train.onnx_export`:
its graph, inputs, outputs and metadata). Prediction is ``predict``'s own: the same dataset
reading and resizing (:class:`clutterkit.train.data.SegmentationDataset` at the metadata's
``input_kind`` and ``input_size``), the same loop, thresholds, result and panoptic writing and
timing (:func:`clutterkit.train.predict.predict_source`), the same folder (results.json,
panoptic/, panoptic.json, timing.json, predict.json); only the forward pass is an
onnxruntime session (:class:`OnnxDetector`) instead of the torch model. A GR-ConvNet file
writes grasps.json and metrics.json with the rectangle metric, as its run does
(:func:`clutterkit.train.grconv.evaluate_grasp_model`).

timing.json adds ``runtime`` (onnxruntime version) and ``provider`` (the execution provider).
The session uses as many intra-op threads as torch (``torch.get_num_threads()``), so the two
paths compare at one thread count. predict.json names the file (``onnx``) and the
checkpoint, run and step it was exported from.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from clutterkit.errors import UserError
from clutterkit.train.data import InputSpec
from clutterkit.train.onnx_export import ONNX_FORMAT, require_onnx
from clutterkit.train.predict import PredictSource, predict_source


class OnnxDetector:
    """An onnxruntime session in torchvision's eval contract, so ``predict``'s loop runs it as
    it runs a torch model: ``detector([image (C, H, W) float32 in [0, 1]])`` → ``[{"boxes"
    (N, 4) xyxy input pixels, "labels" (N,) int64, "scores" (N,), "masks" (N, 1, H, W)}]``
    as CPU torch tensors. ``eval()`` and ``to(device)`` do nothing (the session holds its
    own device); one session call per image (the graph's batch is 1)."""

    def __init__(self, session, output_names: list[str]):
        self.session = session
        self.output_names = output_names
        self.input_name = session.get_inputs()[0].name

    def eval(self) -> OnnxDetector:
        """No-op (the graph is an inference graph)."""
        return self

    def to(self, device) -> OnnxDetector:
        """No-op: inputs are copied to the session's provider by onnxruntime."""
        return self

    def run(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """One image (C, H, W) float → ``{output name: CPU tensor}`` as the graph returns it."""
        array = np.ascontiguousarray(image.detach().cpu().numpy()[None], dtype=np.float32)
        outputs = self.session.run(self.output_names, {self.input_name: array})
        return {k: torch.from_numpy(v) for k, v in zip(self.output_names, outputs, strict=True)}

    def __call__(self, images: list[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        return [self.run(image) for image in images]


class OnnxGrasper(OnnxDetector):
    """A GR-ConvNet graph in :class:`~clutterkit.train.models.grconvnet.GraspModel`'s eval
    contract: ``grasper([image (C, H, W)])`` → ``[{"quality", "cos", "sin", "width"}]``, each
    (H, W) float32; ``config.width_scale`` and ``input_spec`` as the model has them."""

    def __init__(self, session, output_names: list[str], input_spec: InputSpec,
                 width_scale: float):
        super().__init__(session, output_names)
        self.input_spec = input_spec
        self.config = SimpleNamespace(width_scale=float(width_scale))

    def __call__(self, images: list[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        return [{k: v[0, 0] for k, v in self.run(image).items()} for image in images]


@dataclass
class OnnxModelFile:
    """An opened ``clutterkit export onnx`` file: its ``path``, onnxruntime ``session``,
    ``props`` (metadata, str values), ``meta`` (the checkpoint-meta fields predict reads),
    ``provider`` (execution provider) and ``runtime`` (``onnxruntime X.Y``)."""

    path: Path
    session: object
    props: dict[str, str]
    meta: dict
    provider: str
    runtime: str

    @property
    def task(self) -> str:
        """``segmentation`` or ``grasp``."""
        return self.meta["task"]

    @property
    def input_spec(self) -> InputSpec:
        """The input spec the graph normalises with (from the metadata)."""
        p = self.props
        return InputSpec.from_dict({"kind": p["input_kind"],
                                    "channels": json.loads(p["input_channels"]),
                                    "mean": json.loads(p["input_mean"]),
                                    "std": json.loads(p["input_std"]),
                                    "colour_channels": int(p["input_colour_channels"])})

    def record(self) -> dict:
        """predict.json's fields naming this file and what it was exported from."""
        step = self.props.get("step")
        return {"onnx": str(self.path), "checkpoint": self.props.get("checkpoint"),
                "run": self.props.get("run"),
                "step": int(step) if step and step.lstrip("-").isdigit() else None}

    def source(self) -> PredictSource:
        """The :class:`~clutterkit.train.predict.PredictSource` of a detector file."""
        outputs = [o.name for o in self.session.get_outputs()]
        return PredictSource(load=lambda: OnnxDetector(self.session, outputs), meta=self.meta,
                             score_threshold=float(self.props.get("score_threshold", 0.0)),
                             device=torch.device("cpu"), record=self.record(),
                             inputs=[self.path], amp=False, timing=self.timing())

    def timing(self) -> dict:
        """timing.json's extra fields: runtime, provider, device."""
        cuda = self.provider == "CUDAExecutionProvider"
        return {"runtime": self.runtime, "provider": self.provider,
                "device": "cuda" if cuda else "cpu"}


def _providers(ort, device: str) -> list[str]:
    """onnxruntime execution providers for ``--device`` cpu|cuda|auto."""
    available = ort.get_available_providers()
    cuda = "CUDAExecutionProvider" in available
    if device == "cuda" and not cuda:
        raise UserError("--device cuda: this onnxruntime has no CUDAExecutionProvider "
                        "(install onnxruntime-gpu, or use --device cpu)")
    if device not in ("cpu", "cuda", "auto"):
        raise UserError(f"--device {device}: expected cpu, cuda or auto")
    return (["CUDAExecutionProvider"] if cuda and device != "cpu" else []) + \
        ["CPUExecutionProvider"]


def _meta(path: Path, props: dict[str, str]) -> dict:
    """The checkpoint-meta fields ``predict`` reads, from a file's metadata props."""
    if props.get("clutterkit_format") != ONNX_FORMAT:
        raise UserError(f"{path}: not a clutterkit ONNX file (no clutterkit_format="
                        f"{ONNX_FORMAT!r} in its metadata); make one with `clutterkit export "
                        "onnx`")
    try:
        return {"model_name": props["model"], "task": props.get("task", "segmentation"),
                "input": props["input_kind"], "input_size": int(props["input_size"]),
                "categories": json.loads(props["categories"]),
                "crop_size": json.loads(props.get("crop_size", "null")),
                "data": props.get("data") or None,
                "grasps": json.loads(props.get("grasps", "{}"))}
    except (KeyError, ValueError) as err:
        raise UserError(f"{path}: damaged clutterkit metadata ({err})") from None


def open_onnx(path: str | Path, device: str = "auto") -> OnnxModelFile:
    """Open an exported file with onnxruntime on ``device`` (cpu|cuda|auto: CUDA when the
    installed onnxruntime has it). UserError (one line) when onnxruntime is missing (the
    ``clutterkit[onnx]`` extra), the file is missing or unreadable, or not clutterkit's."""
    path = Path(path)
    ort = require_onnx("onnxruntime")
    if not path.is_file():
        raise UserError(f"{path}: no such ONNX file (make one with `clutterkit export onnx`)")
    options = ort.SessionOptions()
    options.log_severity_level = 3  # errors only: not the per-node shape notes
    options.intra_op_num_threads = torch.get_num_threads()
    providers = _providers(ort, device)
    try:
        session = ort.InferenceSession(str(path), options, providers=providers)
    except Exception as err:  # onnxruntime raises its own Fail/InvalidProtobuf types
        raise UserError(f"{path}: not a readable ONNX model "
                        f"({str(err).splitlines()[0][:200]})") from None
    props = dict(session.get_modelmeta().custom_metadata_map)
    return OnnxModelFile(path, session, props, _meta(path, props),
                         session.get_providers()[0], f"onnxruntime {ort.__version__}")


def predict_onnx(path: str | Path | OnnxModelFile, data: str | Path | None, split: str,
                 out: str | Path, *, device: str = "auto", score_threshold: float | None = None,
                 panoptic_threshold: float | None = None, overwrite: bool = False,
                 max_images: int = 0, progress: bool = False, ap: bool = False) -> dict:
    """:func:`clutterkit.train.predict.predict_run` of an exported detector file (a path, or
    one :func:`open_onnx` opened; ``device`` applies to a path): the same folder, arguments
    and return (``data`` defaults to the dataset the run trained on)."""
    model_file = path if isinstance(path, OnnxModelFile) else open_onnx(path, device)
    if model_file.task != "segmentation":
        raise UserError(f"{model_file.path}: a {model_file.meta['model_name']} file (task "
                        f"{model_file.task}), not a detector; score it with "
                        "evaluate_onnx_grasps")
    return predict_source(model_file.source(), data, split, out,
                          score_threshold=score_threshold,
                          panoptic_threshold=panoptic_threshold, overwrite=overwrite,
                          max_images=max_images, progress=progress, ap=ap)


def evaluate_onnx_grasps(model_file: OnnxModelFile, data: str | Path | None, split: str, *,
                         max_images: int = 0, out: str | Path | None = None,
                         overwrite: bool = False) -> dict:
    """:func:`clutterkit.train.grconv.evaluate_run` of an exported GR-ConvNet file: the
    rectangle metric of its top-1 rectangles on ``split`` (and, with ``out``, grasps.json and
    metrics.json), the same dict."""
    # start-up: defers numpy, torch, cv2, pycocotools
    from clutterkit.train.grconv import evaluate_grasp_model

    if data is None and not model_file.meta["data"]:
        raise UserError("--data: not given and the ONNX file records no dataset")
    outputs = [o.name for o in model_file.session.get_outputs()]
    grasps = model_file.meta["grasps"]
    grasper = OnnxGrasper(model_file.session, outputs, model_file.input_spec,
                          float(grasps.get("width_scale", 112.0)))
    return evaluate_grasp_model(grasper, model_file.meta, data, split, "cpu",
                                record=model_file.record(), inputs=[model_file.path],
                                max_images=max_images, out=out, overwrite=overwrite)
