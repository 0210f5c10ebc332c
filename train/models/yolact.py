"""YOLACT++ (Bolya et al.) written from torchvision parts, following torchvision's detection contract.

One-stage instance segmentation: a ResNet-FPN (P3–P7) feeds a *protonet* that predicts ``k``
prototype masks for the whole image at 1/4 resolution, and a head shared over all pyramid
levels that predicts, per anchor, class logits, SSD-coded box offsets and ``k`` mask
coefficients (tanh). An instance mask is ``sigmoid(P · cᵀ)`` cropped by the instance's box.
YOLACT++ adds modulated deformable convolutions in C3–C5 (``torchvision.ops.DeformConv2d``,
zero-initialised offsets), three scales × three aspect ratios of anchors per location, and the
fast mask re-scoring branch (predicted mask IoU; mask score = class score × predicted IoU).
Facts (layer widths, loss weights, thresholds) follow ``shared/notes/models.md`` §1 (the
``dbolya/yolact`` configs); the cucumber seed (``000_ab76e0d81fdef510.txt`` §2.6) uses the
ResNet-50 variant with anchor sizes 48/96/192/384 and ratios 1:1, 1:2, 1:3, 2:1, 3:1, which
this config can express.

Contract (torchvision's, so the shared engine, ``predict`` and evaluation serve it unchanged):

- train mode: ``model(images, targets) -> {"loss_class", "loss_box", "loss_mask",
  "loss_semantic", "loss_mask_iou"}`` (scalar tensors, already weighted; the engine sums them).
  ``images``: list of float tensors C×H×W in [0, 1] (any sizes); ``targets``: list of dicts with
  ``"boxes"`` float N×4 xyxy in that image's pixels, ``"labels"`` int64 N in 1..K (K thing classes;
  the builder's ``num_classes`` = K + 1 counts the background),
  ``"masks"`` uint8 N×H×W, optional ``"iscrowd"`` N.
- eval mode: ``model(images) -> [{"boxes" float N×4 xyxy pixels of the input image, "labels"
  int64 N in 1..K, "scores" float N (class score, × predicted mask IoU when
  re-scoring is on), "masks" float N×1×H×W in [0, 1] (the cropped, upsampled
  ``sigmoid(P·cᵀ)``; ``> 0.5`` is YOLACT's binary mask), "class_scores" float N (the class
  confidence alone)}, ...]``, N ≤ ``max_detections``, sorted by score.

Every image is resized to ``input_size``² (aspect ratio not kept, as YOLACT does) and normalised
with the input spec's mean/std; outputs are mapped back to each image's own pixel size. The
ResNet-FPN comes from :func:`clutterkit.train.models.backbone.build_backbone` (torchvision's
``FeaturePyramidNetwork``: nearest-neighbour top-down sum, 3×3 output convs; P6/P7 are YOLACT's
stride-2 convs on P5). Layers: :mod:`.yolact_heads`; anchors, box coding, Fast NMS:
:mod:`.yolact_boxes`.

Mask re-scoring (issue 20): the IoU head sees *detached* masks exactly as inference returns
them (assembled, cropped by the anchor's own predicted box, upsampled to the input size) and
regresses their IoU with the GT: each positive's with its GT mask, and the best-scoring
non-positive anchors' (``iou_negatives``) best IoU with any GT mask, so it learns that junk
detections are poor. It ends in a sigmoid (an IoU lies in [0, 1]) instead of YOLACT's ReLU,
whose output died at 0 in training while the true IoUs rose (the loss then grew with them),
and its smooth-L1 loss is a mean over the scored masks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.ops import batched_nms, box_iou
from torchvision.ops.misc import FrozenBatchNorm2d

from clutterkit.errors import UserError
from clutterkit.train.data import InputSpec, as_input_spec
from clutterkit.train.models.backbone import InputNormalizer, StridedExtraLevels, build_backbone
from clutterkit.train.models.common import load_matching, model_config, read_state_dict
from clutterkit.train.models.yolact_boxes import (
    BOX_VARIANCES,
    assembled_mask_loss,
    binary_mask_iou,
    crop_masks,
    cxcywh_to_xyxy,
    decode_boxes,
    encode_boxes,
    fast_nms,
    fast_nms_matrix,
    make_anchors,
)
from clutterkit.train.models.yolact_heads import (
    MaskIoUNet,
    ModulatedDeformConv2d,
    PredictionHead,
    ProtoNet,
    to_deformable,
)

__all__ = ["BOX_VARIANCES", "MaskIoUNet", "ModulatedDeformConv2d", "Yolact", "YolactConfig",
           "build_yolact", "decode_boxes", "encode_boxes", "fast_nms", "load_weights",
           "make_anchors"]

PANOPTIC_THRESHOLD = 0.5
"""``clutterkit predict``'s default panoptic threshold: detections overlap, keep confident ones."""


@dataclass
class YolactConfig:
    """Every setting of a YOLACT++ model; defaults are YOLACT++ R50-550 (notes §1)."""

    backbone: Literal["resnet50", "resnet101", "resnet18", "resnet34"] = "resnet50"
    """torchvision ResNet feeding C3–C5 (the seed, 000 §2.6.1, uses ResNet-50 + FPN)."""
    backbone_weights: str | None = None
    """torchvision weights name for the ResNet (e.g. ``IMAGENET1K_V1``, into torch's cache), a
    ResNet state-dict FILE, or null for random initialisation (the default: no downloads)."""
    weights: str | None = None
    """A YOLACT checkpoint file to start from (a clutterkit run checkpoint or a state dict,
    see :func:`load_weights`; tensors whose shape differs stay freshly initialised). null =
    none. ``clutterkit train yolact --weights FILE`` sets it."""
    freeze_bn: bool | None = None
    """Replace the backbone's BatchNorm by FrozenBatchNorm2d (YOLACT freezes BN when the
    per-GPU batch is < 6). null = freeze exactly when ``backbone_weights`` are loaded (frozen
    BN on a random backbone is an identity and trains badly)."""
    fpn_channels: int = field(default=256, metadata={"min": 1})
    """Width of the FPN levels, the protonet and the shared head (256 in YOLACT)."""
    num_prototypes: int = field(default=32, metadata={"min": 1})
    """k, the number of prototype masks (32 in YOLACT; more add duplicates)."""
    input_size: int = field(default=550, metadata={"min": 64})
    """Side of the square network input in pixels (550 in YOLACT; aspect ratio not kept)."""
    anchor_sizes: tuple[float, ...] = (24.0, 48.0, 96.0, 192.0, 384.0)
    """Base anchor side in input pixels per pyramid level P3, P4, …; 3 to 5 entries, one per
    level used (5 = P3–P7, YOLACT's 24…384 at 550 px; 4 = P3–P6, e.g. the seed's 48…384)."""
    anchor_scales: tuple[float, ...] = (1.0, 2 ** (1 / 3), 2 ** (2 / 3))
    """Multipliers of the base size per location (YOLACT++: 1, 2^⅓, 2^⅔)."""
    anchor_ratios: tuple[float, ...] = (1.0, 0.5, 2.0)
    """Aspect ratios w/h per location (YOLACT: 1, ½, 2; the seed: 1, ½, ⅓, 2, 3). The bug-fixed
    ++ anchors: w = s·√r, h = s/√r (no square-anchor quirk)."""
    dcn: bool = True
    """Modulated deformable 3×3 convolutions (DCNv2, zero-initialised offsets) in C3–C5."""
    dcn_interval: int = field(default=1, metadata={"min": 1})
    """Every n-th block of C3–C5 gets a DCN (R50: 1 = all blocks; YOLACT++ R101 uses 3)."""
    rescoring: bool = True
    """The fast mask re-scoring branch (predicts mask IoU; score = class score × IoU)."""
    pos_iou: float = field(default=0.5, metadata={"min": 0, "max": 1})
    """Anchors with IoU ≥ this to a GT box are positives."""
    neg_iou: float = field(default=0.4, metadata={"min": 0, "max": 1})
    """Anchors with best IoU < this are negatives (in between: neutral, ignored)."""
    crowd_iou: float = field(default=0.7, metadata={"min": 0, "max": 1})
    """Anchors with IoU > this to a crowd box are neutral."""
    ohem_negpos_ratio: int = field(default=3, metadata={"min": 0})
    """OHEM: hard negatives kept per positive in the class loss."""
    masks_to_train: int = field(default=100, metadata={"min": 1})
    """At most this many random positives per image enter the mask loss (rescaled)."""
    min_box_size: float = field(default=4.0, metadata={"min": 0})
    """GT boxes narrower or lower than this (input pixels) are dropped in training."""
    discard_mask_area: int = field(default=25, metadata={"min": 0})
    """GT masks under this many prototype pixels are skipped by the mask-IoU loss."""
    iou_negatives: int = field(default=16, metadata={"min": 0})
    """Per image, this many of the highest-scoring anchors that are *not* positives also train
    the mask-IoU head (target: their mask's best IoU with any GT mask), so it sees the poor
    masks inference returns, not only the positives' good ones (ours; YOLACT uses positives
    only)."""
    class_weight: float = field(default=1.0, metadata={"min": 0})
    """Weight of the softmax class loss (C)."""
    box_weight: float = field(default=1.5, metadata={"min": 0})
    """Weight of the smooth-L1 box loss (B)."""
    mask_weight: float = field(default=6.125, metadata={"min": 0})
    """Weight of the mask BCE (M)."""
    semantic_weight: float = field(default=1.0, metadata={"min": 0})
    """Weight of the auxiliary semantic-segmentation loss (S)."""
    mask_iou_weight: float = field(default=25.0, metadata={"min": 0})
    """Weight of the mask-IoU regression of the re-scoring branch (I; a mean over the scored
    masks, see the module docstring)."""
    score_threshold: float = field(default=0.05, metadata={"min": 0, "max": 1})
    """Inference: anchors whose best foreground score is ≤ this are dropped."""
    nms: Literal["fast", "greedy"] = "fast"
    """Inference suppression: YOLACT's Fast NMS, or greedy per-class NMS (for comparison)."""
    nms_iou: float = field(default=0.5, metadata={"min": 0, "max": 1})
    """IoU above which a lower-scored box of the same class is suppressed."""
    top_k: int = field(default=200, metadata={"min": 1})
    """Candidates per class entering NMS."""
    second_threshold: bool = False
    """Also drop NMS survivors scoring ≤ ``score_threshold`` in their class (YOLACT leaves it
    out: +0.2 mAP)."""
    max_detections: int = field(default=100, metadata={"min": 1})
    """Detections kept per image after NMS."""

    def check(self) -> None:
        """Cross-field checks; raise UserError naming the field."""
        if not 3 <= len(self.anchor_sizes) <= 5:
            raise UserError(f"model.anchor_sizes: {len(self.anchor_sizes)} entries; give 3 to 5 "
                            "(one per pyramid level P3, P4, …, P7)")
        if not self.anchor_scales or not self.anchor_ratios:
            raise UserError("model.anchor_scales / model.anchor_ratios: must not be empty")
        if any(r <= 0 for r in self.anchor_ratios) or any(s <= 0 for s in self.anchor_scales):
            raise UserError("model.anchor_ratios / model.anchor_scales: values must be > 0")
        if self.input_size < 64:
            raise UserError(f"model.input_size: {self.input_size}; use at least 64 px "
                            "(YOLACT uses 550)")
        if not 0 < self.neg_iou <= self.pos_iou <= 1:
            raise UserError("model.neg_iou / model.pos_iou: need 0 < neg_iou ≤ pos_iou ≤ 1")
        if self.dcn_interval < 1:
            raise UserError("model.dcn_interval: must be ≥ 1")
        for name in ("fpn_channels", "num_prototypes", "top_k", "max_detections",
                     "masks_to_train"):
            if getattr(self, name) < 1:
                raise UserError(f"model.{name}: must be ≥ 1")


# --------------------------------------------------------------------------- model


class Yolact(nn.Module):
    """YOLACT++ (see the module docstring for inputs and outputs).

    ``num_classes`` counts the background; ``spec``: the input's channels and statistics.
    Parts: ``backbone`` (ResNet C3–C5 + FPN P3…), ``protonet``, ``head``, ``semantic``,
    ``mask_iou`` (None without re-scoring).
    """

    def __init__(self, num_classes: int, spec: InputSpec, cfg: YolactConfig):
        super().__init__()
        self.num_classes, self.input_spec, self.cfg = num_classes, spec, cfg
        self.in_channels = spec.num_channels
        num_things = num_classes - 1
        self.num_things = num_things
        freeze = cfg.freeze_bn if cfg.freeze_bn is not None else cfg.backbone_weights is not None
        extra = StridedExtraLevels(cfg.fpn_channels, len(cfg.anchor_sizes) - 3)
        self.backbone = build_backbone(
            cfg.backbone, spec, weights=cfg.backbone_weights, fpn_channels=cfg.fpn_channels,
            returned_layers=[2, 3, 4], extra_blocks=extra,
            norm_layer=FrozenBatchNorm2d if freeze else nn.BatchNorm2d)
        if cfg.dcn:  # after the weights: the deformable conv starts from the plain one
            body = self.backbone.body
            for layer in (body.layer2, body.layer3, body.layer4):
                for index, block in enumerate(layer):
                    if index % cfg.dcn_interval == 0:
                        block.conv2 = to_deformable(block.conv2)
        self.normalize = InputNormalizer(spec)
        self.protonet = ProtoNet(cfg.fpn_channels, cfg.num_prototypes)
        per_location = len(cfg.anchor_scales) * len(cfg.anchor_ratios)
        self.head = PredictionHead(cfg.fpn_channels, num_things, cfg.num_prototypes,
                                   per_location)
        self.semantic = nn.Conv2d(cfg.fpn_channels, num_things, 1)
        self.mask_iou = MaskIoUNet(num_things) if cfg.rescoring else None
        for module in [extra, self.protonet, self.head, self.semantic, self.mask_iou]:
            if module is None:
                continue
            for m in module.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.xavier_uniform_(m.weight)
                    nn.init.zeros_(m.bias)
        self._anchor_cache: dict[tuple, Tensor] = {}

    # ---- shared forward

    def _anchors(self, levels: list[Tensor]) -> Tensor:
        sizes = [tuple(x.shape[-2:]) for x in levels]
        key = (tuple(sizes), levels[0].device)
        if key not in self._anchor_cache:
            cfg = self.cfg
            self._anchor_cache[key] = make_anchors(sizes, cfg.input_size, cfg.anchor_sizes,
                                                   cfg.anchor_scales, cfg.anchor_ratios
                                                   ).to(levels[0].device)
        return self._anchor_cache[key]

    def _preprocess(self, images: list[Tensor]) -> Tensor:
        size = self.cfg.input_size
        batch = []
        for img in images:
            if img.dim() != 3 or img.shape[0] != self.in_channels:
                raise ValueError(f"expected images of shape {self.in_channels}×H×W, "
                                 f"got {tuple(img.shape)}")
            batch.append(F.interpolate(img[None].float(), size=(size, size), mode="bilinear",
                                       align_corners=False)[0])
        return self.normalize(torch.stack(batch))

    def forward(self, images: list[Tensor], targets: list[dict] | None = None):
        """Train mode: loss dict; eval mode: list of detections (see the module docstring)."""
        if self.training and targets is None:
            raise ValueError("targets are required in train mode")
        x = self._preprocess(images)
        levels = list(self.backbone(x).values())
        protos = self.protonet(levels[0])  # B×k×hp×wp
        box_offsets, logits, coefs = self.head(levels)
        anchors = self._anchors(levels)
        # losses and post-processing run in float32 (BCE is not autocast-safe)
        outputs = [t.float() for t in (levels[0], protos, box_offsets, logits, coefs)]
        with torch.autocast(x.device.type, enabled=False):
            if self.training:
                return self._losses(images, targets, *outputs, anchors)
            return self._detect(images, *outputs[1:], anchors)

    # ---- training

    def _prepare_target(self, image: Tensor, target: dict, proto_hw: tuple[int, int],
                        seg_hw: tuple[int, int]) -> dict:
        size = self.cfg.input_size
        h, w = image.shape[-2:]
        device = image.device
        boxes = target["boxes"].to(device=device, dtype=torch.float32).reshape(-1, 4)
        labels = target["labels"].to(device=device, dtype=torch.int64).reshape(-1)
        masks = target["masks"].to(device)
        if masks.dim() == 4:
            masks = masks[:, 0]
        scale = torch.tensor([size / w, size / h, size / w, size / h], device=device)
        boxes = boxes * scale
        crowd = target.get("iscrowd")
        crowd = (crowd.to(device).reshape(-1).bool() if crowd is not None
                 else torch.zeros(len(labels), dtype=torch.bool, device=device))
        sides = boxes[:, 2:] - boxes[:, :2]
        usable = ~crowd & (sides >= self.cfg.min_box_size).all(1)
        if usable.any() and (labels[usable].min() < 1
                             or labels[usable].max() > self.num_things):
            raise ValueError(f"target labels must be in 1..{self.num_things}")
        if usable.any():
            m = masks[usable].float()[None]
            proto_masks = F.interpolate(m, size=proto_hw, mode="bilinear", align_corners=False,
                                        antialias=True)[0] > 0.5
            seg_masks = F.interpolate(m, size=seg_hw, mode="bilinear", align_corners=False,
                                      antialias=True)[0] > 0.5
            input_masks = F.interpolate(m, size=(size, size), mode="bilinear",
                                        align_corners=False)[0] > 0.5
        else:
            proto_masks = torch.zeros((0, *proto_hw), dtype=torch.bool, device=device)
            seg_masks = torch.zeros((0, *seg_hw), dtype=torch.bool, device=device)
            input_masks = torch.zeros((0, size, size), dtype=torch.bool, device=device)
        return {"boxes": boxes[usable], "labels": labels[usable], "proto_masks": proto_masks,
                "seg_masks": seg_masks, "input_masks": input_masks, "crowd_boxes": boxes[crowd]}

    def _match(self, anchors_xyxy: Tensor, gt: dict) -> tuple[Tensor, Tensor]:
        """Per anchor: class target (0 background, -1 neutral, 1..C) and matched GT index."""
        num_anchors = anchors_xyxy.shape[0]
        device = anchors_xyxy.device
        if len(gt["labels"]) == 0:
            cls_t = torch.zeros(num_anchors, dtype=torch.int64, device=device)
            matched = torch.zeros(num_anchors, dtype=torch.int64, device=device)
        else:
            iou = box_iou(gt["boxes"], anchors_xyxy)  # G×A
            best_iou, matched = iou.max(0)
            best_anchor = iou.argmax(1)
            best_iou[best_anchor] = 2.0  # every GT keeps its best anchor
            matched[best_anchor] = torch.arange(len(best_anchor), device=device)
            cls_t = gt["labels"][matched].clone()
            cls_t[best_iou < self.cfg.pos_iou] = -1
            cls_t[best_iou < self.cfg.neg_iou] = 0
        if len(gt["crowd_boxes"]):
            crowd_iou = box_iou(gt["crowd_boxes"], anchors_xyxy).amax(0)
            cls_t[(cls_t == 0) & (crowd_iou > self.cfg.crowd_iou)] = -1
        return cls_t, matched

    def _losses(self, images, targets, p3, protos, box_offsets, logits, coefs, anchors):
        """The YOLACT++ losses (notes §1 table), each weighted and normalised:

        - C: softmax CE over K+1 classes on positives and the 3·P hardest negatives per image
          (ranked by logsumexp − x₀), ÷ total positives P;
        - B: smooth-L1 on SSD-coded offsets of positives, ÷ P;
        - M: BCE of sigmoid(P·cᵀ) cropped by the matched **GT** box vs the GT mask at
          prototype resolution, summed per mask ÷ GT-box area (prototype px), ≤
          ``masks_to_train`` random positives per image (rescaled), ÷ P;
        - S: 1×1 conv on P3 → K channels, sigmoid BCE vs per-class union masks, ÷ h·w ÷ batch;
        - I (re-scoring on): smooth-L1 of the predicted IoU of the GT class vs the IoU with the
          GT mask of what inference returns: the detached assembled mask cropped by the
          anchor's own detached predicted box, upsampled to the input size, > 0.5; GT masks
          ≤ ``discard_mask_area`` prototype px skipped; mean over the scored masks.
        """
        cfg = self.cfg
        batch = len(images)
        proto_hw, seg_hw = tuple(protos.shape[-2:]), tuple(p3.shape[-2:])
        gts = [self._prepare_target(img, t, proto_hw, seg_hw) for img, t in zip(images, targets, strict=True)]
        anchors_xyxy = cxcywh_to_xyxy(anchors)
        matches = [self._match(anchors_xyxy, gt) for gt in gts]
        cls_t = torch.stack([m[0] for m in matches])  # B×A
        pos = cls_t > 0
        num_pos = pos.sum(1)
        total_pos = num_pos.sum().clamp(min=1).float()

        loss_class = self._class_loss(logits, cls_t, pos, num_pos)

        # box loss: smooth-L1 on SSD-coded offsets of positives
        loss_box = logits.sum() * 0
        loss_mask = logits.sum() * 0
        iou_inputs, iou_targets, iou_labels = [], [], []
        to_proto = torch.tensor([proto_hw[1], proto_hw[0]] * 2, device=p3.device) / cfg.input_size
        for b, (gt, (_, matched)) in enumerate(zip(gts, matches, strict=True)):
            idx = pos[b].nonzero().squeeze(1)
            if idx.numel() == 0:
                continue
            gt_idx = matched[idx]
            encoded = encode_boxes(gt["boxes"][gt_idx], anchors[idx])
            loss_box = loss_box + F.smooth_l1_loss(box_offsets[b, idx], encoded, reduction="sum")

            # mask loss: assembled masks cropped by the GT box, BCE ÷ GT box area
            if idx.numel() > cfg.masks_to_train:
                pick = torch.randperm(idx.numel(), device=idx.device)[: cfg.masks_to_train]
                idx, gt_idx = idx[pick], gt_idx[pick]
            rescale = num_pos[b].float() / idx.numel()
            gt_mask = gt["proto_masks"][gt_idx].float()
            loss_mask = loss_mask + assembled_mask_loss(protos[b], coefs[b, idx], gt["boxes"][gt_idx]
                                               * to_proto, gt_mask) * rescale
            big = gt_mask.sum((1, 2)) > cfg.discard_mask_area
            if self.mask_iou is not None and big.any():
                chosen = idx[big]
                scored, binary = self._masks_as_inferred(protos[b], coefs[b, chosen],
                                                         box_offsets[b, chosen], anchors[chosen])
                iou_targets.append(binary_mask_iou(binary, gt["input_masks"][gt_idx[big]]))
                iou_inputs.append(scored[:, None])
                iou_labels.append(gt["labels"][gt_idx[big]] - 1)
        if self.mask_iou is not None and cfg.iou_negatives:
            for b, gt in enumerate(gts):
                inputs, targets_b, labels_b = self._iou_negatives(
                    gt, pos[b], protos[b], coefs[b], box_offsets[b], logits[b], anchors)
                iou_inputs.append(inputs)
                iou_targets.append(targets_b)
                iou_labels.append(labels_b)

        losses = {"loss_class": loss_class * cfg.class_weight / total_pos,
                  "loss_box": loss_box * cfg.box_weight / total_pos,
                  "loss_mask": loss_mask * cfg.mask_weight / total_pos}

        losses["loss_semantic"] = (self._semantic_loss(p3, gts) * cfg.semantic_weight
                                   / (seg_hw[0] * seg_hw[1]) / batch)
        if self.mask_iou is not None:
            losses["loss_mask_iou"] = (self._iou_loss(iou_inputs, iou_labels, iou_targets)
                                       * cfg.mask_iou_weight)
        return losses

    def _class_loss(self, logits: Tensor, cls_t: Tensor, pos: Tensor, num_pos: Tensor) -> Tensor:
        """Softmax CE (summed) over positives and the ``ohem_negpos_ratio``·P hardest
        negatives per image, ranked by their background loss (logsumexp − x₀)."""
        with torch.no_grad():
            rank_loss = torch.logsumexp(logits, -1) - logits[..., 0]
            rank_loss[pos | (cls_t < 0)] = 0
            order = rank_loss.argsort(1, descending=True)
            rank = order.argsort(1)
            num_neg = (self.cfg.ohem_negpos_ratio * num_pos).clamp(max=cls_t.shape[1] - 1)
            neg = (rank < num_neg[:, None]) & (cls_t == 0)
        chosen = pos | neg
        return F.cross_entropy(logits[chosen], cls_t[chosen], reduction="sum")

    def _semantic_loss(self, p3: Tensor, gts: list[dict]) -> Tensor:
        """Sigmoid BCE (summed) of the 1×1 conv on P3 against each class's union of GT masks."""
        seg_logits = self.semantic(p3)
        seg_t = torch.zeros_like(seg_logits)
        for b, gt in enumerate(gts):
            for label, mask in zip(gt["labels"], gt["seg_masks"], strict=True):
                seg_t[b, label - 1] = torch.maximum(seg_t[b, label - 1], mask.float())
        return F.binary_cross_entropy_with_logits(seg_logits, seg_t, reduction="sum")

    def _iou_loss(self, inputs: list[Tensor], labels: list[Tensor], targets: list[Tensor]
                  ) -> Tensor:
        """Smooth-L1 of the re-scoring head's IoU for each mask's class against its true IoU
        (a zero that keeps the head in the graph when no mask was scored)."""
        if not inputs:
            return sum(p.sum() for p in self.mask_iou.parameters()) * 0
        predicted = self.mask_iou(torch.cat(inputs))
        chosen = predicted.gather(1, torch.cat(labels)[:, None]).squeeze(1)
        return F.smooth_l1_loss(chosen, torch.cat(targets))

    @torch.no_grad()
    def _masks_as_inferred(self, proto: Tensor, coef: Tensor, offsets: Tensor,
                           anchors: Tensor) -> tuple[Tensor, Tensor]:
        """Detached masks of some anchors as inference returns them (the IoU head scores masks,
        it never shapes them). ``proto`` k×hp×wp, ``coef`` n×k, ``offsets`` n×4, ``anchors`` n×4
        cxcywh → (``sigmoid(P·cᵀ)`` cropped by each anchor's own decoded box, float n×hp×wp;
        that mask upsampled to the input size > 0.5, bool n×S×S)."""
        hp, wp = proto.shape[-2:]
        size = self.cfg.input_size
        to_proto = torch.tensor([wp, hp, wp, hp], device=proto.device) / size
        masks = torch.sigmoid(coef @ proto.flatten(1)).view(-1, hp, wp)
        scored = crop_masks(masks, decode_boxes(offsets, anchors) * to_proto)
        binary = F.interpolate(scored[:, None], size=(size, size), mode="bilinear",
                               align_corners=False)[:, 0] > 0.5
        return scored, binary

    @torch.no_grad()
    def _iou_negatives(self, gt: dict, positive: Tensor, proto: Tensor, coefs: Tensor,
                       offsets: Tensor, logits: Tensor, anchors: Tensor):
        """Mask-IoU samples of one image's ``iou_negatives`` best-scoring non-positive anchors:
        (masks n×1×hp×wp, target IoU n = best IoU with any GT mask (0 without GT), predicted
        class n, 0-based)."""
        fg_score, fg_class = logits.softmax(-1)[:, 1:].max(1)
        fg_score = fg_score.masked_fill(positive, -1.0)
        top = fg_score.topk(min(self.cfg.iou_negatives, fg_score.numel())).indices
        scored, binary = self._masks_as_inferred(proto, coefs[top], offsets[top], anchors[top])
        best = torch.zeros(len(top), device=proto.device)
        truth = gt["input_masks"]
        if len(truth):
            for k, mask in enumerate(binary):
                inter = (mask & truth).sum((1, 2)).float()
                union = (mask | truth).sum((1, 2)).float().clamp(min=1)
                best[k] = (inter / union).max()
        return scored[:, None], best, fg_class[top]

    # ---- inference

    def _empty(self, image: Tensor) -> dict:
        h, w = image.shape[-2:]
        device = image.device
        return {"boxes": torch.zeros((0, 4), device=device),
                "labels": torch.zeros(0, dtype=torch.int64, device=device),
                "scores": torch.zeros(0, device=device),
                "masks": torch.zeros((0, 1, h, w), device=device),
                "class_scores": torch.zeros(0, device=device)}

    def _suppress(self, boxes: Tensor, class_scores: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """boxes n×4, class_scores C×n → kept (candidate index, class 0..C-1, score)."""
        cfg = self.cfg
        k = min(cfg.top_k, class_scores.shape[1])
        scores, idx = class_scores.sort(1, descending=True)
        scores, idx = scores[:, :k], idx[:, :k]  # C×k
        classes = torch.arange(class_scores.shape[0], device=boxes.device)[:, None].expand_as(idx)
        if cfg.nms == "fast":
            keep = fast_nms_matrix(boxes[idx], cfg.nms_iou)
            if cfg.second_threshold:
                keep &= scores > cfg.score_threshold
            idx, classes, scores = idx[keep], classes[keep], scores[keep]
        else:
            idx, classes, scores = idx.reshape(-1), classes.reshape(-1), scores.reshape(-1)
            if cfg.second_threshold:
                above = scores > cfg.score_threshold
                idx, classes, scores = idx[above], classes[above], scores[above]
            keep = batched_nms(boxes[idx], scores, classes, cfg.nms_iou)
            idx, classes, scores = idx[keep], classes[keep], scores[keep]
        top = scores.argsort(descending=True)[: cfg.max_detections]
        return idx[top], classes[top], scores[top]

    @torch.no_grad()
    def _detect(self, images, protos, box_offsets, logits, coefs, anchors) -> list[dict]:
        cfg = self.cfg
        size = cfg.input_size
        boxes_all = decode_boxes(box_offsets, anchors)  # B×A×4, input pixels
        probs = logits.softmax(-1)[..., 1:]  # B×A×C
        hp, wp = protos.shape[-2:]
        to_proto = torch.tensor([wp, hp, wp, hp], device=protos.device) / size
        results = []
        for b, image in enumerate(images):
            best, _ = probs[b].max(1)
            candidates = (best > cfg.score_threshold).nonzero().squeeze(1)
            if candidates.numel() == 0:
                results.append(self._empty(image))
                continue
            boxes = boxes_all[b, candidates]
            idx, classes, scores = self._suppress(boxes, probs[b, candidates].t())
            boxes = boxes[idx]
            coef = coefs[b, candidates[idx]]
            masks = torch.sigmoid(coef @ protos[b].flatten(1)).view(-1, hp, wp)
            masks = crop_masks(masks, boxes * to_proto)
            final = scores
            if self.mask_iou is not None and masks.shape[0]:
                predicted_iou = self.mask_iou(masks[:, None]).gather(1, classes[:, None])[:, 0]
                final = scores * predicted_iou
            order = final.argsort(descending=True)
            h, w = image.shape[-2:]
            scale = torch.tensor([w / size, h / size, w / size, h / size], device=boxes.device)
            out_boxes = boxes[order] * scale
            out_boxes[:, 0::2] = out_boxes[:, 0::2].clamp(0, w)
            out_boxes[:, 1::2] = out_boxes[:, 1::2].clamp(0, h)
            full = F.interpolate(masks[order][:, None], size=(h, w), mode="bilinear",
                                 align_corners=False)
            results.append({"boxes": out_boxes, "labels": classes[order] + 1,
                            "scores": final[order], "masks": full.clamp(0, 1),
                            "class_scores": scores[order]})
        return results


Config = YolactConfig
"""The model contract's name for this module's config (see :mod:`clutterkit.train.models`)."""


def as_config(config: YolactConfig | dict | None) -> YolactConfig:
    """A :class:`YolactConfig` from itself, a dict of fields (checked, keys ``model.*`` in
    errors) or None (defaults)."""
    return model_config(YolactConfig, config)


def build_yolact(num_classes: int, input_spec: InputSpec | str | int = "rgb",
                 cfg: YolactConfig | dict | None = None) -> Yolact:
    """A YOLACT++ model for ``num_classes`` classes **including background** (torchvision's
    convention: labels 1..num_classes−1 are things) on inputs of ``input_spec``
    (:func:`clutterkit.train.data.as_input_spec`: rgb, fused, depth, rgbd …). ``cfg``: a
    config, a dict of its fields, or None = YOLACT++ R50-550 with a random backbone (nothing is
    downloaded)."""
    cfg = as_config(cfg)
    spec = as_input_spec(input_spec)
    if num_classes < 2:
        raise UserError(f"YOLACT needs at least one thing class (num_classes {num_classes}, "
                        "background included)")
    model = Yolact(num_classes, spec, cfg)
    if cfg.weights:
        load_weights(model, cfg.weights)
    return model


build = build_yolact
"""The model contract's builder name."""


def load_weights(model: Yolact, path: str | Path) -> dict:
    """Load a YOLACT checkpoint into ``model``; tensors whose shape differs stay as they are.

    Accepts a plain state dict, ``{"model": state_dict}`` (clutterkit runs) or
    ``{"state_dict": ...}``; a ``module.`` prefix (DDP) is stripped. Returns ``{"loaded": n,
    "reinitialised": [keys with another shape], "missing": [keys not in the file]}``;
    UserError when the file is unreadable or nothing matches.
    """
    return load_matching(model, read_state_dict(path), source=f"--weights {path}",
                         colour_channels=model.input_spec.colour_channels)
