"""The one backbone builder of every model: torchvision ResNet / MobileNetV3 + FPN.

:func:`build_backbone` returns a ``torchvision.models.detection.backbone_utils.BackboneWithFPN``
(``body`` = the network's stages through ``IntermediateLayerGetter``, ``fpn`` =
``torchvision.ops.FeaturePyramidNetwork``), so module names match torchvision's detection
models and their checkpoints load. Its forward maps a normalised float batch (B, C, H, W) to
an ordered dict of FPN levels, each (B, ``fpn_channels``, H / stride, W / stride).

- **Networks** (:data:`BACKBONES`): ResNet-18/34/50/101 (levels C2–C5 = strides 4–32, pick
  them with ``returned_layers`` 1..4) and MobileNetV3-Large (torchvision's detection rule:
  its last two stages, strides 16 and 32, plus a max-pool level).
- **Input channels**: the first convolution is rebuilt for the input spec's channel count
  (1, 3, 4, 6 …); with pretrained weights the colour filters are copied to the spec's colour
  channels and every further channel (depth, a second image) starts as the mean of the colour
  filters (:func:`adapt_conv_weight`), as the cucumber work's F-RGBD fusion adds depth to every
  colour channel (seed 000 §2.4, Eq. 1).
- **Pretrained weights** (:func:`pretrained_state_dict`): a torchvision weights enum name
  (``IMAGENET1K_V1``, ``IMAGENET1K_V2``, ``DEFAULT``, or ``ResNet50_Weights.IMAGENET1K_V2``)
  fetched through torchvision's weights API into torch's cache
  (``torch.hub.get_dir()/checkpoints``), or a FILE holding the network's state dict. Offline,
  a missing cache file is one :class:`~clutterkit.errors.UserError` line naming the file and
  the folder to put it in.
- **Normalisation**: :class:`InputNormalizer` applies the input spec's mean/std; Mask R-CNN
  hands the same numbers to torchvision's transform.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from urllib.parse import urlparse

import torch
import torchvision
from torch import Tensor, nn
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.ops.feature_pyramid_network import ExtraFPNBlock, LastLevelMaxPool

from clutterkit.errors import UserError
from clutterkit.train.data import InputSpec
from clutterkit.train.models.common import adapt_conv_weight, load_torch_file, read_state_dict

RESNETS = ("resnet18", "resnet34", "resnet50", "resnet101")
"""ResNets the builder knows (torchvision names)."""
MOBILENETS = ("mobilenet_v3_large",)
"""MobileNets the builder knows (torchvision names)."""
BACKBONES = RESNETS + MOBILENETS
"""Every backbone name :func:`build_backbone` accepts."""


# ----------------------------------------------------------------------------- weights


def is_file_source(source: str) -> bool:
    """Whether a weights source names a file (a path separator, a torch suffix or an existing
    path) rather than a torchvision enum name."""
    return (os.sep in source or "/" in source or Path(source).suffix in (".pt", ".pth", ".bin")
            or Path(source).exists())


def weights_enum(model_name: str, name: str, *, what: str):
    """The torchvision weights enum member ``name`` of ``model_name`` (e.g. ``resnet18``,
    ``maskrcnn_resnet50_fpn``); ``name`` may carry the enum class (``ResNet18_Weights.X``).
    UserError listing the valid names otherwise."""
    enum = torchvision.models.get_model_weights(model_name)
    member = name.split(".", 1)[1] if name.startswith(enum.__name__ + ".") else name
    try:
        return enum[member] if member != "DEFAULT" else enum.DEFAULT
    except KeyError:
        valid = ", ".join(["DEFAULT", *enum.__members__])
        raise UserError(f"{what}={name}: neither a file nor a {enum.__name__} name "
                        f"(valid: {valid})") from None


def weights_cache_file(weights) -> Path:
    """Where torch's cache keeps torchvision weights ``weights`` (an enum member):
    ``torch.hub.get_dir()/checkpoints/<the URL's file name>``."""
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(urlparse(weights.url).path)


def fetch_weights(weights, *, what: str) -> Path:
    """The cache file of torchvision weights ``weights``, downloaded first (hash checked, as
    torch.hub does) when it is not there. UserError with the file name and the cache folder
    when it cannot be fetched; ``what`` names the setting (``model.backbone_weights``)."""
    cached = weights_cache_file(weights)
    if cached.is_file():
        return cached
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        digest = torch.hub.HASH_REGEX.search(cached.name)
        torch.hub.download_url_to_file(weights.url, str(cached),
                                       digest.group(1) if digest else None, progress=False)
    except Exception as err:  # urllib raises URLError/HTTPError/OSError/timeouts offline
        reason = str(getattr(err, "reason", err)).splitlines()[0]
        raise UserError(f"{what}={weights.__class__.__name__}.{weights.name}: cannot download "
                        f"{weights.url} ({reason}); without a network put the file "
                        f"{cached.name} into {cached.parent}") from None
    return cached


def cached_state_dict(weights, *, what: str) -> dict[str, Tensor]:
    """State dict of torchvision weights ``weights`` (an enum member), read from torch's cache
    (:func:`fetch_weights` downloads it there first when needed)."""
    return load_torch_file(fetch_weights(weights, what=what), what, weights_only=True)


def pretrained_state_dict(model_name: str, source: str, *, what: str) -> dict[str, Tensor]:
    """The state dict ``source`` names for torchvision network ``model_name``: a FILE (a state
    dict, ``{"model": ...}`` or ``{"state_dict": ...}``) or a weights enum name (see
    :func:`weights_enum`, fetched by :func:`cached_state_dict`). ``what`` names the setting in
    errors (``model.backbone_weights``)."""
    if is_file_source(source):
        return read_state_dict(source, what=what)
    return cached_state_dict(weights_enum(model_name, source, what=what), what=what)


# ----------------------------------------------------------------------------- first conv


def adapt_first_conv(conv: nn.Conv2d, spec: InputSpec, *, pretrained: bool) -> nn.Conv2d:
    """``conv`` itself when it already takes the spec's channels as colour, else a new conv with
    ``spec.num_channels`` inputs: pretrained filters adapted by :func:`adapt_conv_weight`, or a
    fresh He initialisation (torchvision's ResNet init) without weights."""
    if conv.in_channels == spec.num_channels and spec.colour_channels == conv.in_channels:
        return conv
    new = nn.Conv2d(spec.num_channels, conv.out_channels, conv.kernel_size, conv.stride,
                    conv.padding, conv.dilation, conv.groups, conv.bias is not None)
    with torch.no_grad():
        if pretrained:
            new.weight.copy_(adapt_conv_weight(conv.weight, spec.num_channels,
                                               spec.colour_channels))
            if conv.bias is not None:
                new.bias.copy_(conv.bias)
        else:
            nn.init.kaiming_normal_(new.weight, mode="fan_out", nonlinearity="relu")
            if new.bias is not None:
                nn.init.zeros_(new.bias)
    return new


# ----------------------------------------------------------------------------- FPN extras


class StridedExtraLevels(ExtraFPNBlock):
    """``count`` extra pyramid levels: 3×3 stride-2 convs stacked on the last FPN output, no
    activation between them (YOLACT's ``use_conv_downsample``: P6, P7 from P5)."""

    def __init__(self, channels: int, count: int):
        super().__init__()
        self.convs = nn.ModuleList(nn.Conv2d(channels, channels, 3, stride=2, padding=1)
                                   for _ in range(count))

    def forward(self, results: list[Tensor], x: list[Tensor],
                names: list[str]) -> tuple[list[Tensor], list[str]]:
        for k, conv in enumerate(self.convs):
            results.append(conv(results[-1]))
            names.append(f"extra{k}")
        return results, names


# ----------------------------------------------------------------------------- builder


def _freeze(modules: list[nn.Module]) -> None:
    for module in modules:
        for param in module.parameters():
            param.requires_grad_(False)


def build_backbone(name: str, spec: InputSpec, *, weights: str | None = None,
                   fpn_channels: int = 256, returned_layers: list[int] | None = None,
                   extra_blocks: ExtraFPNBlock | None = None,
                   norm_layer: Callable[..., nn.Module] = nn.BatchNorm2d,
                   fpn_norm_layer: Callable[..., nn.Module] | None = None,
                   trainable_layers: int | None = None,
                   what: str = "model.backbone_weights") -> BackboneWithFPN:
    """A ``BackboneWithFPN`` of torchvision network ``name`` for inputs described by ``spec``.

    ``weights``: None (random init, nothing downloaded), an enum name or a FILE
    (:func:`pretrained_state_dict`). ``returned_layers``: ResNet stages 1..4 feeding the FPN
    (default C2–C5), MobileNet stage indices (default its last two). ``extra_blocks``: levels
    past the last stage (default torchvision's max-pool "pool" level). ``norm_layer``: the
    network's norm (``FrozenBatchNorm2d`` to freeze statistics); ``fpn_norm_layer``: norm in the
    FPN convs (None = none). ``trainable_layers``: stages from the top that train (ResNet
    0..5 of conv1, layer1..layer4; MobileNet 0..its stage count); None = all.
    The body's ``out_channels`` per returned level is in ``backbone.in_channels_list``.
    """
    if name not in BACKBONES:
        raise UserError(f"backbone {name!r}: expected one of {', '.join(BACKBONES)}")
    net = torchvision.models.get_model(name, weights=None, norm_layer=norm_layer)
    if weights:
        state = pretrained_state_dict(name, weights, what=what)
        try:
            net.load_state_dict(state)
        except RuntimeError as err:
            raise UserError(f"{what}={weights}: not a {name} state dict "
                            f"({str(err).splitlines()[0]})") from None
    extra_blocks = extra_blocks if extra_blocks is not None else LastLevelMaxPool()
    if name in RESNETS:
        net.conv1 = adapt_first_conv(net.conv1, spec, pretrained=bool(weights))
        returned_layers = returned_layers or [1, 2, 3, 4]
        if min(returned_layers) < 1 or max(returned_layers) > 4:
            raise ValueError(f"ResNet returned_layers must lie in 1..4, got {returned_layers}")
        stages = [net.layer4, net.layer3, net.layer2, net.layer1, nn.ModuleList([net.conv1,
                                                                                  net.bn1])]
        if trainable_layers is not None:
            if not 0 <= trainable_layers <= 5:
                raise UserError(f"trainable_layers {trainable_layers}: expected 0..5 for {name}")
            _freeze(stages[trainable_layers:])
        return_layers = {f"layer{k}": str(v) for v, k in enumerate(returned_layers)}
        base = net.inplanes // 8  # C2 width: 64 (resnet18/34) or 256 (resnet50/101)
        in_channels_list = [base * 2 ** (k - 1) for k in returned_layers]
        body = net
    else:
        features = net.features
        features[0][0] = adapt_first_conv(features[0][0], spec, pretrained=bool(weights))
        stage_indices = [0] + [i for i, block in enumerate(features)
                               if getattr(block, "_is_cn", False)] + [len(features) - 1]
        num_stages = len(stage_indices)
        returned_layers = returned_layers or [num_stages - 2, num_stages - 1]
        if trainable_layers is not None:
            if not 0 <= trainable_layers <= num_stages:
                raise UserError(f"trainable_layers {trainable_layers}: expected 0..{num_stages} "
                                f"for {name}")
            freeze_before = (len(features) if trainable_layers == 0
                             else stage_indices[num_stages - trainable_layers])
            _freeze(list(features[:freeze_before]))
        return_layers = {str(stage_indices[k]): str(v) for v, k in enumerate(returned_layers)}
        in_channels_list = [features[stage_indices[k]].out_channels for k in returned_layers]
        body = features
    backbone = BackboneWithFPN(body, return_layers, in_channels_list, fpn_channels,
                               extra_blocks=extra_blocks, norm_layer=fpn_norm_layer)
    backbone.in_channels_list = in_channels_list
    return backbone


def first_conv(backbone: BackboneWithFPN) -> nn.Conv2d:
    """The first convolution of a :func:`build_backbone` result (ResNet or MobileNet)."""
    body = backbone.body
    return body.conv1 if hasattr(body, "conv1") else body["0"][0]


class InputNormalizer(nn.Module):
    """``(x − mean) / std`` per channel of an :class:`InputSpec`.

    ``forward(x float (B, C, H, W)) -> (B, C, H, W)``. The statistics are non-persistent
    buffers: they come from the spec (stored in the checkpoint's meta), not the state dict.
    """

    def __init__(self, spec: InputSpec):
        super().__init__()
        self.register_buffer("mean", torch.tensor(spec.mean).view(1, -1, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(spec.std).view(1, -1, 1, 1), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean) / self.std
