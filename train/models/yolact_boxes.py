"""YOLACT's geometry: anchors, SSD box coding, box-cropped masks (and their loss and IoU) and Fast NMS.

Boxes are float tensors in input pixels: ``xyxy`` = (x1, y1, x2, y2), ``cxcywh`` = (centre x,
centre y, width, height). Facts from ``shared/notes/models.md`` §1 (``dbolya/yolact``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

BOX_VARIANCES = (0.1, 0.2)
"""SSD box-coding variances (centre, size), as in YOLACT (notes §1 Prediction head)."""


def make_anchors(feature_sizes: list[tuple[int, int]], input_size: int,
                 sizes: tuple[float, ...], scales: tuple[float, ...],
                 ratios: tuple[float, ...]) -> Tensor:
    """Anchors of all levels: float A×4 (cx, cy, w, h) in input pixels.

    Level ``l`` with an h×w feature map puts anchors at cell centres ((j+½)/w·S, (i+½)/h·S),
    each with len(scales)·len(ratios) boxes of side ``sizes[l]·scale`` and aspect ratio r = w/h
    (w = s·√r, h = s/√r). Order: level, row i, column j, scale, ratio.
    """
    per_level = []
    for (h, w), base in zip(feature_sizes, sizes, strict=True):
        ys = (torch.arange(h, dtype=torch.float32) + 0.5) / h * input_size
        xs = (torch.arange(w, dtype=torch.float32) + 0.5) / w * input_size
        cy, cx = torch.meshgrid(ys, xs, indexing="ij")
        shapes = torch.tensor([[base * s * math.sqrt(r), base * s / math.sqrt(r)]
                               for s in scales for r in ratios], dtype=torch.float32)
        a = shapes.shape[0]
        centres = torch.stack([cx, cy], -1).reshape(-1, 1, 2).expand(-1, a, 2)
        per_level.append(torch.cat([centres, shapes.expand(h * w, a, 2)], -1).reshape(-1, 4))
    return torch.cat(per_level, 0)


def cxcywh_to_xyxy(boxes: Tensor) -> Tensor:
    """(cx, cy, w, h) → (x1, y1, x2, y2), any leading shape."""
    centre, size = boxes[..., :2], boxes[..., 2:]
    return torch.cat([centre - size / 2, centre + size / 2], -1)


def encode_boxes(gt_xyxy: Tensor, anchors: Tensor) -> Tensor:
    """SSD coding of GT boxes (N×4 xyxy) against anchors (N×4 cxcywh), variances (0.1, 0.2)."""
    centre = (gt_xyxy[:, :2] + gt_xyxy[:, 2:]) / 2
    size = (gt_xyxy[:, 2:] - gt_xyxy[:, :2]).clamp(min=1e-3)
    d_centre = (centre - anchors[:, :2]) / (BOX_VARIANCES[0] * anchors[:, 2:])
    d_size = torch.log(size / anchors[:, 2:]) / BOX_VARIANCES[1]
    return torch.cat([d_centre, d_size], 1)


def decode_boxes(offsets: Tensor, anchors: Tensor) -> Tensor:
    """Inverse of :func:`encode_boxes`: offsets (…×A×4) and anchors (A×4 cxcywh) → xyxy."""
    centre = anchors[:, :2] + offsets[..., :2] * BOX_VARIANCES[0] * anchors[:, 2:]
    log_scale = (offsets[..., 2:] * BOX_VARIANCES[1]).clamp(max=math.log(1000.0 / 16))
    size = anchors[:, 2:] * torch.exp(log_scale)
    return torch.cat([centre - size / 2, centre + size / 2], -1)


def crop_masks(masks: Tensor, boxes: Tensor, padding: float = 1.0) -> Tensor:
    """Zero ``masks`` (float N×h×w) outside ``boxes`` (N×4 xyxy in mask pixels, ±``padding``).

    A pixel (row r, column c) is kept when x1 − padding ≤ c < x2 + padding and the same for
    rows, as YOLACT's ``crop``.
    """
    n, h, w = masks.shape
    cols = torch.arange(w, dtype=masks.dtype, device=masks.device).view(1, 1, w)
    rows = torch.arange(h, dtype=masks.dtype, device=masks.device).view(1, h, 1)
    x1, y1, x2, y2 = (boxes[:, i].view(n, 1, 1) for i in range(4))
    inside = ((cols >= x1 - padding) & (cols < x2 + padding)
              & (rows >= y1 - padding) & (rows < y2 + padding))
    return masks * inside


def _batched_iou(a: Tensor, b: Tensor) -> Tensor:
    """IoU of box sets sharing a leading dim: a G×K×4, b G×M×4 (xyxy) → G×K×M."""
    area_a = (a[..., 2] - a[..., 0]).clamp(min=0) * (a[..., 3] - a[..., 1]).clamp(min=0)
    area_b = (b[..., 2] - b[..., 0]).clamp(min=0) * (b[..., 3] - b[..., 1]).clamp(min=0)
    lt = torch.maximum(a[:, :, None, :2], b[:, None, :, :2])
    rb = torch.minimum(a[:, :, None, 2:], b[:, None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    union = area_a[:, :, None] + area_b[:, None, :] - inter
    return inter / union.clamp(min=1e-9)


def fast_nms_matrix(boxes: Tensor, iou_threshold: float) -> Tensor:
    """YOLACT's Fast NMS on per-class candidate lists already sorted by descending score.

    boxes: float C×K×4 xyxy. Returns bool C×K: box j survives when its IoU with every
    higher-scored box of its class (suppressed or not: the deliberate approximation) is
    ≤ ``iou_threshold`` (upper-triangular IoU matrix, column maximum).
    """
    iou = _batched_iou(boxes, boxes).triu(diagonal=1)
    return iou.amax(dim=1) <= iou_threshold


def fast_nms(boxes: Tensor, scores: Tensor, labels: Tensor, iou_threshold: float) -> Tensor:
    """Fast NMS per class on a flat list, torchvision's ``batched_nms`` signature.

    boxes float N×4 xyxy, scores float N, labels int N. Returns int64 indices of the kept
    boxes sorted by descending score. Keeps a subset of what greedy ``batched_nms`` keeps
    (a suppressed box still suppresses), equal when no suppressed box overlaps another.
    """
    if boxes.numel() == 0:
        return torch.empty(0, dtype=torch.int64, device=boxes.device)
    order = torch.argsort(scores, descending=True, stable=True)
    order = order[torch.argsort(labels[order], stable=True)]
    _, group, counts = torch.unique_consecutive(labels[order], return_inverse=True,
                                                return_counts=True)
    starts = torch.cumsum(counts, 0) - counts
    position = torch.arange(order.numel(), device=boxes.device) - starts[group]
    index = torch.full((counts.numel(), int(counts.max())), -1, dtype=torch.int64,
                       device=boxes.device)
    index[group, position] = order
    valid = index >= 0
    padded = boxes[index.clamp(min=0)] * valid[..., None]
    keep = fast_nms_matrix(padded, iou_threshold) & valid
    kept = index[keep]
    return kept[torch.argsort(scores[kept], descending=True, stable=True)]


def binary_mask_iou(a: Tensor, b: Tensor) -> Tensor:
    """IoU (N,) float of bool masks ``a`` and ``b`` (N, H, W); an empty union counts 1 px."""
    inter = (a & b).sum((1, 2)).float()
    return inter / (a | b).sum((1, 2)).float().clamp(min=1)


def assembled_mask_loss(proto: Tensor, coefs: Tensor, gt_box: Tensor, gt_mask: Tensor) -> Tensor:
    """YOLACT's mask loss of one image: the masks assembled from ``proto`` (k, hp, wp) and
    ``coefs`` (N, k), cropped by the matched GT boxes ``gt_box`` (N, 4) xyxy in prototype
    pixels, BCE against ``gt_mask`` (N, hp, wp) summed per mask ÷ its GT box area, summed."""
    hp, wp = proto.shape[-2:]
    assembled = torch.sigmoid(coefs @ proto.flatten(1)).view(-1, hp, wp)
    pred = crop_masks(assembled, gt_box)
    bce = F.binary_cross_entropy(pred.clamp(0, 1), gt_mask, reduction="none").sum((1, 2))
    box_area = ((gt_box[:, 2] - gt_box[:, 0]) * (gt_box[:, 3] - gt_box[:, 1])).clamp(min=1)
    return (bce / box_area).sum()
