"""Model builders: plain functions of imported modules, collected in one dict.

The contract every model module ``clutterkit.train.models.<name>`` follows (Mask R-CNN,
YOLACT++ and the AdaptIS-like model):

- ``Config``: a dataclass of the model's parameters, every field defaulted, one doc line per
  field. The engine nests it as ``TrainConfig.model`` (see
  :func:`clutterkit.train.engine.train_config_class`), so ``--set model.<field>=v`` and the
  ``model:`` section of a ``configs/train/*.yaml`` file reach it. Every model has
  ``backbone_weights`` (torchvision enum name or FILE) and ``weights`` (a checkpoint FILE;
  Mask R-CNN also ``COCO_V1``).
- ``build(num_classes: int, input_spec: InputSpec, config: Config | dict | None) ->
  nn.Module``: ``num_classes`` counts the background (thing categories + 1; labels 1..K are
  the dataset's thing categories in id order, 0 is background); ``input_spec`` is the
  dataset's :class:`~clutterkit.train.data.InputSpec` (channels, mean, std: the model
  normalises with it and keeps it as ``model.input_spec``); a dict config is checked field by
  field, ``None`` means defaults. Backbones come from :mod:`clutterkit.train.models.backbone`.
- The module: torchvision's detection contract. Train mode:
  ``model(images: list[Tensor (C, H, W) float in [0, 1]], targets: list[dict]) -> dict[str,
  Tensor]`` of scalar losses (the engine sums them). Eval mode: ``model(images) ->
  list[{"boxes": (N, 4) xyxy float pixels of the input, "labels": (N,) int64 1..K,
  "scores": (N,) float, "masks": (N, 1, H, W) or (N, H, W) float probabilities}]``.

GR-ConvNet (``grconvnet``, task ``grasp``) follows the same ``Config`` / ``build`` contract
but is no detector: its samples' targets are the four dense grasp maps of
:mod:`clutterkit.train.grasp_data`, train mode returns its loss dict and eval mode the maps
(:class:`clutterkit.train.models.grconvnet.GraspModel`); the engine validates it with the
rectangle metric instead of mask AP.

``MODELS[name]`` is a :class:`ModelInfo` (builder, config class, predict defaults);
``BUILDERS[name]`` its builder. To add a model, import its module, add it to ``_MODULES``
and give it a row in :data:`clutterkit.train.model_list.MODEL_TABLE` (name, task, help).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

from torch import nn

from clutterkit.errors import UserError
from clutterkit.train.model_list import MODEL_TABLE
from clutterkit.train.models import adaptis, grconvnet, maskrcnn, yolact
from clutterkit.train.models.backbone import is_file_source, weights_enum
from clutterkit.train.models.common import load_torch_file, model_config, read_state_dict

__all__ = ["BUILDERS", "MODELS", "ModelInfo", "load_torch_file", "model_config", "model_info",
           "model_module", "pretrained_weights", "read_state_dict"]


@dataclass(frozen=True)
class ModelInfo:
    """What the engine and ``predict`` need to know about one model."""

    module: ModuleType
    """The model's module (its ``Config``, ``build``, ``load_weights``)."""
    build: Callable[..., nn.Module]
    """``build(num_classes, input_spec, config) -> nn.Module`` (the contract above)."""
    config_class: type
    """The model's ``Config`` dataclass (``TrainConfig.model``)."""
    panoptic_threshold: float
    """``clutterkit predict``'s default panoptic threshold: detections scoring below it are not
    painted into the panoptic PNG (0 for a model whose masks are already selected and never
    overlap)."""
    task: str = "segmentation"
    """``segmentation`` (COCO samples, mask AP validation) or ``grasp`` (dense grasp maps of
    :mod:`clutterkit.train.grasp_data`, rectangle-metric validation)."""


_MODULES = {"maskrcnn": maskrcnn, "yolact": yolact, "adaptis": adaptis, "grconvnet": grconvnet}
if set(_MODULES) != set(MODEL_TABLE):
    raise ImportError(f"clutterkit.train.model_list names {sorted(MODEL_TABLE)}, the model "
                      f"modules are {sorted(_MODULES)}: keep them one set")
MODELS: dict[str, ModelInfo] = {
    name: ModelInfo(_MODULES[name], _MODULES[name].build, _MODULES[name].Config,
                    getattr(_MODULES[name], "PANOPTIC_THRESHOLD", 0.0), task=task)
    for name, (task, _help) in MODEL_TABLE.items()}
"""Model name → :class:`ModelInfo`."""

BUILDERS: dict[str, Callable[..., nn.Module]] = {name: info.build for name, info in MODELS.items()}
"""Model name → ``build(num_classes, input_spec, config) -> nn.Module``."""


def model_info(name: str) -> ModelInfo:
    """The :class:`ModelInfo` of model ``name``; UserError naming the known models otherwise."""
    if name not in MODELS:
        raise UserError(f"unknown model {name!r} (known: {', '.join(sorted(MODELS))})")
    return MODELS[name]


def model_module(name: str) -> ModuleType:
    """The module of model ``name`` (its ``Config``); UserError naming the known models."""
    return model_info(name).module


def pretrained_weights(name: str, config) -> list[tuple[str, object]]:
    """The torchvision weights that model ``name``'s ``config`` (its ``Config``) names by enum:
    ``[(setting, weights enum member)]`` for ``model.weights`` (Mask R-CNN's ``COCO_V1``…)
    and ``model.backbone_weights`` (``IMAGENET1K_V1``…). FILE sources are left out (they are
    read when the model is built). UserError for a name the enum lacks."""
    found = []
    weights = getattr(config, "weights", None)
    if name == "maskrcnn" and weights and not is_file_source(weights):
        network = maskrcnn.COCO_MODELS[config.variant]
        found.append(("model.weights", weights_enum(network, weights, what="model.weights")))
    backbone = getattr(config, "backbone_weights", None)
    if backbone and not is_file_source(backbone):
        found.append(("model.backbone_weights",
                      weights_enum(config.backbone, backbone, what="model.backbone_weights")))
    return found
