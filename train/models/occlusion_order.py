"""Occlusion roles from predicted occlusions: a pairwise occlusion-order head for Mask R-CNN.

The plant seed's roles are relations (002 §3.1): a cutting is *Occluded* when another lies on
it, *Target* when it lies on another and nothing lies on it, *Singularized* when it touches
none; *Remains* is a kind of piece. A box classifier asked for the role sees one RoI, often
without the other cutting (issue 28). Here the detector finds cuttings class-agnostically and
the role follows from the occlusions it predicts between them:

- **Pairs.** Two instances form a pair where their visible masks touch (one dilated by
  :data:`clutterkit.train.data.ROLE_CONTACT_PX` meets the other). The cue to which lies on
  top is local: the occluder's edge runs unbroken along the contact and its drop shadow
  falls on the other. So a pair is seen through :data:`ORDER_POINTS` windows of
  :data:`ORDER_WINDOW_PX` input pixels, one cell per pixel, centred on points spread along
  its contact zone: the normalised input pixels with both masks as two more channels.
- **Head.** :class:`OcclusionOrderHead`, four convolutions and a linear layer, gives 3 logits
  per window, averaged over a pair's windows, for an ordered pair (a, b): none, a lies on b,
  b lies on a. It trains on the GT pairs of each image (``target["occluded_by"]``,
  :func:`clutterkit.train.data.touching_occlusions`), both orders, at most
  :data:`ORDER_MAX_PAIRS` per image, with cross-entropy (``loss_occlusion_order``).
- **Inference** (:class:`OcclusionOrderRoIHeads`): detections are class-agnostic (score =
  1 − background probability, one box per RoI, one NMS across classes). For each pair whose
  pasted masks (p > 0.5) touch, at least one of the two scoring ≥ :data:`ORDER_SCORE`, the
  head's probabilities of (a, b) and of (b, a), its answers swapped, are averaged. The seed's
  rules then hold in probability, over the confident neighbours j of a detection d:
  P(Occluded) = 1 − Π (1 − P(j lies on d)); P(on top) = 1 − Π (1 − P(d lies on j));
  Target = not Occluded and on top, Singularized = neither. Remains is a kind of piece, not
  a relation: its share is the classifier's p(Remains) / (1 − p(bg)), and the cutting roles
  share the rest. Each detection is returned once per role with its score times the role's
  probability (as torchvision returns a box once per class), at most
  ``detections_per_img``. Labels are the seed's classes in
  :data:`clutterkit.synth.sources.SEED_CLASS_NAMES` order (1 Target, 2 Occluded,
  3 Singularized, 4 Remains).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torchvision.models.detection.roi_heads import RoIHeads, paste_masks_in_image
from torchvision.ops import boxes as box_ops
from torchvision.ops import masks_to_boxes, roi_align

from clutterkit.train.data import ROLE_CONTACT_PX

TARGET, OCCLUDED, SINGULARIZED, REMAINS = 1, 2, 3, 4
"""Labels of the seed's roles (SEED_CLASS_NAMES order, contiguous from 1)."""
ORDER_WINDOW_PX = 32
"""Side in input pixels (and cells) of the windows a pair is seen through."""
ORDER_POINTS = 4
"""Windows per pair, centred on points spread along its contact zone."""
ORDER_MAX_PAIRS = 24
"""Ordered GT pairs per image the head trains on (a random subset beyond it)."""
ORDER_SCORE = 0.5
"""Detections at or above this score are the neighbours whose occlusions set the roles."""
PAIR_CHUNK = 32
"""Pairs whose full-image contact zones are formed at once (bounds the memory at 640² px)."""


class OcclusionOrderHead(nn.Module):
    """Windows (K, P + 2, S, S) (normalised pixels, mask a, mask b) → logits (K, 3) of
    (none, a lies on b, b lies on a)."""

    def __init__(self, pixel_channels: int, width: int = 32):
        super().__init__()
        layers: list[nn.Module] = []
        sizes = [pixel_channels + 2, width, 2 * width, 2 * width, 4 * width]
        for k, (cin, cout) in enumerate(zip(sizes, sizes[1:], strict=False)):
            layers += [nn.Conv2d(cin, cout, 3, stride=1 if k == 0 else 2, padding=1, bias=False),
                       nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]
        self.features = nn.Sequential(*layers)
        self.logits = nn.Linear(2 * sizes[-1], 3)
        self.batch: Tensor | None = None

    def remember_input(self, module: nn.Module, args: tuple) -> None:
        """Forward pre-hook of the backbone: keep its normalised input (B, P, H, W)."""
        self.batch = args[0]

    def forward(self, windows: Tensor) -> Tensor:
        x = self.features(windows)
        return self.logits(torch.cat([x.mean((2, 3)), x.amax((2, 3))], 1))

    def pair_logits(self, image_index: int, masks: Tensor, pairs: Tensor,
                    points: Tensor) -> Tensor:
        """(K, 3) logits of ordered ``pairs`` (K, 2) int64 of image ``image_index``'s ``masks``
        (n, H, W) bool, seen through windows centred on ``points`` (K, Q, 2) xy input pixels:
        each window's logits, averaged over the pair's Q windows."""
        if self.batch is None:
            raise RuntimeError("OcclusionOrderHead: the backbone's input was not seen")
        k, q = points.shape[:2]
        centres = points.reshape(-1, 2)
        boxes = torch.cat([centres - ORDER_WINDOW_PX / 2, centres + ORDER_WINDOW_PX / 2], 1)
        index = torch.full((len(boxes), 1), float(image_index), device=boxes.device)
        pixels = roi_align(self.batch, torch.cat([index, boxes], 1), ORDER_WINDOW_PX,
                           aligned=True, sampling_ratio=1)
        planes = masks[:, None].float()
        ab = [roi_align(planes, torch.cat([pairs[:, m].repeat_interleave(q)[:, None].to(boxes),
                                           boxes], 1), ORDER_WINDOW_PX, aligned=True,
                        sampling_ratio=1) for m in (0, 1)]
        return self(torch.cat([pixels, *ab], 1)).reshape(k, q, 3).mean(1)


def contact_pairs(masks: Tensor, candidates: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Ordered pairs (a, b), a ≠ b, of ``masks`` (n, H, W) bool whose masks touch, and points
    spread along each one's contact zone: ((K, 2) int64, (K, Q, 2) float xy input pixels,
    Q = :data:`ORDER_POINTS`, the middles of Q equal runs of the zone's pixels in row-major
    order). With ``candidates`` (n,) bool, only pairs with at least one candidate. Both orders
    are listed: the K/2 pairs (a, b), a < b, first, then the same pairs as (b, a)."""
    n = len(masks)
    empty = (torch.zeros((0, 2), dtype=torch.int64, device=masks.device),
             torch.zeros((0, ORDER_POINTS, 2), device=masks.device))
    if n < 2:
        return empty
    side = 2 * ROLE_CONTACT_PX + 1
    grown = nn.functional.max_pool2d(masks[:, None].float(), side, 1, ROLE_CONTACT_PX)[:, 0] > 0
    a, b = torch.triu_indices(n, n, 1, device=masks.device)
    if candidates is not None:
        keep = candidates[a] | candidates[b]
        a, b = a[keep], b[keep]
    boxes = masks_to_boxes(masks)  # an empty mask's box is all zeros
    near = ((torch.minimum(boxes[a, 2], boxes[b, 2]) + side >= torch.maximum(boxes[a, 0], boxes[b, 0]))
            & (torch.minimum(boxes[a, 3], boxes[b, 3]) + side >= torch.maximum(boxes[a, 1], boxes[b, 1])))
    a, b = a[near], b[near]
    touching, points = [], []
    runs = 2 * torch.arange(ORDER_POINTS, device=masks.device) + 1
    for start in range(0, len(a), PAIR_CHUNK):  # (chunk, H, W) at a time
        i, j = a[start:start + PAIR_CHUNK], b[start:start + PAIR_CHUNK]
        zone = (grown[i] & masks[j]) | (masks[i] & grown[j])
        touching.append(zone.flatten(1).any(1))
        for one in zone[touching[-1]]:
            yx = one.nonzero()
            points.append(yx[runs * len(yx) // (2 * ORDER_POINTS)].flip(1).float())
    if not points:
        return empty
    touch = torch.cat(touching)
    a, b, points = a[touch], b[touch], torch.stack(points)
    return torch.cat([torch.stack([a, b], 1), torch.stack([b, a], 1)]), torch.cat([points, points])


def pair_labels(pairs: Tensor, occluded_by: Tensor) -> Tensor:
    """(K,) int64 classes of ordered ``pairs`` (K, 2): 1 when a lies on b
    (``occluded_by[b, a]``), 2 when b lies on a, 0 otherwise."""
    a, b = pairs[:, 0], pairs[:, 1]
    labels = torch.zeros(len(pairs), dtype=torch.int64, device=pairs.device)
    labels[occluded_by[b, a]] = 1
    labels[occluded_by[a, b]] = 2
    return labels


class OcclusionOrderRoIHeads(RoIHeads):
    """torchvision's RoIHeads plus ``order_head`` (:class:`OcclusionOrderHead`): training adds
    ``loss_occlusion_order``; inference returns class-agnostic detections labelled with the
    roles their predicted occlusions give (module docstring). ``forward`` calls
    ``super().forward``, so it combines with another RoIHeads subclass by inheritance."""

    order_head: OcclusionOrderHead

    def forward(self, features, proposals, image_shapes, targets=None):
        result, losses = super().forward(features, proposals, image_shapes, targets)
        if self.training:
            losses["loss_occlusion_order"] = self.order_loss(targets)
        else:
            result = [self.with_roles(k, det, image_shapes[k]) for k, det in enumerate(result)]
        return result, losses

    def order_loss(self, targets: list[dict]) -> Tensor:
        """Mean cross-entropy of the head on each image's GT pairs (module docstring)."""
        logits, labels = [], []
        for k, t in enumerate(targets):
            if "occluded_by" not in t:
                raise RuntimeError("model.occlusion_order: the targets carry no 'occluded_by' "
                                   "(a dataset of the plant seed's four roles is needed)")
            masks = t["masks"].bool()
            pairs, points = contact_pairs(masks)
            if len(pairs) > ORDER_MAX_PAIRS:
                pick = torch.randperm(len(pairs), device=pairs.device)[:ORDER_MAX_PAIRS]
                pairs, points = pairs[pick], points[pick]
            if len(pairs):
                logits.append(self.order_head.pair_logits(k, masks, pairs, points))
                labels.append(pair_labels(pairs, t["occluded_by"].bool()))
        if not logits:
            return sum(p.sum() for p in self.order_head.parameters()) * 0.0
        return nn.functional.cross_entropy(torch.cat(logits), torch.cat(labels))

    def postprocess_detections(self, class_logits, box_regression, proposals, image_shapes):
        """Class-agnostic detections: per image (boxes (n, 4) xyxy, scores (n,) = 1 − p(bg),
        labels (n,) the best non-background class), one NMS across classes; each one's
        p(Remains) / (1 − p(bg)) is kept in :attr:`remains_share` (a list over images)."""
        counts = [len(p) for p in proposals]
        decoded = self.box_coder.decode(box_regression, proposals)
        probs = nn.functional.softmax(class_logits, -1)
        out_boxes, out_scores, out_labels, shares = [], [], [], []
        for boxes, p, shape in zip(decoded.split(counts), probs.split(counts), image_shapes,
                                   strict=True):
            labels = p[:, 1:].argmax(1) + 1
            boxes = box_ops.clip_boxes_to_image(boxes[torch.arange(len(p)), labels], shape)
            scores = 1.0 - p[:, 0]
            keep = torch.where(scores > self.score_thresh)[0]
            keep = keep[box_ops.remove_small_boxes(boxes[keep], min_size=1e-2)]
            keep = keep[box_ops.nms(boxes[keep], scores[keep], self.nms_thresh)]
            keep = keep[:self.detections_per_img]
            out_boxes.append(boxes[keep])
            out_scores.append(scores[keep])
            out_labels.append(labels[keep])
            shares.append(p[keep, REMAINS] / scores[keep].clamp(min=1e-6))
        self.remains_share = shares
        return out_boxes, out_scores, out_labels

    def with_roles(self, image_index: int, det: dict, shape: tuple[int, int]) -> dict:
        """One image's class-agnostic detections ``det`` (boxes (n, 4), scores (n,), labels
        (n,), masks (n, 1, M, M) probabilities in box frames; :attr:`remains_share` (n,) from
        :meth:`postprocess_detections`) → the same detections once per role, the score times
        that role's probability from the predicted occlusions (module docstring), at most
        ``detections_per_img``, best first."""
        n = len(det["labels"])
        share = self.remains_share[image_index]
        if n == 0:
            return det
        masks = paste_masks_in_image(det["masks"], det["boxes"], shape, padding=1)[:, 0] > 0.5
        confident = (det["scores"] >= ORDER_SCORE).float()
        on = torch.zeros((n, n), device=masks.device)  # [i, j]: P(i lies on j)
        pairs, points = contact_pairs(masks, confident.bool())
        half = len(pairs) // 2
        if half:
            a, b = pairs[:half, 0], pairs[:half, 1]
            probs = self.order_head.pair_logits(image_index, masks, pairs, points).softmax(1)
            # (a, b) and (b, a) with its answers swapped ask the same question: average them
            answer = (probs[:half] + probs[half:][:, [0, 2, 1]]) / 2
            on[a, b], on[b, a] = answer[:, 1], answer[:, 2]
        occluded = 1 - torch.prod(1 - on * confident[:, None], 0)   # a confident one on it
        on_top = 1 - torch.prod(1 - on * confident[None, :], 1)     # on a confident one
        cutting = 1 - share
        role_probs = torch.stack([cutting * (1 - occluded) * on_top, cutting * occluded,
                                  cutting * (1 - occluded) * (1 - on_top), share], 1)
        scores = (det["scores"][:, None] * role_probs).flatten()
        index = torch.arange(n, device=masks.device).repeat_interleave(4)
        labels = torch.tensor([TARGET, OCCLUDED, SINGULARIZED, REMAINS],
                              device=masks.device).repeat(n)
        keep = torch.where(scores > self.score_thresh)[0]
        keep = keep[scores[keep].argsort(descending=True)][:self.detections_per_img]
        out = {k: v[index[keep]] for k, v in det.items()}
        out["scores"], out["labels"] = scores[keep], labels[keep].to(det["labels"].dtype)
        return out
