"""Model input kinds: which of a dataset's channels a model reads. The one definition, used by
the training data, the models' input specs, the sim's detector and grasper and the recipes.

- ``rgb``: ``images/`` (3 channels);
- ``fused``: ``fused/``, the F-RGBD early fusion of colour and depth (3 channels, seed 000);
- ``depth``: ``depth/`` (1 channel, uint16 mm, normalised per image);
- ``rgbd``: ``images/`` then ``depth/`` (4 channels).
"""

from __future__ import annotations

from typing import Literal, get_args

from clutterkit.errors import UserError

InputKind = Literal["rgb", "fused", "depth", "rgbd"]
"""An input kind (module docstring)."""
INPUT_KINDS: tuple[str, ...] = get_args(InputKind)
"""Every input kind, in the order ``--help`` lists them."""


def check_kind(kind: str, what: str = "--input") -> str:
    """``kind`` when it is an input kind; else UserError in one line naming them all."""
    if kind not in INPUT_KINDS:
        raise UserError(f"{what} {kind!r}: expected one of {', '.join(INPUT_KINDS)}")
    return kind


def uses_colour(kind: str) -> bool:
    """Whether ``kind`` reads the colour image (``images/``): rgb, rgbd."""
    return kind in ("rgb", "rgbd")


def uses_depth(kind: str) -> bool:
    """Whether ``kind`` reads the depth image as a channel of its own: depth, rgbd."""
    return kind in ("depth", "rgbd")


def dataset_channels(kind: str) -> list[str]:
    """Dataset channels (``"fused"``, ``"depth"``) ``kind`` needs besides ``images/``."""
    return ["fused"] if kind == "fused" else (["depth"] if uses_depth(kind) else [])
