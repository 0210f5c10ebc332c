"""Mask R-CNN from torchvision's parts, with configurable backbone, anchors and input spec.

``build(num_classes, input_spec, config)`` returns a ``torchvision.models.detection.MaskRCNN``
following the model contract of :mod:`clutterkit.train.models`. Nothing is downloaded unless
the config names torchvision weights.

- Backbones (:func:`clutterkit.train.models.backbone.build_backbone`, the one builder every
  model uses): ``resnet50`` (torchvision's ``maskrcnn_resnet50_fpn``; with ``variant: v2`` the
  ``maskrcnn_resnet50_fpn_v2`` heads: 2-conv RPN head, 4-conv+FC box head, BatchNorm in the
  heads), ``resnet18``, ``resnet34``, ``resnet101`` (the thesis's, seed 001 Appendix A.1) and
  ``mobilenet_v3_large`` — all with an FPN.
- Weights: ``backbone_weights`` = an ImageNet enum name (``IMAGENET1K_V1``) or a FILE of the
  network's state dict; ``weights`` = ``COCO_V1`` (torchvision's COCO Mask R-CNN of the same
  variant, resnet50 only) or a FILE of a Mask R-CNN checkpoint. Class-specific heads of another
  class count stay freshly initialised (:func:`load_weights`).
- Anchors: ``anchor_sizes`` holds one size per FPN level (5 levels P2–P6 for the ResNets).
  The MobileNet FPN has 3 levels; each then gets every size (torchvision's MobileNet rule).
  ``aspect_ratios`` are height/width ratios applied at every level.
- Inputs: the model does **not** resize (the data pipeline sets the input size); it
  normalises with the input spec's mean/std (torchvision's transform), pads the batch to a
  multiple of 32, and returns boxes and masks in input pixels.
- Masks are 2·``mask_roi_size`` px square per RoI (default 28×28: torchvision's mask head,
  the thesis's ``MASK_SHAPE``).
- Thin parts (issue 28, the plant preset): ``mask_pixels`` gives the mask head the RoI's own
  input pixels beside the FPN features (:class:`PixelMaskRoIPool`, :class:`PixelMaskHead`);
  ``input_stride`` runs the backbone on the input average-pooled by 2 (or more) while boxes,
  masks and those pixels stay at input resolution; ``mask_threshold`` moves the mask's
  decision point (a logit shift at inference, :class:`MaskLogitShift`). All are plain
  torchvision modules and hooks, so training, ``predict`` and the ONNX export run unchanged.
- From random weights (issue 28): ``box_head_convs`` gives the v1 box head convolutions
  (with BatchNorm under ``head_norm``) before its FC layer; ``mask_neighbour_weight``
  weights the mask loss on the pixels of other instances inside a RoI
  (:class:`MaskLossRoIHeads`, which also adds ``mask_dice_weight``'s Dice term).
- Occlusion roles (issue 28): ``occlusion_order`` finds the plant seed's cuttings
  class-agnostically and names each one's role from the occlusions a pairwise head predicts
  (:mod:`clutterkit.train.models.occlusion_order`); such a model has no ONNX export.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import torch
from torch import Tensor, nn
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection import roi_heads as torchvision_roi_heads
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.faster_rcnn import (
    FastRCNNConvFCHead,
    FastRCNNPredictor,
    TwoMLPHead,
)
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.models.detection.roi_heads import RoIHeads, project_masks_on_boxes
from torchvision.models.detection.rpn import RPNHead
from torchvision.models.detection.transform import GeneralizedRCNNTransform
from torchvision.ops import MultiScaleRoIAlign, roi_align
from torchvision.ops.misc import FrozenBatchNorm2d

from clutterkit.errors import UserError
from clutterkit.train.data import InputSpec, as_input_spec
from clutterkit.train.models.backbone import (
    build_backbone,
    cached_state_dict,
    is_file_source,
    weights_enum,
)
from clutterkit.train.models.common import load_matching, model_config, read_state_dict
from clutterkit.train.models.occlusion_order import OcclusionOrderHead, OcclusionOrderRoIHeads

PANOPTIC_THRESHOLD = 0.5
"""``clutterkit predict``'s default panoptic threshold: detections overlap, keep confident ones."""


@dataclass
class Config:
    """Mask R-CNN parameters; defaults are torchvision's ``maskrcnn_resnet50_fpn`` ones."""

    backbone: Literal["resnet50", "resnet18", "resnet34", "resnet101",
                      "mobilenet_v3_large"] = "resnet50"
    """Feature extractor under the FPN."""
    variant: Literal["v1", "v2"] = "v1"
    """v1 = ``maskrcnn_resnet50_fpn`` heads; v2 = ``maskrcnn_resnet50_fpn_v2`` heads (resnet50)."""
    weights: str | None = None
    """Whole-model start: ``COCO_V1`` (torchvision's COCO Mask R-CNN of this variant, resnet50
    only; downloaded into torch's cache) or a FILE (torchvision or clutterkit checkpoint). The
    class-specific heads are re-initialised for the dataset's classes. None = none."""
    backbone_weights: str | None = None
    """Backbone start: a torchvision enum name of the backbone's weights (``IMAGENET1K_V1``…,
    downloaded into torch's cache) or a FILE of its state dict. None = random init."""
    frozen_bn: bool | None = None
    """FrozenBatchNorm2d in the backbone (the thesis's ``TRAIN_BN False``). None = frozen
    exactly when pretrained weights are loaded (torchvision's rule); from random weights
    BatchNorm must train."""
    fpn_channels: int = field(default=256, metadata={"min": 1})
    """Channels of the FPN outputs, RPN head and RoI features (torchvision: 256)."""
    head_norm: bool = False
    """BatchNorm in the FPN and mask head (v2 always has it); steadier from random weights."""
    trainable_layers: int = field(default=5, metadata={"min": 0, "max": 5})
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
    rpn_nms_thresh: float = field(default=0.7, metadata={"min": 0, "max": 1})
    """RPN NMS IoU (thesis RPN_NMS_THRESHOLD 0.7)."""
    rpn_batch_size_per_image: int = field(default=256, metadata={"min": 1})
    """Anchors sampled per image for the RPN loss (thesis RPN_TRAIN_ANCHORS_PER_IMAGE 256)."""
    rpn_positive_fraction: float = field(default=0.5, metadata={"min": 0, "max": 1})
    """Positive share of the sampled anchors."""
    box_representation_size: int = field(default=1024, metadata={"min": 1})
    """Width of the two FC layers of the v1 box head (thesis FPN_CLASSIF_FC_LAYERS_SIZE 1024)."""
    box_head_convs: int = field(default=0, metadata={"min": 0})
    """v1 box head: 0 = torchvision's two FC layers on the flattened 7×7 RoI features; N > 0 =
    N 3×3 convolutions of the FPN's width (BatchNorm with ``head_norm``) and one FC layer of
    ``box_representation_size`` (torchvision's ``FastRCNNConvFCHead``, the 4conv1fc head of
    v2 and of training from scratch in He et al. 2019, "Rethinking ImageNet Pre-training",
    which normalises every head)."""
    mask_head_convs: int = field(default=4, metadata={"min": 1})
    """3×3 convolutions of the v1 mask head (torchvision: 4)."""
    mask_head_channels: int = field(default=256, metadata={"min": 1})
    """Width of the v1 mask head's convolutions and deconvolution (torchvision: 256)."""
    mask_head_dilation: int = field(default=1, metadata={"min": 1})
    """Dilation of the v1 mask head's 3×3 convolutions on the RoI features (torchvision's
    ``MaskRCNNHeads`` argument; torchvision: 1). Their receptive field is 1 + 2·convs·dilation
    cells of the ``mask_roi_size`` grid: to tell the RoI's own object from a neighbour of the
    same colour inside its box, the head has to see most of the box (2 convs at 1: 5 of 28)."""
    mask_roi_size: int = field(default=14, metadata={"min": 1})
    """Side of the mask head's RoIAlign features; the predicted mask is twice it (torchvision:
    14 → 28×28). Thin parts need more: a 150 px cutting at 28² gets 5 px per mask cell, about
    one 5-px stem; 28 → 56² halves that (the native plant preset)."""
    mask_roi_levels: list[int] = field(default_factory=lambda: [2, 3, 4, 5])
    """FPN levels (2..5 = P2..P5, strides 4..32) the mask head's RoIAlign reads. torchvision:
    all four, each RoI from the level its size picks (``k = 4 + log2(√(wh)/224)``: a 135 px
    cutting reads P3, stride 8, where a 5 px stem is under one feature cell). ``[2]``: every
    mask from P2 (stride 4); the box head keeps torchvision's rule."""
    box_batch_size_per_image: int = field(default=512, metadata={"min": 1})
    """RoIs sampled per image for the box/mask heads (thesis TRAIN_ROIS_PER_IMAGE 200)."""
    box_positive_fraction: float = field(default=0.25, metadata={"min": 0, "max": 1})
    """Positive share of the sampled RoIs (thesis ROI_POSITIVE_RATIO 0.33)."""
    box_score_thresh: float = field(default=0.05, metadata={"min": 0, "max": 1})
    """Minimum class score of a returned detection (thesis DETECTION_MIN_CONFIDENCE 0.9)."""
    box_nms_thresh: float = field(default=0.5, metadata={"min": 0, "max": 1})
    """Per-class NMS IoU of detections (thesis DETECTION_NMS_THRESHOLD 0.3)."""
    box_detections_per_img: int = field(default=100, metadata={"min": 1})
    """Detections returned per image (thesis DETECTION_MAX_INSTANCES 100)."""
    mask_threshold: float = field(default=0.5, metadata={"min": 0.01, "max": 0.99})
    """Mask probability above which a pixel is the instance's, applied inside the model: at
    inference the mask logits are shifted by logit(0.5) − logit(``mask_threshold``)
    (:class:`MaskLogitShift`), so every consumer's ``p > 0.5`` (predict, panoptic, the ONNX
    export's contract) means ``p > mask_threshold`` of the trained head; training is
    unchanged (torchvision: 0.5). The soft RoIAlign targets of a 4–6 px stem, a cell or less
    wide at mask resolution, are partial (0.3–0.6), so a head trained on them stays under 0.5
    on stems (the plant preset: 0.3, chosen on validation images)."""
    mask_dice_weight: float = field(default=0.0, metadata={"min": 0})
    """Weight of a soft Dice term added to torchvision's per-pixel BCE mask loss (0 = BCE
    alone, torchvision's). BCE on a thin object, a cutting's stem and leaves filling a fifth
    of its box, first learns the background rate and stays under the 0.5 mask threshold;
    Dice scores the overlap itself, whatever the foreground share."""
    mask_neighbour_weight: float = field(default=0.0, metadata={"min": 0})
    """Extra weight of the mask BCE on the pixels of *other* instances inside a RoI: the loss
    is mean((1 + w·o)·BCE), o the RoI's M×M share of other targets' masks (their union's
    RoIAlign minus the RoI's own target; :func:`neighbour_weighted_mask_loss`). 0 = plain
    BCE (torchvision). On overlapping cuttings most of a mask's wrong pixels are a
    neighbour's, plant-coloured like its own, a small share of the RoI's pixels."""
    shared_heads: bool = False
    """One box regression and one mask for every class (v1 only; torchvision: one per class),
    expanded to the classes so torchvision's losses and post-processing run unchanged. For
    classes that name roles of one kind of object (the plant seed's Target, Occluded,
    Singularized cutting): the shape is learnt from every instance, the classifier alone
    names the role."""
    mask_pixels: bool = False
    """The mask head also sees the RoI's own input pixels (v1 only): the normalised image,
    RoIAligned at the mask's 2·``mask_roi_size`` side, joins the upsampled mask features
    before two 3×3 convolutions and the per-class logits (:class:`PixelMaskHead`). FPN
    features at stride 4–32 hold a 4–6 px stem in under one cell; the pixels hold it, so the
    head learns *where* the object's edge runs from colour instead of from coarse features."""
    input_stride: int = field(default=1, metadata={"min": 1, "max": 4})
    """The backbone sees the input average-pooled by this factor (FPN strides 4–64 become
    8–128 at 2), at a quarter of the cost per image at 2; anchors, boxes and masks stay in
    input pixels, and with ``mask_pixels`` the mask head still reads the input's own pixels.
    For large objects with thin parts: the detector needs no more than half the pixels, the
    mask edge gets them all."""
    occlusion_order: bool = False
    """The plant seed's roles from predicted occlusions (v1 only; the four seed classes): a
    pairwise head learns from the targets' ``occluded_by`` which of two touching instances
    lies on the other, detections become class-agnostic, and each one's role follows the
    seed's rules from its occlusions (:mod:`clutterkit.train.models.occlusion_order`); the
    classifier only tells Remains from cuttings."""


def mask_roi_featmaps(cfg: Config) -> list[str]:
    """torchvision's feature-map names ("0".."3" for P2..P5) of ``cfg.mask_roi_levels``."""
    levels = [int(v) for v in cfg.mask_roi_levels]
    if not levels or any(v not in (2, 3, 4, 5) for v in levels) or len(set(levels)) != len(levels):
        raise UserError(f"model.mask_roi_levels {cfg.mask_roi_levels}: give distinct FPN levels "
                        "from 2..5 (P2..P5), e.g. [2] or [2, 3, 4, 5]")
    return [str(v - 2) for v in sorted(levels)]


def as_config(config: Config | dict | None) -> Config:
    """A :class:`Config` from itself, a dict of fields (checked) or None (defaults)."""
    return model_config(Config, config)


class InputSizeTransform(GeneralizedRCNNTransform):
    """torchvision's transform without the resize: images keep the size the data gave them."""

    def resize(self, image, target=None):
        return image, target


COCO_MODELS = {"v1": "maskrcnn_resnet50_fpn", "v2": "maskrcnn_resnet50_fpn_v2"}
"""torchvision model whose weights ``weights: COCO_V1`` names, per variant."""


class SharedBoxPredictor(nn.Module):
    """FastRCNNPredictor's interface with one box regression for all classes: features (N, C)
    → class logits (N, K) and box deltas (N, 4·K), the same 4 repeated per class."""

    def __init__(self, in_channels: int, num_classes: int):
        super().__init__()
        self.num_classes = num_classes
        self.cls_score = nn.Linear(in_channels, num_classes)
        self.bbox_pred = nn.Linear(in_channels, 4)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        x = x.flatten(start_dim=1)
        return self.cls_score(x), self.bbox_pred(x).repeat(1, self.num_classes)


class SharedMaskPredictor(MaskRCNNPredictor):
    """MaskRCNNPredictor with one mask logit map, expanded to (N, K, M, M) for the classes."""

    def __init__(self, in_channels: int, dim_reduced: int, num_classes: int):
        super().__init__(in_channels, dim_reduced, 1)
        self.num_classes = num_classes

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(x).expand(-1, self.num_classes, -1, -1)


class InputPool:
    """Forward pre-hook (picklable) that average-pools a module's input by ``stride``:
    (B, C, H, W) → (B, C, H/stride, W/stride)."""

    def __init__(self, stride: int):
        self.stride = int(stride)

    def __call__(self, module: nn.Module, args: tuple) -> tuple:
        return (nn.functional.avg_pool2d(args[0], self.stride), *args[1:])


class MaskLogitShift:
    """Forward hook (picklable) of the mask predictor: in eval mode its (R, K, M, M) logits
    plus log((1 − t) / t), so that sigmoid(shifted) > 0.5 exactly where sigmoid(logit) > t
    (``threshold`` t in (0, 1)); in training mode the output is left as it is. A hook, not a
    wrapper module: the state dict's keys stay torchvision's."""

    def __init__(self, threshold: float):
        self.threshold = float(threshold)
        self.shift = math.log((1.0 - self.threshold) / self.threshold)

    def __call__(self, module: nn.Module, args: tuple, output: Tensor) -> Tensor:
        return output if module.training else output + self.shift


def space_to_depth(x: Tensor, r: int) -> Tensor:
    """(N, C, r·H, r·W) → (N, C·r², H, W), channel c·r² + i·r + j holding pixel
    (r·y + i, r·x + j): ``torch.nn.functional.pixel_unshuffle``'s layout, by reshapes, because
    torch's CPU kernel (2.16) returns an empty batch (N = 0, an image without detections) with
    its input's shape unchanged (pytorch/pytorch#192816, open)."""
    n, c, h, w = x.shape
    return (x.reshape(n, c, h // r, r, w // r, r).permute(0, 1, 3, 5, 2, 4)
            .reshape(n, c * r * r, h // r, w // r))


def depth_to_space(x: Tensor, r: int) -> Tensor:
    """The inverse of :func:`space_to_depth`: (N, C·r², H, W) → (N, C, r·H, r·W)
    (``pixel_shuffle``'s layout, an empty batch included)."""
    n, c, h, w = x.shape
    return (x.reshape(n, c // (r * r), r, r, h, w).permute(0, 1, 4, 2, 5, 3)
            .reshape(n, c // (r * r), h * r, w * r))


class PixelMaskRoIPool(nn.Module):
    """The mask RoIAlign of ``fpn_pool`` plus the RoI's input pixels, as one tensor.

    ``forward(features, proposals, image_shapes)`` → (N, C + 4·P, M, M), M = ``output_size``:
    the FPN RoI features (N, C, M, M) and, pixel-unshuffled by 2, the (N, P, 2M, 2M) RoIAlign
    (aligned, boxes xyxy in input pixels) of the normalised, padded (B, P, H, W) input batch
    the backbone last saw (:meth:`remember_input`, a forward pre-hook on the backbone)."""

    def __init__(self, fpn_pool: MultiScaleRoIAlign, output_size: int):
        super().__init__()
        self.fpn_pool, self.output_size = fpn_pool, int(output_size)
        self.batch: Tensor | None = None

    def remember_input(self, module: nn.Module, args: tuple) -> None:
        """Forward pre-hook of the backbone: keep its input (B, P, H, W) for :meth:`forward`."""
        self.batch = args[0]

    def forward(self, features, proposals: list[Tensor], image_shapes) -> Tensor:
        pooled = self.fpn_pool(features, proposals, image_shapes)
        if self.batch is None:
            raise RuntimeError("PixelMaskRoIPool: the backbone's input was not seen")
        pixels = roi_align(self.batch, proposals, 2 * self.output_size, spatial_scale=1.0,
                           sampling_ratio=2, aligned=True)
        return torch.cat([pooled, space_to_depth(pixels, 2)], 1)


class PixelMaskHead(nn.Module):
    """torchvision's mask head and predictor with the RoI's pixels joined at mask resolution.

    Input (N, C + 4·P, M, M) from :class:`PixelMaskRoIPool`. The first C channels pass
    ``MaskRCNNHeads`` (``convs`` 3×3 convolutions of ``width``, dilated by ``dilation``) and a
    2× deconvolution; the pixels, shuffled back to (N, P, 2M, 2M), join them; two 3×3
    convolutions of ``width`` and a 1×1 give (N, K, 2M, 2M) logits (K = ``num_classes``, or 1
    expanded to them with ``shared``). Used as ``mask_head``; the ``mask_predictor`` is then
    ``nn.Identity``.
    """

    def __init__(self, in_channels: int, pixel_channels: int, width: int, convs: int,
                 num_classes: int, *, norm: bool, shared: bool, dilation: int = 1):
        super().__init__()
        self.in_channels, self.num_classes, self.shared = in_channels, num_classes, shared
        norm_layer = nn.BatchNorm2d if norm else None
        self.features = MaskRCNNHeads(in_channels, [width] * convs, dilation,
                                      norm_layer=norm_layer)
        self.upsample = nn.ConvTranspose2d(width, width, 2, 2)
        layers: list[nn.Module] = []
        for k in range(2):
            layers.append(nn.Conv2d((width + pixel_channels) if k == 0 else width, width, 3,
                                    padding=1, bias=not norm))
            layers += [nn.BatchNorm2d(width)] if norm else []
            layers.append(nn.ReLU(inplace=True))
        self.fuse = nn.Sequential(*layers)
        self.logits = nn.Conv2d(width, 1 if shared else num_classes, 1)
        for m in [self.upsample, *self.fuse]:
            if isinstance(m, nn.Conv2d | nn.ConvTranspose2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        nn.init.normal_(self.logits.weight, std=0.01)  # start at p ≈ 0.5 everywhere
        nn.init.zeros_(self.logits.bias)

    def forward(self, x: Tensor) -> Tensor:
        features = nn.functional.relu(self.upsample(self.features(x[:, :self.in_channels])))
        pixels = depth_to_space(x[:, self.in_channels:], 2)
        logits = self.logits(self.fuse(torch.cat([features, pixels], 1)))
        return logits.expand(-1, self.num_classes, -1, -1) if self.shared else logits


def own_class_logits_and_targets(mask_logits: Tensor, proposals: list[Tensor],
                                 gt_masks: list[Tensor], gt_labels: list[Tensor],
                                 matched: list[Tensor]) -> tuple[Tensor, Tensor]:
    """The (R, M, M) logits of each positive RoI's own class and its (R, M, M) target, as
    torchvision's ``maskrcnn_loss`` makes them (arguments as :func:`mask_dice_loss`)."""
    size = mask_logits.shape[-1]
    labels = torch.cat([lab[idx] for lab, idx in zip(gt_labels, matched, strict=True)])
    targets = torch.cat([project_masks_on_boxes(m, p, i, size)
                         for m, p, i in zip(gt_masks, proposals, matched, strict=True)])
    return mask_logits[torch.arange(len(labels), device=labels.device), labels], targets


def mask_dice_loss(mask_logits: Tensor, proposals: list[Tensor], gt_masks: list[Tensor],
                   gt_labels: list[Tensor], matched: list[Tensor]) -> Tensor:
    """Soft Dice loss of the mask head, on torchvision's ``maskrcnn_loss`` arguments.

    ``mask_logits``: (R, K, M, M) of the R positive RoIs; ``proposals``: per image (r, 4)
    xyxy boxes in input pixels; ``gt_masks`` / ``gt_labels``: per image the targets' (n, H, W)
    masks and (n,) labels; ``matched``: per image (r,) target index of each RoI. Targets are
    torchvision's own M×M RoIAlign of the GT mask in each box (``project_masks_on_boxes``).
    Returns the mean over RoIs of 1 − (2·Σ p·t + 1) / (Σ p + Σ t + 1), p the sigmoid of the
    RoI's own class's logits; 0 (with a graph) without RoIs.
    """
    logits, targets = own_class_logits_and_targets(mask_logits, proposals, gt_masks, gt_labels,
                                                   matched)
    if targets.numel() == 0:
        return mask_logits.sum() * 0
    probs = logits.sigmoid()
    overlap = (probs * targets).flatten(1).sum(1)
    total = probs.flatten(1).sum(1) + targets.flatten(1).sum(1)
    return (1 - (2 * overlap + 1) / (total + 1)).mean()


def neighbour_weighted_mask_loss(mask_logits: Tensor, proposals: list[Tensor],
                                 gt_masks: list[Tensor], gt_labels: list[Tensor],
                                 matched: list[Tensor], weight: float) -> Tensor:
    """torchvision's mask BCE with the pixels of other instances weighted 1 + ``weight``.

    Arguments as :func:`mask_dice_loss`. Per RoI, the other instances' share of each of its
    M×M cells is the RoIAlign of the union of the image's target masks minus the RoI's own
    target (both torchvision's ``project_masks_on_boxes``), clipped to [0, 1]. Returns
    mean((1 + weight·others)·BCE) over the RoIs' cells of their own class's logits: with
    ``weight`` 0 exactly torchvision's ``maskrcnn_loss``; 0 (with a graph) without RoIs.
    """
    logits, targets = own_class_logits_and_targets(mask_logits, proposals, gt_masks, gt_labels,
                                                   matched)
    if targets.numel() == 0:
        return mask_logits.sum() * 0
    # the union of an image's (disjoint) visible masks; a sum, so an image without any is 0
    everyone = torch.cat([project_masks_on_boxes(m.sum(0, keepdim=True).clamp(max=1), p,
                                                 torch.zeros_like(i), mask_logits.shape[-1])
                          for m, p, i in zip(gt_masks, proposals, matched, strict=True)])
    others = (everyone - targets).clamp(0, 1)
    bce = nn.functional.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    return ((1 + weight * others) * bce).mean()


class MaskLossRoIHeads(RoIHeads):
    """torchvision's RoIHeads with its mask loss extended while training: the BCE weighted on
    other instances' pixels (``neighbour_weight``, :func:`neighbour_weighted_mask_loss`) and
    ``dice_weight`` × :func:`mask_dice_loss` added. torchvision offers no hook for the mask
    loss: its ``forward`` calls the module function ``roi_heads.maskrcnn_loss``, which is
    swapped for the extended loss during this call only (and restored in ``finally``)."""

    dice_weight: float = 0.0
    neighbour_weight: float = 0.0

    def forward(self, features, proposals, image_shapes, targets=None):
        if not self.training or not (self.dice_weight or self.neighbour_weight):
            return super().forward(features, proposals, image_shapes, targets)
        bce = torchvision_roi_heads.maskrcnn_loss

        def extended(*args):
            base = (neighbour_weighted_mask_loss(*args, self.neighbour_weight)
                    if self.neighbour_weight else bce(*args))
            return base + self.dice_weight * mask_dice_loss(*args) if self.dice_weight else base

        torchvision_roi_heads.maskrcnn_loss = extended
        try:
            return super().forward(features, proposals, image_shapes, targets)
        finally:
            torchvision_roi_heads.maskrcnn_loss = bce


class MaskLossOcclusionOrderRoIHeads(OcclusionOrderRoIHeads, MaskLossRoIHeads):
    """Both ``occlusion_order`` and an extended mask loss (``mask_dice_weight``,
    ``mask_neighbour_weight``): the order loss and roles around it."""


def _heads(cfg: Config, channels: int, num_anchors: int, num_classes: int,
           pixel_channels: int) -> dict:
    """The RPN, box and mask heads of ``cfg.variant`` on ``channels``-wide FPN levels, built in
    torchvision's order (their random init follows it). v2 leaves the box predictor to
    torchvision's ``MaskRCNN`` (``num_classes`` given there). ``cfg.mask_pixels``: the mask
    head of :class:`PixelMaskHead` on ``pixel_channels`` input channels."""
    if cfg.variant == "v2":
        return {
            "rpn_head": RPNHead(channels, num_anchors, conv_depth=2),
            "box_head": FastRCNNConvFCHead((channels, 7, 7), [channels] * 4, [1024],
                                           norm_layer=nn.BatchNorm2d),
            "mask_head": MaskRCNNHeads(channels, [channels] * 4, 1,
                                       norm_layer=nn.BatchNorm2d),
        }
    resolution = 7  # torchvision's box RoIAlign output side
    box, mask = ((SharedBoxPredictor, SharedMaskPredictor) if cfg.shared_heads
                 else (FastRCNNPredictor, MaskRCNNPredictor))
    box_head = (FastRCNNConvFCHead((channels, resolution, resolution),
                                   [channels] * cfg.box_head_convs, [cfg.box_representation_size],
                                   norm_layer=nn.BatchNorm2d if cfg.head_norm else None)
                if cfg.box_head_convs else
                TwoMLPHead(channels * resolution**2, cfg.box_representation_size))
    heads = {"rpn_head": RPNHead(channels, num_anchors), "box_head": box_head,
             "box_predictor": box(cfg.box_representation_size, num_classes)}
    if cfg.mask_pixels:
        return {**heads, "mask_predictor": nn.Identity(),
                "mask_head": PixelMaskHead(channels, pixel_channels, cfg.mask_head_channels,
                                           cfg.mask_head_convs, num_classes,
                                           norm=cfg.head_norm, shared=cfg.shared_heads,
                                           dilation=cfg.mask_head_dilation)}
    return {**heads,
            "mask_head": MaskRCNNHeads(channels, [cfg.mask_head_channels] * cfg.mask_head_convs,
                                       cfg.mask_head_dilation,
                                       norm_layer=nn.BatchNorm2d if cfg.head_norm else None),
            "mask_predictor": mask(cfg.mask_head_channels, cfg.mask_head_channels, num_classes)}


def build(num_classes: int, input_spec: InputSpec | str | int = "rgb",
          config: Config | dict | None = None) -> MaskRCNN:
    """Mask R-CNN for ``num_classes`` classes (background included) on inputs of
    ``input_spec`` (:func:`clutterkit.train.data.as_input_spec`).

    Returns a ``torchvision.models.detection.MaskRCNN`` (see the module docstring) with the
    spec in ``model.input_spec``; loads ``config.weights`` when set.
    """
    cfg = as_config(config)
    spec = as_input_spec(input_spec)
    if num_classes < 2:
        raise UserError(f"Mask R-CNN needs at least one thing class (num_classes {num_classes})")
    if cfg.variant == "v2" and (cfg.shared_heads or cfg.mask_pixels or cfg.occlusion_order
                                or cfg.box_head_convs):
        raise UserError("model.shared_heads, model.mask_pixels, model.occlusion_order and "
                        "model.box_head_convs: v1 heads only (v2 builds its own box predictor, "
                        "box head and mask head)")
    if cfg.occlusion_order and num_classes != 5:
        raise UserError(f"model.occlusion_order names the plant seed's four roles: it needs "
                        f"their 4 classes, not {num_classes - 1}")
    if cfg.variant == "v2" and cfg.backbone != "resnet50":
        raise UserError(f"model.variant v2 exists only for backbone resnet50, not {cfg.backbone}")
    if not 0 <= cfg.trainable_layers <= 5:
        raise UserError(f"model.trainable_layers {cfg.trainable_layers}: expected 0..5")
    if cfg.weights and not is_file_source(cfg.weights) and cfg.backbone != "resnet50":
        raise UserError(f"model.weights={cfg.weights}: torchvision's COCO Mask R-CNN has a "
                        f"resnet50 backbone, not {cfg.backbone}; use model.backbone_weights")
    pretrained = bool(cfg.weights or cfg.backbone_weights)
    frozen = cfg.frozen_bn if cfg.frozen_bn is not None else pretrained
    norm = FrozenBatchNorm2d if frozen else nn.BatchNorm2d
    if cfg.backbone == "mobilenet_v3_large":
        backbone = build_backbone(cfg.backbone, spec, weights=cfg.backbone_weights,
                                  fpn_channels=cfg.fpn_channels, norm_layer=norm,
                                  trainable_layers=None if cfg.trainable_layers == 5
                                  else cfg.trainable_layers)
        levels = 3
    else:
        head_norm = nn.BatchNorm2d if (cfg.variant == "v2" or cfg.head_norm) else None
        backbone = build_backbone(cfg.backbone, spec, weights=cfg.backbone_weights,
                                  fpn_channels=cfg.fpn_channels, norm_layer=norm,
                                  fpn_norm_layer=head_norm,
                                  trainable_layers=cfg.trainable_layers)
        levels = 5
    if len(cfg.anchor_sizes) == levels:
        sizes = tuple((int(s),) for s in cfg.anchor_sizes)
    else:
        sizes = (tuple(int(s) for s in cfg.anchor_sizes),) * levels
    ratios = (tuple(float(r) for r in cfg.aspect_ratios),) * levels
    anchors = AnchorGenerator(sizes, ratios)
    extra = _heads(cfg, backbone.out_channels, anchors.num_anchors_per_location()[0],
                   num_classes, spec.num_channels)
    # torchvision's mask RoI pooling (its feature names "0".."3" are P2..P5) with a
    # configurable output side and levels
    extra["mask_roi_pool"] = MultiScaleRoIAlign(featmap_names=mask_roi_featmaps(cfg),
                                                output_size=cfg.mask_roi_size, sampling_ratio=2)
    mean, std = list(spec.mean), list(spec.std)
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
    model.input_spec = spec
    if cfg.input_stride > 1:
        model.transform.size_divisible = 32 * cfg.input_stride  # whole cells at every level
        model.backbone.body.register_forward_pre_hook(InputPool(cfg.input_stride))
    if cfg.mask_pixels:  # after MaskRCNN(), which accepts only a MultiScaleRoIAlign here
        pool = PixelMaskRoIPool(model.roi_heads.mask_roi_pool, cfg.mask_roi_size)
        model.roi_heads.mask_roi_pool = pool
        model.backbone.register_forward_pre_hook(pool.remember_input)
    if cfg.mask_threshold != 0.5:
        model.roi_heads.mask_predictor.register_forward_hook(MaskLogitShift(cfg.mask_threshold))
    extended_loss = bool(cfg.mask_dice_weight or cfg.mask_neighbour_weight)
    if cfg.occlusion_order:  # same state, the order head added
        model.roi_heads.__class__ = (MaskLossOcclusionOrderRoIHeads if extended_loss
                                     else OcclusionOrderRoIHeads)
        model.roi_heads.order_head = OcclusionOrderHead(spec.num_channels)
        model.backbone.register_forward_pre_hook(model.roi_heads.order_head.remember_input)
    elif extended_loss:
        model.roi_heads.__class__ = MaskLossRoIHeads  # same state, the loss extended in forward
    if extended_loss:
        model.roi_heads.dice_weight = float(cfg.mask_dice_weight)
        model.roi_heads.neighbour_weight = float(cfg.mask_neighbour_weight)
    if cfg.weights:
        load_weights(model, cfg.weights, variant=cfg.variant)
    return model


def load_weights(model: MaskRCNN, source: str | Path, *, variant: str = "v1") -> dict:
    """Load a Mask R-CNN checkpoint into ``model``; mismatched heads stay freshly initialised.

    ``source``: ``COCO_V1`` (or another enum name of torchvision's ``maskrcnn_resnet50_fpn``
    weights, ``_v2`` for ``variant`` v2) or a FILE: a plain state dict (torchvision's COCO
    ``.pth``), ``{"model": state_dict}`` (reference scripts, clutterkit runs) or
    ``{"state_dict": ...}``. A 3-channel first convolution is adapted to the model's input
    spec. Returns ``{"loaded": n, "reinitialised": [keys], "missing": [keys]}``; UserError
    when the file is unreadable, the name unknown, or nothing matches.
    """
    source = str(source)
    if is_file_source(source):
        state, what = read_state_dict(source), f"--weights {source}"
    else:
        what = f"model.weights={source}"
        state = cached_state_dict(weights_enum(COCO_MODELS[variant], source,
                                               what="model.weights"), what="model.weights")
    return load_matching(model, state, source=what,
                         colour_channels=model.input_spec.colour_channels)
