"""Model builders: plain functions collected in one dict, no registry, no import side effects.

The contract every model module ``clutterkit.train.models.<name>`` follows (Mask R-CNN here,
YOLACT++ and the AdaptIS-like model beside it):

- ``Config``: a dataclass of the model's parameters, every field defaulted, one doc line per
  field. The engine nests it as ``TrainConfig.model`` (see
  :func:`clutterkit.train.engine.train_config_class`), so ``--set model.<field>=v`` and the
  ``model:`` section of a ``configs/train/*.yaml`` file reach it.
- ``build(num_classes: int, in_channels: int, config: Config | dict | None) -> nn.Module``:
  ``num_classes`` counts the background (thing categories + 1; labels 1..K are the dataset's
  thing categories in id order, 0 is background); ``in_channels`` is 3 (rgb, fused), 1
  (depth) or 4 (rgbd); a dict config is checked field by field, ``None`` means defaults.
- The module: torchvision's detection contract. Train mode:
  ``model(images: list[Tensor (C, H, W) float in [0, 1]], targets: list[dict]) -> dict[str,
  Tensor]`` of scalar losses (the engine sums them). Eval mode: ``model(images) ->
  list[{"boxes": (N, 4) xyxy float pixels of the input, "labels": (N,) int64 1..K,
  "scores": (N,) float, "masks": (N, 1, H, W) or (N, H, W) float probabilities}]``.
  The model normalises its inputs itself (mean/std inside, like torchvision's transform).
- Optional ``load_weights(model, path) -> dict`` for ``--weights FILE``.

``BUILDERS[name]`` is ``build`` of that module behind a lazy import; ``model_module(name)``
gives the module (for its ``Config``). To add a model, add one line to ``MODELS``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from torch import nn

from clutterkit.errors import UserError

MODELS = {
    "maskrcnn": "clutterkit.train.models.maskrcnn",
    "yolact": "clutterkit.train.models.yolact",
    "adaptis": "clutterkit.train.models.adaptis",
}
"""Model name → module path (each module follows the contract above)."""


def model_module(name: str) -> ModuleType:
    """The module of model ``name``; UserError naming the known models otherwise."""
    if name not in MODELS:
        raise UserError(f"unknown model {name!r} (known: {', '.join(sorted(MODELS))})")
    return importlib.import_module(MODELS[name])


def _lazy_builder(name: str) -> Callable[..., nn.Module]:
    def builder(num_classes: int, in_channels: int = 3, config=None) -> nn.Module:
        return model_module(name).build(num_classes, in_channels, config)

    builder.__name__ = f"build_{name}"
    builder.__doc__ = f"Build model {name!r}: see {MODELS[name]}.build."
    return builder


BUILDERS: dict[str, Callable[..., nn.Module]] = {name: _lazy_builder(name) for name in MODELS}
"""Model name → ``build(num_classes, in_channels, config) -> nn.Module`` (lazy import)."""


def model_config(cls: type, config: object) -> object:
    """The model config ``cls`` from itself, a dict of its fields (checked; errors name the
    key ``model.<field>``) or None (defaults); checked by its ``check()`` when it has one.
    Every model's ``as_config`` is this."""
    from clutterkit.config import build as build_config

    if isinstance(config, dict):
        return build_config(cls, config, prefix="model.")  # build checks the instance
    if config is None:
        config = cls()
    elif not isinstance(config, cls):
        raise TypeError(f"expected {cls.__name__}, dict or None, got {type(config).__name__}")
    check = getattr(config, "check", None)
    if callable(check):
        check()
    return config


def load_torch_file(path, what: str, *, weights_only: bool):
    """``torch.load`` a file on CPU; UserError ``"<what> <path>: ..."`` when it is missing or
    not a readable torch file. ``weights_only``: tensors and plain containers only."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} {path}: no such file")
    try:
        return torch.load(path, map_location="cpu", weights_only=weights_only)
    except Exception as err:  # torch raises several types for bad files
        raise UserError(f"{what} {path}: not a readable torch file ({err})") from None


def read_state_dict(path) -> dict:
    """The tensors of a checkpoint file, for a model's ``load_weights``.

    Accepts a plain state dict (torchvision's ``.pth``), ``{"model": state_dict}`` (clutterkit
    runs, torchvision's reference scripts) or ``{"state_dict": ...}``; a ``module.`` prefix
    (DDP) is stripped and non-tensor entries dropped. UserError names the file when it is
    missing, unreadable or holds no state dict.
    """
    import torch

    blob = load_torch_file(path, "--weights", weights_only=True)
    state = blob
    if isinstance(blob, dict):
        for key in ("model", "state_dict"):
            if isinstance(blob.get(key), dict):
                state = blob[key]
                break
    if not isinstance(state, dict):
        raise UserError(f"--weights {path}: no state dict found (expected a dict of tensors)")
    return {k.removeprefix("module."): v for k, v in state.items() if torch.is_tensor(v)}
