"""GR-ConvNet (Kumra, Joshi and Sahin, IROS 2020): a generative residual grasp network.

Not a detection model: it maps an n-channel image to four pixel maps (quality, cos 2θ,
sin 2θ, width; :mod:`clutterkit.sim.rects` makes the targets), so it is not one of
:data:`clutterkit.train.models.MODELS` (whose contract is torchvision's detection dicts);
:mod:`clutterkit.sim.grconv` trains and runs it.

Architecture (``../shared/notes/models.md`` §4): three conv blocks (9×9 stride 1 → C,
4×4 stride 2 → 2C, 4×4 stride 2 → 4C, each BN + ReLU), five residual blocks at 4C (two
3×3 conv + BN, ReLU between, identity skip), three transposed convs (4×4 stride 2 → 2C,
4×4 stride 2 → C, 9×9 stride 1 → C, each BN + ReLU), dropout (optional) and four 2×2
conv heads. Input (N, C_in, H, W) float with H and W multiples of 4; outputs four (N, 1,
H, W) maps (quality and width are raw regressions, trained towards [0, 1] targets).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn
from torch.nn import functional as F


@dataclass
class Config:
    """GR-ConvNet's size."""

    channels: int = field(default=32, metadata={"min": 4})
    """C: width of the first block (32 is the paper's, 16 the small CPU one)."""
    dropout: float = field(default=0.1, metadata={"min": 0.0, "max": 1.0})
    """Dropout before the heads (0: none)."""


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


def grasp_loss(outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor]
               ) -> dict[str, torch.Tensor]:
    """The paper's loss: one smooth-L1 term per map (the engine's loss-dict contract: a
    dict of scalar tensors, summed by the caller). ``targets``: same keys, (N, 1, H, W)."""
    return {f"loss_{k}": F.smooth_l1_loss(outputs[k], targets[k]) for k in outputs}


def build(in_channels: int, config: Config | dict | None = None) -> GRConvNet:
    """A GR-ConvNet on ``in_channels`` inputs; a dict ``config`` is read field by field."""
    if isinstance(config, dict):
        unknown = set(config) - set(Config.__dataclass_fields__)
        if unknown:
            raise ValueError(f"GR-ConvNet config: unknown field(s) {', '.join(sorted(unknown))}")
        config = Config(**config)
    return GRConvNet(in_channels, config)
