"""Pieces every model module shares: its config from a dict, torch files, checkpoint loading."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from clutterkit.config import build as build_config
from clutterkit.errors import UserError


def model_config(cls: type, config: object) -> object:
    """The model config ``cls`` from itself, a dict of its fields (checked; errors name the
    key ``model.<field>``) or None (defaults); checked by its ``check()`` when it has one.
    Every model's ``as_config`` is this."""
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
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} {path}: no such file")
    try:
        return torch.load(path, map_location="cpu", weights_only=weights_only)
    except Exception as err:  # torch raises several types for bad files
        raise UserError(f"{what} {path}: not a readable torch file ({err})") from None


def read_state_dict(path, what: str = "--weights") -> dict:
    """The tensors of a checkpoint file, for a model's ``load_weights``.

    Accepts a plain state dict (torchvision's ``.pth``), ``{"model": state_dict}`` (clutterkit
    runs, torchvision's reference scripts) or ``{"state_dict": ...}``; a ``module.`` prefix
    (DDP) is stripped and non-tensor entries dropped. UserError names ``what`` and the file
    when it is missing, unreadable or holds no state dict.
    """
    blob = load_torch_file(path, what, weights_only=True)
    state = blob
    if isinstance(blob, dict):
        for key in ("model", "state_dict"):
            if isinstance(blob.get(key), dict):
                state = blob[key]
                break
    if not isinstance(state, dict):
        raise UserError(f"{what} {path}: no state dict found (expected a dict of tensors)")
    return {k.removeprefix("module."): v for k, v in state.items() if torch.is_tensor(v)}


def adapt_conv_weight(weight: Tensor, in_channels: int, colour_channels: int) -> Tensor:
    """A first-conv weight for ``in_channels`` inputs from a pretrained RGB one.

    ``weight``: float (O, 3, k, k) of the colour filters. The first ``min(colour_channels, 3)``
    input channels copy them; every other channel gets their mean over the colour channels
    (depth or any extra channel starts as a grey-level detector). Returns (O, in_channels, k, k).
    """
    out = weight.new_empty((weight.shape[0], in_channels, *weight.shape[2:]))
    shared = min(colour_channels, weight.shape[1], in_channels)
    out[:, :shared] = weight[:, :shared]
    if in_channels > shared:
        out[:, shared:] = weight.mean(dim=1, keepdim=True)
    return out


def load_matching(model: nn.Module, state: dict, *, source: str, colour_channels: int) -> dict:
    """Load the tensors of ``state`` whose name and shape match ``model``; the rest stays as
    built (class-specific heads of another class count stay freshly initialised).

    A 4-D weight that differs only in having 3 input channels (a pretrained first conv) is
    adapted to the model's channel count by
    :func:`adapt_conv_weight` with ``colour_channels``.
    Returns ``{"loaded": n, "reinitialised": [model keys of another shape], "missing": [model
    keys the file lacks]}``; UserError naming ``source`` when nothing matches.
    """
    own = model.state_dict()
    usable, reinit = {}, []
    for key, value in state.items():
        if key not in own:
            continue
        target = own[key]
        if value.shape == target.shape:
            usable[key] = value
        elif (value.ndim == 4 and target.ndim == 4 and value.shape[1] == 3
              and value.shape[0] == target.shape[0] and value.shape[2:] == target.shape[2:]):
            usable[key] = adapt_conv_weight(value, target.shape[1], colour_channels)
        else:
            reinit.append(key)
    if not usable:
        raise UserError(f"{source}: no parameter matches this {type(model).__name__} "
                        "(same model, backbone and settings?)")
    result = model.load_state_dict(usable, strict=False)
    return {"loaded": len(usable), "reinitialised": reinit, "missing": list(result.missing_keys)}
