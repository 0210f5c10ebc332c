"""Layers and losses of the AdaptIS-like model (``shared/notes/models.md`` §2; our own code).

Blocks use GroupNorm instead of BatchNorm (the per-point batch is one image's features
repeated; GN is the same in train and eval). Points are float ``(x, y)`` input pixels with
pixel centres at integer coordinates.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with up to 8 groups (batch-size independent, same in train and eval)."""
    return nn.GroupNorm(math.gcd(8, channels), channels)


def conv_relu_norm(in_channels: int, out_channels: int) -> nn.Sequential:
    """3 × 3 conv + ReLU + GroupNorm (the Toy head's conv-ReLU-BN with GN for small batches)."""
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, 3, padding=1),
                         nn.ReLU(inplace=True), group_norm(out_channels))


class AdaIN(nn.Module):
    """Adaptive instance normalisation driven by a style vector.

    ``forward(x (P, C, h, w), style (P, S)) -> (P, C, h, w)``: instance norm without affine,
    then ``x · (1 + A w) + B w`` with ``A``, ``B`` linear maps *without bias*, so a zero style
    vector gives exactly the instance-normalised input (the next conv supplies any constant
    affine). ``scale = 1 + Linear(w)`` follows MXNet AdaptIS (scale bias initialised to 1).
    """

    def __init__(self, channels: int, style_dim: int):
        super().__init__()
        self.scale = nn.Linear(style_dim, channels, bias=False)
        self.shift = nn.Linear(style_dim, channels, bias=False)
        nn.init.normal_(self.scale.weight, std=0.01)
        nn.init.normal_(self.shift.weight, std=0.01)

    def forward(self, x: Tensor, style: Tensor) -> Tensor:
        normed = F.instance_norm(x)
        scale = 1.0 + self.scale(style)[:, :, None, None]
        shift = self.shift(style)[:, :, None, None]
        return normed * scale + shift


def relative_coord_features(points: Tensor, height: int, width: int, stride: int,
                            radius: float) -> Tensor:
    """Relative CoordConv channels of query points on a stride-``stride`` feature grid.

    ``points``: float (P, 2) query pixels ``(x, y)`` in input-image pixels (pixel centres at
    integer coordinates). Feature cell ``(u, v)`` covers input pixels ``[u·s, (u+1)·s)``; its
    centre is ``(u + 0.5)·s − 0.5``. Returns float (P, 3, height, width): channel 0 =
    ``(row − y) / radius``, channel 1 = ``(col − x) / radius``, channel 2 = the Euclidean norm
    of the two, each clipped to [−1, 1] (so the norm lies in [0, 1]).
    """
    device, dtype = points.device, points.dtype
    rows = (torch.arange(height, device=device, dtype=dtype) + 0.5) * stride - 0.5
    cols = (torch.arange(width, device=device, dtype=dtype) + 0.5) * stride - 0.5
    dy = (rows[None, :, None] - points[:, 1, None, None]) / radius
    dx = (cols[None, None, :] - points[:, 0, None, None]) / radius
    dy, dx = torch.broadcast_tensors(dy, dx)
    dist = torch.sqrt(dy * dy + dx * dx)
    return torch.stack([dy, dx, dist], dim=1).clamp(-1.0, 1.0)


def sample_point_features(features: Tensor, points: Tensor, stride: int) -> Tensor:
    """Bilinear feature of ``features`` (C, h, w) at input pixels ``points`` (P, 2) ``(x, y)``.

    The feature map covers ``h·stride × w·stride`` input pixels. Returns float (P, C).
    """
    height, width = features.shape[-2:]
    gx = (points[:, 0] + 0.5) / (width * stride) * 2 - 1
    gy = (points[:, 1] + 0.5) / (height * stride) * 2 - 1
    grid = torch.stack([gx, gy], dim=-1).to(features.dtype)[None, :, None, :]  # 1, P, 1, 2
    sampled = F.grid_sample(features[None], grid, mode="bilinear", align_corners=False)
    return sampled[0, :, :, 0].t()


class UNetFeatures(nn.Module):
    """The Toy U-Net: ``depth`` down blocks (width doubling), skip-connected up blocks,
    full-resolution output (B, C, H, W). Blocks are 2 × (3 × 3 conv + ReLU + GroupNorm)."""

    stride = 1

    def __init__(self, in_channels: int, width: int, depth: int, out_channels: int):
        super().__init__()
        self.size_divisor = 2**depth
        widths = [width * 2**i for i in range(depth + 1)]
        self.down = nn.ModuleList()
        previous = in_channels
        for w in widths:
            self.down.append(nn.Sequential(conv_relu_norm(previous, w), conv_relu_norm(w, w)))
            previous = w
        self.up = nn.ModuleList()
        for w_skip, w_low in zip(reversed(widths[:-1]), reversed(widths[1:]), strict=True):
            self.up.append(nn.Sequential(conv_relu_norm(w_low + w_skip, w_skip),
                                         conv_relu_norm(w_skip, w_skip)))
        self.out = nn.Conv2d(widths[0], out_channels, 1)

    def forward(self, x: Tensor) -> Tensor:
        skips = []
        for k, block in enumerate(self.down):
            if k:
                x = F.max_pool2d(x, 2)
            x = block(x)
            skips.append(x)
        skips.pop()
        for block in self.up:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return self.out(x)


# ----------------------------------------------------------------------------- heads


class Controller(nn.Module):
    """Point feature (P, C) → MLP (Linear + ReLU per layer) → style vector (P, S)."""

    def __init__(self, in_channels: int, channels: int, layers: int):
        super().__init__()
        blocks: list[nn.Module] = []
        for k in range(layers):
            blocks += [nn.Linear(in_channels if k == 0 else channels, channels), nn.ReLU()]
        self.mlp = nn.Sequential(*blocks)

    def forward(self, point_features: Tensor) -> Tensor:
        return self.mlp(point_features)


class InstanceHead(nn.Module):
    """Instance-selection head: ``[F, CoordConv]`` → ``layers`` × conv → AdaIN(style) →
    conv (half width) → 1 × 1 → one mask logit per cell, rescaled ``scale · x + bias``.

    The first conv is linear in its input, so its feature part is computed once per image
    (:meth:`image_part`, the same for every point) and only its 3 CoordConv channels per point
    (:meth:`forward`): exactly the conv of the concatenation, at a fraction of the cost.
    ``forward(image_part (C', h, w), coords (P, 3, h, w), style (P, S)) -> (P, h, w)``.
    """

    def __init__(self, feature_channels: int, channels: int, layers: int, style_dim: int,
                 logit_scale: float, logit_bias: float):
        super().__init__()
        self.feature_channels = feature_channels
        self.first = nn.Conv2d(feature_channels + 3, channels, 3, padding=1)
        self.first_norm = group_norm(channels)
        self.pre = nn.Sequential(*[conv_relu_norm(channels, channels) for _ in range(layers - 1)])
        self.adain = AdaIN(channels, style_dim)
        self.post = conv_relu_norm(channels, max(channels // 2, 1))
        self.logit = nn.Conv2d(max(channels // 2, 1), 1, 1)
        self.logit_scale = logit_scale
        self.logit_bias = logit_bias

    def image_part(self, features: Tensor) -> Tensor:
        """The first conv's feature term (B, C', h, w) of features (B, C, h, w), no bias."""
        weight = self.first.weight[:, : self.feature_channels]
        return F.conv2d(features, weight, None, padding=1)

    def forward(self, image_part: Tensor, coords: Tensor, style: Tensor) -> Tensor:
        weight = self.first.weight[:, self.feature_channels:]
        x = image_part[None] + F.conv2d(coords, weight, self.first.bias, padding=1)
        x = self.pre(self.first_norm(F.relu(x)))
        x = self.post(F.leaky_relu(self.adain(x, style), 0.2))
        return self.logit(x)[:, 0] * self.logit_scale + self.logit_bias


def conv_head(in_channels: int, channels: int, out_channels: int) -> nn.Sequential:
    """2 × (3 × 3 conv + ReLU + GroupNorm) + 1 × 1 conv (the Toy's 3-layer ConvHead)."""
    return nn.Sequential(conv_relu_norm(in_channels, channels),
                         conv_relu_norm(channels, channels),
                         nn.Conv2d(channels, out_channels, 1))


# ----------------------------------------------------------------------------- losses


def normalized_focal_loss_sigmoid(logits: Tensor, targets: Tensor, valid: Tensor,
                                  gamma: float, alpha: float, eps: float = 1e-6) -> Tensor:
    """Sigmoid normalised focal loss (AdaptIS), mean over samples.

    ``logits``, ``targets`` (0/1), ``valid`` (0/1): float (N, H, W). The focal weights
    ``(1 − p_t)^γ`` are rescaled per sample by ``N_valid / Σ(1 − p_t)^γ`` (the factor is
    detached), so the loss keeps its scale as the model grows confident.
    """
    logits = logits.float()  # sums over many pixels: never in float16 (AMP)
    positive = targets > 0.5
    log_pt = torch.where(positive, F.logsigmoid(logits), F.logsigmoid(-logits))
    pt = log_pt.exp()
    alpha_t = torch.where(positive, torch.full_like(logits, alpha),
                          torch.full_like(logits, 1 - alpha))
    beta = (1 - pt).pow(gamma) * valid
    n_valid = valid.sum(dim=(-2, -1), keepdim=True)
    mult = (n_valid / (beta.sum(dim=(-2, -1), keepdim=True) + eps)).detach()
    loss = -(alpha_t * beta * mult * log_pt).sum(dim=(-2, -1)) / (n_valid[..., 0, 0] + eps)
    return loss.mean()


def normalized_focal_loss_softmax(logits: Tensor, targets: Tensor, valid: Tensor,
                                  gamma: float, eps: float = 1e-6) -> Tensor:
    """Softmax normalised focal loss, mean over images.

    ``logits`` float (B, K, H, W); ``targets`` int64 (B, H, W) class ids; ``valid`` float
    (B, H, W) 0/1. Per-image normalisation as in :func:`normalized_focal_loss_sigmoid`.
    """
    log_pt = F.log_softmax(logits.float(), dim=1).gather(1, targets[:, None])[:, 0]
    beta = (1 - log_pt.exp()).pow(gamma) * valid
    n_valid = valid.sum(dim=(-2, -1), keepdim=True)
    mult = (n_valid / (beta.sum(dim=(-2, -1), keepdim=True) + eps)).detach()
    loss = -(beta * mult * log_pt).sum(dim=(-2, -1)) / (n_valid[..., 0, 0] + eps)
    return loss.mean()


def proposal_labels(scores: Tensor, percentile: float) -> Tensor:
    """Soft proposal labels of one object's points from their mask-quality ``scores`` (P,).

    Threshold ``t = 0.95 × percentile(scores)`` (``0.99 × min`` when max − min < 0.1);
    points at or above ``t`` get ``0.7 + 0.3 (s − t) / (max − t)`` (1.0 when max = t), the
    others 0 (AdaptIS ``AdaptISProposalsLossIoU``, notes §2). Returns float (P,).
    """
    low, high = scores.min(), scores.max()
    if high - low < 0.1:
        threshold = 0.99 * low
    else:
        threshold = 0.95 * torch.quantile(scores, percentile / 100.0)
    span = (high - threshold).clamp_min(1e-6)
    soft = 0.7 + 0.3 * ((scores - threshold) / span).clamp(0, 1)
    return torch.where(scores >= threshold, soft, torch.zeros_like(scores))
