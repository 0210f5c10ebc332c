"""GR-ConvNet (Kumra, Joshi and Sahin, IROS 2020): a generative residual grasp network.

It maps an n-channel image to four pixel maps (quality, cos 2θ, sin 2θ, width;
:func:`clutterkit.grasp.rects.grasp_maps` makes the targets) and is one of
:data:`clutterkit.train.models.MODELS` (task ``grasp``): ``clutterkit train grconvnet`` trains
it on the engine with the dense targets of :mod:`clutterkit.train.grasp_data`.

Architecture (``../shared/notes/models.md`` §4): three conv blocks (9×9 stride 1 → C,
4×4 stride 2 → 2C, 4×4 stride 2 → 4C, each BN + ReLU), five residual blocks at 4C (two
3×3 conv + BN, ReLU between, identity skip), three transposed convs (4×4 stride 2 → 2C,
4×4 stride 2 → C, 9×9 stride 1 → C, each BN + ReLU), dropout (optional) and four 2×2
conv heads. :class:`GRConvNet` takes (N, C_in, H, W) float with H and W multiples of 4 and
returns four (N, 1, H, W) maps (quality and width are raw regressions, trained towards
[0, 1] targets). :class:`GraspModel` (what :func:`build` returns) wraps it in the engine's
contract: images (C, H, W) in [0, 1] normalised with the input spec's mean and std, any
H, W (padded to multiples of 4, the maps cropped back).

Loss (``map_loss``): ``all`` is the paper's — the mean smooth-L1 of each map over every
pixel. With ``grasp``, the cos, sin and width terms are averaged over the pixels of the
labelled grasp regions only (quality > 0 in the target), quality over every pixel. Why:
with rectangles a few percent of the image, the paper's per-pixel mean is mostly background
zeros, and smooth-L1 of errors below 1 is quadratic (gradient ∝ error), so the width head
learns the background's 0. ``width_scale``: the width target is the opening in pixels ÷
this, clipped to [0, 1] (the paper: 112 at a 224-px Cornell crop; the 320×240 sim camera sees
the openings at a median 26 px, so 112 puts the targets near 0.23). Measured on a 131-image
``synth ycb`` grasp set (isolated + piled, real meshes), 170 steps of the tiny preset at
96-px crops: ``all`` with 112 predicts widths at a median 5 % of the labelled opening (the
"collapsed width map") and scores 0 % / 4 % (test / val) on the rectangle metric; ``grasp``
with 50 predicts a median 115 % and scores 9 % / 10 %, its misses then being where the
quality peak lands (median 15 px from a labelled centre, against 9-px jaws) and the angle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import nn
from torch.nn import functional as F

from clutterkit.errors import UserError
from clutterkit.train.data import as_input_spec
from clutterkit.train.models.backbone import InputNormalizer
from clutterkit.train.models.common import model_config, read_state_dict


@dataclass
class Config:
    """GR-ConvNet's size."""

    channels: int = field(default=32, metadata={"min": 4})
    """C: width of the first block (32 is the paper's, 16 the small CPU one)."""
    dropout: float = field(default=0.1, metadata={"min": 0.0, "max": 1.0})
    """Dropout before the heads (0: none)."""
    width_scale: float = field(default=112.0, metadata={"min": 1.0})
    """Pixels of opening that a width of 1 stands for (module doc; the paper: 112)."""
    map_loss: Literal["all", "grasp"] = "all"
    """Where the cos, sin and width losses are averaged: every pixel (the paper) or the
    labelled grasp regions only (module doc)."""
    weights: str | None = None
    """Start from a checkpoint FILE (a clutterkit run's ``checkpoints/*.pt`` or a state dict)."""


class ResidualBlock(nn.Module):
    """Two 3×3 conv + BN with a ReLU between and an identity skip."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) → (N, C, H, W)."""
        y = F.relu(self.bn1(self.conv1(x)))
        return x + self.bn2(self.conv2(y))


def _block(conv: nn.Module, channels: int) -> nn.Sequential:
    return nn.Sequential(conv, nn.BatchNorm2d(channels), nn.ReLU(inplace=True))


class GRConvNet(nn.Module):
    """GR-ConvNet on ``in_channels`` inputs (module doc)."""

    def __init__(self, in_channels: int, config: Config | None = None):
        super().__init__()
        cfg = config or Config()
        c = cfg.channels
        self.encoder = nn.Sequential(
            _block(nn.Conv2d(in_channels, c, 9, padding=4), c),
            _block(nn.Conv2d(c, 2 * c, 4, stride=2, padding=1), 2 * c),
            _block(nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1), 4 * c))
        self.residual = nn.Sequential(*[ResidualBlock(4 * c) for _ in range(5)])
        self.decoder = nn.Sequential(
            _block(nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1), 2 * c),
            _block(nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=1), c),
            _block(nn.ConvTranspose2d(c, c, 9, padding=4), c))
        self.dropout = nn.Dropout(cfg.dropout) if cfg.dropout > 0 else nn.Identity()
        # 2×2 heads on a one-pixel right/bottom pad keep the H × W size
        self.heads = nn.ModuleDict({k: nn.Conv2d(c, 1, 2) for k in ("quality", "cos", "sin",
                                                                     "width")})
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.xavier_uniform_(m.weight)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """(N, C_in, H, W) float → ``{"quality", "cos", "sin", "width"}``, each (N, 1, H, W)."""
        y = self.decoder(self.residual(self.encoder(x)))
        y = F.pad(self.dropout(y), (0, 1, 0, 1), mode="replicate")
        return {k: head(y) for k, head in self.heads.items()}


MAPS = ("quality", "cos", "sin", "width")
"""The four output maps, in the order of a target's ``maps`` tensor."""


def grasp_loss(outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor],
               map_loss: str = "all") -> dict[str, torch.Tensor]:
    """One smooth-L1 term per map (the engine's loss-dict contract: a dict of scalar
    tensors, summed by the caller). ``outputs`` and ``targets``: :data:`MAPS` keys, each
    (N, 1, H, W). ``map_loss`` ``all``: means over every pixel (the paper); ``grasp``: cos,
    sin and width averaged over the pixels where ``targets["quality"]`` > 0 (0 when a batch
    has none), quality over every pixel (module doc)."""
    losses = {}
    region = targets["quality"] > 0
    for k in outputs:
        if map_loss == "grasp" and k != "quality":
            error = F.smooth_l1_loss(outputs[k], targets[k], reduction="none")
            losses[f"loss_{k}"] = (error * region).sum() / region.sum().clamp(min=1)
        else:
            losses[f"loss_{k}"] = F.smooth_l1_loss(outputs[k], targets[k])
    return losses


class GraspModel(nn.Module):
    """GR-ConvNet in the engine's contract (:mod:`clutterkit.train.models`).

    Train mode: ``model(images, targets)`` with ``images`` a list of (C, H, W) float tensors
    in [0, 1] of one size and ``targets`` a list of dicts whose ``maps`` is the (4, H, W)
    float32 target of :data:`MAPS` → ``{"loss_quality", "loss_cos", "loss_sin",
    "loss_width"}``. Eval mode: ``model(images)`` → one dict per image of the four raw (H, W)
    maps (``width`` in units of ``config.width_scale`` px). ``input_spec``: the
    :class:`~clutterkit.train.data.InputSpec` it normalises with."""

    def __init__(self, input_spec, config: Config):
        super().__init__()
        self.input_spec = input_spec
        self.config = config
        self.net = GRConvNet(input_spec.num_channels, config)
        self.normalize = InputNormalizer(input_spec)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # runs before the normaliser had its own module kept mean/std in the state dict;
        # the spec in the checkpoint's meta gives them now
        for key in ("mean", "std"):
            state_dict.pop(prefix + key, None)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def maps(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """(N, C, H, W) float in [0, 1] → the four (N, 1, H, W) maps; H, W are padded up to
        multiples of 4 (replicating the border) and the maps cropped back."""
        h, w = x.shape[-2:]
        x = self.normalize(x)
        pad_h, pad_w = -h % 4, -w % 4
        if pad_h or pad_w:
            x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
        return {k: v[..., :h, :w] for k, v in self.net(x).items()}

    def forward(self, images: list[torch.Tensor], targets: list[dict] | None = None):
        """See the class doc."""
        sizes = {tuple(im.shape[-2:]) for im in images}
        if len(sizes) > 1:
            raise ValueError(f"GR-ConvNet batches images of one size, got {sorted(sizes)} "
                             "(set input_size to crop them alike)")
        out = self.maps(torch.stack(images))
        if self.training:
            if targets is None:
                raise ValueError("GR-ConvNet in train mode needs targets")
            maps = torch.stack([t["maps"] for t in targets])
            wanted = {k: maps[:, j:j + 1] for j, k in enumerate(MAPS)}
            return grasp_loss(out, wanted, self.config.map_loss)
        return [{k: v[i, 0] for k, v in out.items()} for i in range(len(images))]


def as_config(config: Config | dict | None) -> Config:
    """The :class:`Config` from itself, a dict of its fields (checked; errors name
    ``model.<field>``) or None (defaults)."""
    return model_config(Config, config)


def build(num_classes: int, input_spec, config: Config | dict | None = None) -> GraspModel:
    """The model contract's builder (:mod:`clutterkit.train.models`): ``num_classes`` is not
    used (GR-ConvNet has no classes); ``input_spec`` an
    :class:`~clutterkit.train.data.InputSpec`, an input kind name or a channel count
    (:func:`~clutterkit.train.data.as_input_spec`); ``config`` as :func:`as_config`. With
    ``config.weights`` the network starts from that file's matching tensors."""
    cfg = as_config(config)
    model = GraspModel(as_input_spec(input_spec), cfg)
    if cfg.weights:
        state = read_state_dict(cfg.weights, "model.weights")
        try:
            model.load_state_dict(state)
        except RuntimeError as err:
            raise UserError(f"model.weights {cfg.weights}: does not fit this GR-ConvNet "
                            f"({str(err).splitlines()[0]})") from None
    return model
