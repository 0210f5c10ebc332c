"""Mask R-CNN from torchvision's parts, with configurable backbone, anchors and input channels.

``build(num_classes, in_channels, config)`` returns a ``torchvision.models.detection.MaskRCNN``
following the model contract of :mod:`clutterkit.train.models`. Nothing is downloaded: the
weights are random unless ``config.weights`` names a file (:func:`load_weights`).

- Backbones: ``resnet50`` (torchvision's ``maskrcnn_resnet50_fpn``; with ``variant: v2`` the
  ``maskrcnn_resnet50_fpn_v2`` heads: 2-conv RPN head, 4-conv+FC box head, BatchNorm in the
  heads), ``resnet18``, ``resnet101`` (the thesis's, seed 001 Appendix A.1) and
  ``mobilenet_v3_large`` — all with an FPN.
- Anchors: ``anchor_sizes`` holds one size per FPN level (5 levels P2–P6 for the ResNets).
  The MobileNet FPN has 3 levels; each then gets every size (torchvision's MobileNet rule).
  ``aspect_ratios`` are height/width ratios applied at every level.
- Inputs: the model does **not** resize (the data pipeline sets the input size); it
  normalises with ImageNet mean/std for colour channels and 0.5/0.25 for a depth channel,
  pads the batch to a multiple of 32, and returns boxes and masks in input pixels. With
  ``in_channels`` ≠ 3 the first convolution is replaced (pretrained colour filters copied,
  extra channels initialised with their mean).
- Masks are 28×28 per RoI (torchvision's mask head; the thesis's ``MASK_SHAPE``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import torch
import torchvision
from torch import nn
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import BackboneWithFPN, mobilenet_backbone
from torchvision.models.detection.faster_rcnn import (
    FastRCNNConvFCHead,
    FastRCNNPredictor,
    TwoMLPHead,
)
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.models.detection.rpn import RPNHead
from torchvision.models.detection.transform import GeneralizedRCNNTransform
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool
from torchvision.ops.misc import FrozenBatchNorm2d

from clutterkit.errors import UserError
from clutterkit.train.models import model_config, read_state_dict

IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]
DEPTH_MEAN, DEPTH_STD = 0.5, 0.25


@dataclass
class Config:
    """Mask R-CNN parameters; defaults are torchvision's ``maskrcnn_resnet50_fpn`` ones."""

    backbone: Literal["resnet50", "resnet18", "resnet101", "mobilenet_v3_large"] = "resnet50"
    """Feature extractor under the FPN."""
    variant: Literal["v1", "v2"] = "v1"
    """v1 = ``maskrcnn_resnet50_fpn`` heads; v2 = ``maskrcnn_resnet50_fpn_v2`` heads (resnet50)."""
    weights: str | None = None
    """A torchvision/COCO Mask R-CNN checkpoint (or a clutterkit one) to start from; the class
    heads are re-initialised for the dataset's classes. None = random init, nothing downloaded."""
    frozen_bn: bool = False
    """FrozenBatchNorm2d in the backbone (for fine-tuning from --weights; the thesis's
    ``TRAIN_BN False``). From random weights keep it False."""
    fpn_channels: int = 256
    """Channels of the FPN outputs, RPN head and RoI features (torchvision: 256)."""
    head_norm: bool = False
    """BatchNorm in the FPN and mask head (v2 always has it); steadier from random weights."""
    trainable_layers: int = 5
    """Backbone stages that train (0–5; 5 = all, the only sensible choice from scratch)."""
    anchor_sizes: list[int] = field(default_factory=lambda: [32, 64, 128, 256, 512])
    """Anchor side in input pixels, one per FPN level P2..P6 (torchvision; thesis A.1)."""
    aspect_ratios: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])
    """Anchor height/width ratios, at every level."""
    rpn_pre_nms_top_n_train: int = 2000
    """Proposals kept per level before RPN NMS, training."""
    rpn_pre_nms_top_n_test: int = 1000
    """Proposals kept per level before RPN NMS, inference."""
    rpn_post_nms_top_n_train: int = 2000
    """Proposals kept after RPN NMS, training (thesis POST_NMS_ROIS_TRAINING 2000)."""
    rpn_post_nms_top_n_test: int = 1000
    """Proposals kept after RPN NMS, inference (thesis POST_NMS_ROIS_INFERENCE 1000)."""
    rpn_nms_thresh: float = 0.7
    """RPN NMS IoU (thesis RPN_NMS_THRESHOLD 0.7)."""
    rpn_batch_size_per_image: int = 256
    """Anchors sampled per image for the RPN loss (thesis RPN_TRAIN_ANCHORS_PER_IMAGE 256)."""
    rpn_positive_fraction: float = 0.5
    """Positive share of the sampled anchors."""
    box_representation_size: int = 1024
    """Width of the two FC layers of the v1 box head (thesis FPN_CLASSIF_FC_LAYERS_SIZE 1024)."""
    mask_head_convs: int = 4
    """3×3 convolutions of the v1 mask head (torchvision: 4)."""
    mask_head_channels: int = 256
    """Width of the v1 mask head's convolutions and deconvolution (torchvision: 256)."""
    box_batch_size_per_image: int = 512
    """RoIs sampled per image for the box/mask heads (thesis TRAIN_ROIS_PER_IMAGE 200)."""
    box_positive_fraction: float = 0.25
    """Positive share of the sampled RoIs (thesis ROI_POSITIVE_RATIO 0.33)."""
    box_score_thresh: float = 0.05
    """Minimum class score of a returned detection (thesis DETECTION_MIN_CONFIDENCE 0.9)."""
    box_nms_thresh: float = 0.5
    """Per-class NMS IoU of detections (thesis DETECTION_NMS_THRESHOLD 0.3)."""
    box_detections_per_img: int = 100
    """Detections returned per image (thesis DETECTION_MAX_INSTANCES 100)."""


def as_config(config: Config | dict | None) -> Config:
    """A :class:`Config` from itself, a dict of fields (checked) or None (defaults)."""
    return model_config(Config, config)


class InputSizeTransform(GeneralizedRCNNTransform):
    """torchvision's transform without the resize: images keep the size the data gave them."""

    def resize(self, image, target=None):
        return image, target


def _channel_stats(in_channels: int) -> tuple[list[float], list[float]]:
    if in_channels == 3:
        return IMAGENET_MEAN, IMAGENET_STD
    if in_channels == 4:
        return IMAGENET_MEAN + [DEPTH_MEAN], IMAGENET_STD + [DEPTH_STD]
    if in_channels == 1:
        return [DEPTH_MEAN], [DEPTH_STD]
    return [0.5] * in_channels, [0.25] * in_channels


def replace_first_conv(module: nn.Module, in_channels: int) -> None:
    """Swap the first 3-channel ``Conv2d`` of ``module`` for one taking ``in_channels``.

    Weights for the first min(3, in_channels) channels are copied; extra channels get the
    mean of the colour filters.
    """
    for parent in module.modules():
        for name, child in parent.named_children():
            if isinstance(child, nn.Conv2d) and child.in_channels == 3:
                new = nn.Conv2d(in_channels, child.out_channels, child.kernel_size, child.stride,
                                child.padding, child.dilation, child.groups,
                                child.bias is not None)
                with torch.no_grad():
                    _adapt_conv_weight(child.weight, new.weight)
                    if child.bias is not None:
                        new.bias.copy_(child.bias)
                setattr(parent, name, new)
                return
    raise ValueError("no 3-channel Conv2d found in the backbone")


def _adapt_conv_weight(src: torch.Tensor, dst: torch.Tensor) -> None:
    """Copy conv weight ``src`` (O, Ci, k, k) into ``dst`` (O, Co, k, k) channel-wise."""
    shared = min(src.shape[1], dst.shape[1])
    dst[:, :shared] = src[:, :shared]
    if dst.shape[1] > shared:
        dst[:, shared:] = src.mean(dim=1, keepdim=True)


def resnet_fpn(name: str, norm: type[nn.Module], trainable_layers: int, channels: int,
               fpn_norm: type[nn.Module] | None) -> BackboneWithFPN:
    """torchvision's ResNet-FPN (C2–C5 → P2–P5 + max-pool P6) with ``channels`` FPN channels.

    Module names match torchvision's (``body.*``, ``fpn.*``), so its checkpoints load.
    Stages outside the last ``trainable_layers`` (of conv1, layer1..layer4) are frozen.
    """
    body = getattr(torchvision.models, name)(weights=None, norm_layer=norm)
    train = ["layer4", "layer3", "layer2", "layer1", "conv1"][:trainable_layers]
    if trainable_layers == 5:
        train.append("bn1")
    for param_name, param in body.named_parameters():
        if not any(param_name.startswith(prefix) for prefix in train):
            param.requires_grad_(False)
    base = body.inplanes // 8  # 64 (resnet18) or 256 (resnet50/101)
    return BackboneWithFPN(body, {"layer1": "0", "layer2": "1", "layer3": "2", "layer4": "3"},
                           [base, base * 2, base * 4, base * 8], channels,
                           extra_blocks=LastLevelMaxPool(), norm_layer=fpn_norm)


def build(num_classes: int, in_channels: int = 3, config: Config | dict | None = None) -> MaskRCNN:
    """Mask R-CNN for ``num_classes`` classes (background included) on ``in_channels`` inputs.

    Returns a ``torchvision.models.detection.MaskRCNN`` (see the module docstring); loads
    ``config.weights`` when set.
    """
    cfg = as_config(config)
    if num_classes < 2:
        raise UserError(f"Mask R-CNN needs at least one thing class (num_classes {num_classes})")
    if cfg.variant == "v2" and cfg.backbone != "resnet50":
        raise UserError(f"model.variant v2 exists only for backbone resnet50, not {cfg.backbone}")
    if not 0 <= cfg.trainable_layers <= 5:
        raise UserError(f"model.trainable_layers {cfg.trainable_layers}: expected 0..5")
    norm = FrozenBatchNorm2d if cfg.frozen_bn else nn.BatchNorm2d
    if cfg.backbone == "mobilenet_v3_large":
        backbone = mobilenet_backbone(backbone_name=cfg.backbone, weights=None, fpn=True,
                                      norm_layer=norm, trainable_layers=6 if cfg.trainable_layers == 5
                                      else cfg.trainable_layers)
        levels = 3
    else:
        head_norm = nn.BatchNorm2d if (cfg.variant == "v2" or cfg.head_norm) else None
        backbone = resnet_fpn(cfg.backbone, norm, cfg.trainable_layers, cfg.fpn_channels,
                              head_norm)
        levels = 5
    if len(cfg.anchor_sizes) == levels:
        sizes = tuple((int(s),) for s in cfg.anchor_sizes)
    else:
        sizes = (tuple(int(s) for s in cfg.anchor_sizes),) * levels
    ratios = (tuple(float(r) for r in cfg.aspect_ratios),) * levels
    anchors = AnchorGenerator(sizes, ratios)
    num_anchors = anchors.num_anchors_per_location()[0]
    extra = {}
    if cfg.variant == "v2":
        channels = backbone.out_channels
        extra = {
            "rpn_head": RPNHead(channels, num_anchors, conv_depth=2),
            "box_head": FastRCNNConvFCHead((channels, 7, 7), [channels] * 4, [1024],
                                           norm_layer=nn.BatchNorm2d),
            "mask_head": MaskRCNNHeads(channels, [channels] * 4, 1,
                                       norm_layer=nn.BatchNorm2d),
        }
    else:
        resolution = 7  # torchvision's box RoIAlign output side
        extra = {"rpn_head": RPNHead(backbone.out_channels, num_anchors),
                 "box_head": TwoMLPHead(backbone.out_channels * resolution**2,
                                        cfg.box_representation_size),
                 "box_predictor": FastRCNNPredictor(cfg.box_representation_size, num_classes),
                 "mask_head": MaskRCNNHeads(backbone.out_channels,
                                            [cfg.mask_head_channels] * cfg.mask_head_convs, 1,
                                            norm_layer=nn.BatchNorm2d if cfg.head_norm else None),
                 "mask_predictor": MaskRCNNPredictor(cfg.mask_head_channels,
                                                     cfg.mask_head_channels, num_classes)}
    if in_channels != 3:
        replace_first_conv(backbone.body, in_channels)
    mean, std = _channel_stats(in_channels)
    model = MaskRCNN(
        backbone, num_classes=None if cfg.variant == "v1" else num_classes,
        image_mean=mean, image_std=std,
        rpn_anchor_generator=anchors,
        rpn_pre_nms_top_n_train=cfg.rpn_pre_nms_top_n_train,
        rpn_pre_nms_top_n_test=cfg.rpn_pre_nms_top_n_test,
        rpn_post_nms_top_n_train=cfg.rpn_post_nms_top_n_train,
        rpn_post_nms_top_n_test=cfg.rpn_post_nms_top_n_test,
        rpn_nms_thresh=cfg.rpn_nms_thresh, rpn_batch_size_per_image=cfg.rpn_batch_size_per_image,
        rpn_positive_fraction=cfg.rpn_positive_fraction,
        box_batch_size_per_image=cfg.box_batch_size_per_image,
        box_positive_fraction=cfg.box_positive_fraction, box_score_thresh=cfg.box_score_thresh,
        box_nms_thresh=cfg.box_nms_thresh, box_detections_per_img=cfg.box_detections_per_img,
        **extra)
    model.transform = InputSizeTransform(min_size=800, max_size=1333, image_mean=mean,
                                         image_std=std)
    if cfg.weights:
        load_weights(model, cfg.weights)
    return model


def load_weights(model: nn.Module, path: str | Path) -> dict:
    """Load a Mask R-CNN checkpoint into ``model``; mismatched heads stay freshly initialised.

    Accepts a plain state dict (torchvision's COCO ``.pth``), ``{"model": state_dict}``
    (torchvision's reference scripts and clutterkit runs) or ``{"state_dict": ...}``; a
    ``module.`` prefix (DDP) is stripped. A first convolution with 3 input channels is adapted
    to the model's channel count. Returns ``{"loaded": n, "reinitialised": [keys],
    "missing": [keys]}``; UserError when the file is unreadable or nothing matches.
    """
    state = read_state_dict(path)
    own = model.state_dict()
    usable, reinit = {}, []
    for key, value in state.items():
        if key not in own:
            continue
        target = own[key]
        if value.shape == target.shape:
            usable[key] = value
        elif value.ndim == 4 and target.ndim == 4 and value.shape[0] == target.shape[0] \
                and value.shape[2:] == target.shape[2:] and value.shape[1] == 3:
            adapted = target.clone()
            _adapt_conv_weight(value, adapted)
            usable[key] = adapted
        else:
            reinit.append(key)
    if not usable:
        raise UserError(f"--weights {path}: no parameter matches this Mask R-CNN "
                        "(is it a torchvision Mask R-CNN checkpoint of the same backbone?)")
    result = model.load_state_dict(usable, strict=False)
    return {"loaded": len(usable), "reinitialised": reinit, "missing": list(result.missing_keys)}

