"""AdaptIS-like point-proposal instance segmentation with panoptic output.

The plant seed (``002_5fee67a01e17e683.txt`` §3.3, §4.1) segments overlapped cuttings with
AdaptIS: given an image and a point, a class-agnostic network returns the mask of the object
at that point; a point-proposal head picks the points; a semantic head gives the classes.
Facts from ``../shared/notes/models.md`` §2; the code is our own. Parts::

    image ─ backbone (once per image) ─ F (C × h × w, stride 4 or 1)
       F ─ semantic head ─ K+1 logits (0 = stuff/background, 1..K = thing classes)
       F.detach() ─ proposal head ─ 1 logit per pixel (stage 2 only)
       F(point) ─ controller MLP ─ style w
       [F, relative CoordConv(point)] ─ convs ─ AdaIN(w) ─ conv ─ 1 × 1 ─ mask logit  (per point)

Training (``model.train()``; ``model(images, targets) -> dict of scalar losses``):
- ``stage="full"``: backbone, controller, instance head and semantic head learn from a
  normalised focal loss on the masks of ``points_per_image`` points sampled on random objects
  (γ 2) and a softmax normalised focal loss on the semantic map (γ 1, weight 0.75).
- ``stage="proposals"``: everything but the proposal head is frozen (``requires_grad`` off,
  kept in eval mode); points sampled on objects are scored by the mask they yield,
  ``IoU(mask > mask_threshold, GT) × mean prob inside GT``; the best ~70 % of each object's
  points get soft labels 0.7–1.0, the rest 0, and the head learns them with BCE.

Inference (``model.eval()``; ``model(images) -> list of dicts``), per image:
candidate points are the local maxima of the proposal map (blurred, zeroed where the thing
probability is below ``thing_threshold``), or random free thing pixels when the proposal head
was never trained (``sampling="auto"``); greedy: skip occupied points, accept a mask whose
area is at least ``min_area`` and whose overlap with the occupied pixels is below
``max_overlap``, keep only its free pixels, mark it occupied, up to ``max_instances``. The
class is the argmax of the semantic head's mean thing probabilities inside the mask.

Output dict (all at the input image's pixel size H × W):
``boxes`` float (N, 4) xyxy pixels (x2, y2 exclusive), ``labels`` int64 (N,) in 1..K,
``scores`` float (N,), ``masks`` float (N, 1, H, W) with values 0 or 1 (never overlapping),
``points`` float (N, 2) the (x, y) query pixel of each instance, and ``semantic`` int64
(H, W): the panoptic class map, each instance's pixels = its label, all else 0 (stuff).
Since the masks never overlap, ``clutterkit predict`` paints them into the panoptic PNG as
they are (``clutterkit.train.predict.panoptic_segments``) with the background as stuff; use
``--panoptic-threshold 0`` there to keep every accepted instance. ``score`` = the mask's mean
instance probability × its class's mean semantic probability.

Stages with the engine: stage 1 ``clutterkit train adaptis --data D --out R1``; stage 2 a new
run from stage 1's weights, ``clutterkit train adaptis --data D --out R2 --weights
R1/checkpoints/last.pt --set model.stage=proposals`` (the optimizer of a resumed stage-1 run
holds other parameters, so stage 2 starts a run of its own).

Choices of ours (not in the references), in :mod:`.adaptis_layers`: GroupNorm blocks, AdaIN
without bias, the instance head's first conv split into a per-image and a per-point term.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.ops import masks_to_boxes

from clutterkit.errors import UserError
from clutterkit.train.data import InputSpec, as_input_spec
from clutterkit.train.models.adaptis_greedy import GreedySelector, Segmentation
from clutterkit.train.models.adaptis_layers import (
    AdaIN,
    Controller,
    InstanceHead,
    UNetFeatures,
    conv_head,
    conv_relu_norm,
    normalized_focal_loss_sigmoid,
    normalized_focal_loss_softmax,
    proposal_labels,
    relative_coord_features,
    sample_point_features,
)
from clutterkit.train.models.backbone import InputNormalizer, build_backbone
from clutterkit.train.models.common import load_matching, model_config, read_state_dict

__all__ = ["AdaIN", "AdaptIS", "AdaptISConfig", "GreedySelector", "Segmentation",
           "build_adaptis", "load_weights", "normalized_focal_loss_sigmoid", "proposal_labels",
           "relative_coord_features"]


PANOPTIC_THRESHOLD = 0.0
"""``clutterkit predict`` default: greedy inference already selected non-overlapping masks."""


@dataclass
class AdaptISConfig:
    """Parameters of the AdaptIS-like model (defaults: notes/models.md §2, Toy model)."""

    # --- architecture
    backbone: Literal["resnet50", "resnet18", "resnet34", "resnet101", "unet"] = "resnet50"
    """Feature extractor: a torchvision ResNet + FPN (its stride-4 P2 level;
    :func:`clutterkit.train.models.backbone.build_backbone`) or the Toy U-Net (full
    resolution)."""
    backbone_weights: str | None = None
    """ResNet start: a torchvision enum name (``IMAGENET1K_V1``…, into torch's cache) or a
    FILE of its state dict. None = random init (nothing downloaded). Not for ``unet``."""
    fpn_channels: int = 256
    """Channels of the ResNet's FPN (torchvision: 256), reduced to ``feature_channels``."""
    unet_width: int = 32
    """Channels of the U-Net's first level, doubled per level (Toy: 32 → 512)."""
    unet_depth: int = 4
    """Down-sampling blocks of the U-Net (Toy: 4)."""
    feature_channels: int = 64
    """Channels of the feature map F every head reads."""
    controller_channels: int = 128
    """Width of the controller MLP and of the style vector (Cityscapes: Dense 128)."""
    controller_layers: int = 3
    """Linear + ReLU layers of the controller (Cityscapes: 3)."""
    head_channels: int = 32
    """Channels of the instance-selection convs before AdaIN (Toy: 32); half after it."""
    head_layers: int = 3
    """3 × 3 convs of the instance head before AdaIN (Toy: 3)."""
    norm_radius: float = 42.0
    """Relative CoordConv radius in input pixels (Toy 42 px at 128 px; Cityscapes 280)."""
    logit_scale: float = 0.2
    """Instance logit rescale ``scale · x + bias`` (Toy: ``0.2 x − 1.7``, a background prior)."""
    logit_bias: float = -1.7
    """See ``logit_scale``."""
    weights: str | None = None
    """A clutterkit AdaptIS checkpoint to start from (e.g. stage 1's for ``stage=proposals``);
    tensors of mismatched shape stay freshly initialised. None = random init."""

    # --- training
    stage: Literal["full", "proposals"] = "full"
    """``full``: train backbone + heads (stage 1); ``proposals``: train only the proposal
    head, all else frozen (stage 2, seed 002 §4.1: 230 + 15 epochs)."""
    points_per_image: int = 12
    """Stage 1: query points per image, each on a random object (Toy 12; Cityscapes 6)."""
    proposal_objects_per_image: int = 1
    """Stage 2: objects sampled per image (Toy: 1)."""
    proposal_points_per_object: int = 32
    """Stage 2: points sampled on each of those objects (Toy 32; Cityscapes 48)."""
    mask_focal_gamma: float = 2.0
    """γ of the instance masks' sigmoid normalised focal loss (notes §2)."""
    mask_focal_alpha: float = 0.5
    """α of the instance focal loss (Toy 0.5; Cityscapes 0.25)."""
    semantic_focal_gamma: float = 1.0
    """γ of the semantic head's softmax normalised focal loss (notes §2)."""
    mask_loss_weight: float = 1.0
    """Weight of ``loss_mask`` (notes §2: 1)."""
    semantic_loss_weight: float = 0.75
    """Weight of ``loss_semantic`` (notes §2: 0.75)."""
    proposal_loss_weight: float = 1.0
    """Weight of ``loss_proposal`` (stage 2)."""
    proposal_percentile: float = 30.0
    """Stage 2 labels: points scoring above ``0.95 ×`` this percentile of their object's
    scores are positives (0.99 × min when the spread is below 0.1), notes §2."""

    # --- inference
    sampling: Literal["auto", "proposals", "random"] = "auto"
    """Candidate points: proposal-map maxima, random free thing pixels, or ``auto`` (the
    proposal map once stage 2 has trained the head, random before)."""
    max_instances: int = 100
    """Most instances returned per image."""
    max_iterations: int = 100
    """Most greedy steps per image (candidates tried or random draws; Toy ≤ 100)."""
    mask_threshold: float = 0.4
    """Instance probability above which a pixel belongs to the mask (Toy thresh1 0.4)."""
    min_area: int = 10
    """Smallest accepted mask, pixels at the input size (AdaptIS: 10 px)."""
    max_overlap: float = 0.5
    """Largest accepted share of a new mask already occupied (Toy thresh2 0.5)."""
    thing_threshold: float = 0.3
    """Proposals/random points only where 1 − P(stuff) ≥ this (Toy ithresh 0.3)."""
    peak_threshold: float = 0.2
    """Smallest proposal score of a candidate local maximum."""
    peak_window: int = 5
    """Side (pixels, odd) of the window a proposal local maximum must dominate."""
    proposal_blur: int = 3
    """Side (pixels, odd) of the box blur applied to the proposal map (1 = none)."""
    random_points_per_step: int = 5
    """Random sampling: points drawn per step; the best of their masks is tried (AdaptIS 5–7)."""
    point_batch_size: int = 8
    """Query points whose masks are computed together (speed only)."""
    inference_seed: int = 0
    """Seed of the random point sampler (a fresh generator per image: deterministic)."""

    def check(self) -> None:
        """Cross-field checks; raise :class:`UserError` naming the field."""
        for name in ("unet_width", "unet_depth", "feature_channels", "controller_channels",
                     "controller_layers", "head_channels", "head_layers", "points_per_image",
                     "proposal_objects_per_image", "proposal_points_per_object",
                     "max_instances", "max_iterations", "random_points_per_step",
                     "point_batch_size"):
            if getattr(self, name) < 1:
                raise UserError(f"adaptis config {name}={getattr(self, name)}: must be ≥ 1")
        if self.norm_radius <= 0:
            raise UserError(f"adaptis config norm_radius={self.norm_radius}: must be > 0 pixels")
        for name in ("mask_threshold", "max_overlap", "thing_threshold", "peak_threshold"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise UserError(f"adaptis config {name}={getattr(self, name)}: must be in [0, 1]")
        for name in ("peak_window", "proposal_blur"):
            if getattr(self, name) < 1 or getattr(self, name) % 2 == 0:
                raise UserError(f"adaptis config {name}={getattr(self, name)}: must be odd ≥ 1")
        if not 0.0 < self.proposal_percentile < 100.0:
            raise UserError(f"adaptis config proposal_percentile={self.proposal_percentile}: "
                            "must be in (0, 100)")


# ----------------------------------------------------------------------------- backbones


class ResNetFPNFeatures(nn.Module):
    """A ResNet + FPN (:func:`~clutterkit.train.models.backbone.build_backbone`) → its P2
    level → 3 × 3 conv: float (B, C, H, W) normalised → (B, ``out_channels``, H/4, W/4)."""

    stride = 4
    size_divisor = 32

    def __init__(self, spec: InputSpec, cfg: AdaptISConfig):
        super().__init__()
        self.fpn = build_backbone(cfg.backbone, spec, weights=cfg.backbone_weights,
                                  fpn_channels=cfg.fpn_channels)
        self.reduce = conv_relu_norm(self.fpn.out_channels, cfg.feature_channels)

    def forward(self, x: Tensor) -> Tensor:
        return self.reduce(self.fpn(x)["0"])


# ----------------------------------------------------------------------------- the model


class AdaptIS(nn.Module):
    """AdaptIS-like model; see the module docstring for the train/eval contract.

    ``num_classes``: semantic classes *including* the stuff/background class 0, i.e. the
    thing classes K plus one (labels 1..K). ``spec``: the input's channels and statistics.
    """

    def __init__(self, num_classes: int, spec: InputSpec, cfg: AdaptISConfig):
        super().__init__()
        self.num_classes, self.input_spec, self.cfg = num_classes, spec, cfg
        self.in_channels = in_channels = spec.num_channels
        if cfg.backbone == "unet":
            self.backbone: nn.Module = UNetFeatures(in_channels, cfg.unet_width, cfg.unet_depth,
                                                    cfg.feature_channels)
        else:
            self.backbone = ResNetFPNFeatures(spec, cfg)
        self.stride = self.backbone.stride
        channels = cfg.feature_channels
        self.semantic_head = conv_head(channels, channels, num_classes)
        self.controller = Controller(channels, cfg.controller_channels, cfg.controller_layers)
        self.instance_head = InstanceHead(channels, cfg.head_channels, cfg.head_layers,
                                          cfg.controller_channels, cfg.logit_scale, cfg.logit_bias)
        self.proposal_head = conv_head(channels, max(channels // 2, 1), 1)
        self.normalize = InputNormalizer(spec)
        self.register_buffer("proposals_trained", torch.zeros((), dtype=torch.bool))
        self._freeze_for_stage()

    # ---- stage handling

    def _freeze_for_stage(self) -> None:
        """Stage 1 trains all but the proposal head; stage 2 trains only the proposal head.
        Frozen parameters have ``requires_grad`` off (so no optimizer ever moves them)."""
        for name, param in self.named_parameters():
            in_proposal_head = name.startswith("proposal_head.")
            param.requires_grad_(in_proposal_head == (self.cfg.stage == "proposals"))

    def train(self, mode: bool = True) -> AdaptIS:
        """Like :meth:`nn.Module.train`, but stage 2 keeps the frozen parts in eval mode
        (the ResNet's BatchNorm statistics stay those of stage 1)."""
        super().train(mode)
        if mode and self.cfg.stage == "proposals":
            for name, child in self.named_children():
                if name != "proposal_head":
                    child.eval()
        return self

    # ---- shared pieces

    def prepare(self, images: list[Tensor]) -> tuple[Tensor, list[tuple[int, int]]]:
        """Normalise images (C, H, W) float in [0, 1] and zero-pad them bottom/right into one
        batch (B, C, Hp, Wp), Hp and Wp multiples of the backbone's size divisor.
        Returns the batch and each image's (H, W)."""
        if not images:
            raise ValueError("AdaptIS got an empty list of images")
        for image in images:
            if image.dim() != 3 or image.shape[0] != self.in_channels:
                raise ValueError(f"AdaptIS expects images of shape ({self.in_channels}, H, W), "
                                 f"got {tuple(image.shape)}")
        sizes = [(int(im.shape[-2]), int(im.shape[-1])) for im in images]
        divisor = self.backbone.size_divisor
        height = -(-max(h for h, _ in sizes) // divisor) * divisor
        width = -(-max(w for _, w in sizes) // divisor) * divisor
        batch = images[0].new_zeros(len(images), self.in_channels, height, width)
        for k, image in enumerate(images):
            h, w = sizes[k]
            batch[k, :, :h, :w] = self.normalize(image[None])[0]
        return batch, sizes

    def _to_input_size(self, maps: Tensor) -> Tensor:
        """Upsample (N, K, h, w) stride-s maps to the padded input size (N, K, h·s, w·s)."""
        if self.stride == 1:
            return maps
        return F.interpolate(maps, scale_factor=self.stride, mode="bilinear", align_corners=False)

    def instance_logits(self, features: Tensor, points: Tensor,
                        image_part: Tensor | None = None) -> Tensor:
        """Mask logits of query ``points`` float (P, 2) ``(x, y)`` input pixels on one image's
        feature map ``features`` (C, h, w). Returns float (P, h·s, w·s) at the padded input
        size. ``image_part``: ``instance_head.image_part(features)`` when already computed
        (it is the same for every point of an image). The backbone is not run here."""
        if image_part is None:
            image_part = self.instance_head.image_part(features[None])[0]
        style = self.controller(sample_point_features(features, points, self.stride))
        height, width = features.shape[-2:]
        coords = relative_coord_features(points.float(), height, width, self.stride,
                                         self.cfg.norm_radius)
        logits = self.instance_head(image_part, coords, style)
        return self._to_input_size(logits[:, None])[:, 0]

    @staticmethod
    def _sample_points(mask: Tensor, count: int) -> Tensor:
        """``count`` uniform random pixels (x, y) float of a non-empty bool mask (H, W)."""
        ys, xs = torch.nonzero(mask, as_tuple=True)
        pick = torch.randint(len(ys), (count,), device=mask.device)
        return torch.stack([xs[pick], ys[pick]], dim=1).float()

    # ---- forward

    def forward(self, images: list[Tensor], targets: list[dict] | None = None):
        """Train mode: ``(images, targets) -> {"loss_mask", "loss_semantic"}`` (stage full)
        or ``{"loss_proposal"}`` (stage proposals). Eval mode: ``images -> list of dicts``
        (see the module docstring). ``images``: float (C, H, W) in [0, 1]; ``targets``:
        ``{"masks" uint8 (N, H, W), "labels" int64 (N,) in 1..K, ...}``."""
        if self.training:
            if targets is None:
                raise ValueError("AdaptIS in train mode needs targets")
            if self.cfg.stage == "proposals":
                return self._proposal_losses(images, targets)
            return self._stage1_losses(images, targets)
        return self.predict(images)

    def _valid_and_semantic_targets(self, batch: Tensor, sizes, targets):
        """Per-image valid-pixel map (B, Hp, Wp) float and semantic class ids (B, Hp, Wp)."""
        b, _, height, width = batch.shape
        valid = batch.new_zeros(b, height, width)
        semantic = torch.zeros(b, height, width, dtype=torch.int64, device=batch.device)
        for k, ((h, w), target) in enumerate(zip(sizes, targets, strict=True)):
            valid[k, :h, :w] = 1
            masks = target["masks"].to(batch.device).bool()
            for mask, label in zip(masks, target["labels"].to(batch.device), strict=True):
                semantic[k, :h, :w][mask] = int(label)
        return valid, semantic

    def _stage1_losses(self, images: list[Tensor], targets: list[dict]) -> dict[str, Tensor]:
        cfg = self.cfg
        batch, sizes = self.prepare(images)
        features = self.backbone(batch)
        valid, semantic_target = self._valid_and_semantic_targets(batch, sizes, targets)
        semantic_logits = self._to_input_size(self.semantic_head(features))
        loss_semantic = normalized_focal_loss_softmax(semantic_logits, semantic_target, valid,
                                                      cfg.semantic_focal_gamma)
        mask_losses = []
        for k, target in enumerate(targets):
            masks = target["masks"].to(batch.device).bool()
            masks = masks[masks.flatten(1).any(dim=1)] if len(masks) else masks
            if len(masks) == 0:
                continue
            chosen = torch.randint(len(masks), (cfg.points_per_image,), device=batch.device)
            points = torch.cat([self._sample_points(masks[i], 1) for i in chosen.tolist()])
            logits = self.instance_logits(features[k], points)
            h, w = sizes[k]
            gt = batch.new_zeros(len(chosen), *logits.shape[-2:])
            gt[:, :h, :w] = masks[chosen].to(gt.dtype)
            mask_losses.append(normalized_focal_loss_sigmoid(
                logits, gt, valid[k].expand_as(gt), cfg.mask_focal_gamma, cfg.mask_focal_alpha))
        if mask_losses:
            loss_mask = torch.stack(mask_losses).mean()
        else:  # no object in the batch: keep every trained parameter in the graph (DDP)
            centre = batch.new_tensor([[batch.shape[-1] / 2, batch.shape[-2] / 2]])
            loss_mask = self.instance_logits(features[0], centre).sum() * 0.0
        return {"loss_mask": loss_mask * cfg.mask_loss_weight,
                "loss_semantic": loss_semantic * cfg.semantic_loss_weight}

    def _proposal_losses(self, images: list[Tensor], targets: list[dict]) -> dict[str, Tensor]:
        cfg = self.cfg
        self.proposals_trained.fill_(True)
        batch, sizes = self.prepare(images)
        with torch.no_grad():
            features = self.backbone(batch)
        proposal_logits = self.proposal_head(features.detach())[:, 0]  # B, h, w
        logits_at_points, labels = [], []
        for k, target in enumerate(targets):
            masks = target["masks"].to(batch.device).bool()
            masks = masks[masks.flatten(1).any(dim=1)] if len(masks) else masks
            if len(masks) == 0:
                continue
            h, w = sizes[k]
            count = min(cfg.proposal_objects_per_image, len(masks))
            for i in torch.randperm(len(masks), device=batch.device)[:count].tolist():
                points = self._sample_points(masks[i], cfg.proposal_points_per_object)
                with torch.no_grad():
                    prob = torch.sigmoid(self.instance_logits(features[k], points))[:, :h, :w]
                    gt = masks[i][None]
                    hard = prob > cfg.mask_threshold
                    iou = (hard & gt).flatten(1).sum(1) / (hard | gt).flatten(1).sum(1).clamp_min(1)
                    inside = (prob * gt).flatten(1).sum(1) / gt.sum().clamp_min(1)
                    labels.append(proposal_labels((iou * inside).float(), cfg.proposal_percentile))
                sampled = sample_point_features(proposal_logits[k][None], points, self.stride)
                logits_at_points.append(sampled[:, 0].float())
        if not labels:  # no object in the batch: a zero loss that still reaches the head
            return {"loss_proposal": proposal_logits.sum() * 0.0}
        loss = F.binary_cross_entropy_with_logits(torch.cat(logits_at_points), torch.cat(labels))
        return {"loss_proposal": loss * cfg.proposal_loss_weight}

    # ---- inference

    def uses_proposals(self) -> bool:
        """Whether inference takes candidates from the proposal map (see ``sampling``)."""
        if self.cfg.sampling == "auto":
            return bool(self.proposals_trained)
        return self.cfg.sampling == "proposals"

    @torch.no_grad()
    def predict(self, images: list[Tensor]) -> list[dict[str, Tensor]]:
        """Eval-mode inference (the backbone once per batch; the light head per point)."""
        batch, sizes = self.prepare(images)
        features = self.backbone(batch)
        semantic = torch.softmax(self._to_input_size(self.semantic_head(features)), dim=1)
        use_proposals = self.uses_proposals()
        proposals = (torch.sigmoid(self._to_input_size(self.proposal_head(features)))[:, 0]
                     if use_proposals else None)
        outputs = []
        for k, (h, w) in enumerate(sizes):
            sem = semantic[k, :, :h, :w]
            prop = proposals[k, :h, :w] if proposals is not None else None
            seg = self.segment_image(features[k], sem, prop)
            outputs.append(self.assemble(seg, sem))
        return outputs

    def candidate_points(self, thing_prob: Tensor, proposal_map: Tensor) -> Tensor:
        """Proposal local maxima (x, y) int64 (M, 2), best first, at most ``max_iterations``.

        ``thing_prob``, ``proposal_map``: float (H, W). The map is zeroed where
        ``thing_prob < thing_threshold``, box-blurred, and a pixel is a candidate when it
        equals the maximum of its ``peak_window`` neighbourhood and ≥ ``peak_threshold``.
        """
        cfg = self.cfg
        score = proposal_map * (thing_prob >= cfg.thing_threshold)
        if cfg.proposal_blur > 1:
            score = F.avg_pool2d(score[None, None], cfg.proposal_blur, stride=1,
                                 padding=cfg.proposal_blur // 2, count_include_pad=False)[0, 0]
        peaks = F.max_pool2d(score[None, None], cfg.peak_window, stride=1,
                             padding=cfg.peak_window // 2)[0, 0]
        is_peak = (score >= peaks) & (score >= cfg.peak_threshold) & (score > 0)
        ys, xs = torch.nonzero(is_peak, as_tuple=True)
        order = torch.argsort(score[ys, xs], descending=True)[: cfg.max_iterations]
        return torch.stack([xs[order], ys[order]], dim=1)

    def segment_image(self, features: Tensor, semantic_prob: Tensor,
                      proposal_map: Tensor | None) -> Segmentation:
        """Greedy instances of one image.

        ``features`` (C, h, w) from the backbone; ``semantic_prob`` float (K+1, H, W) at the
        input size; ``proposal_map`` float (H, W) or None for random sampling.

        Proposals: candidates best first; masks of a chunk of free candidates are computed
        together (``point_batch_size``); a candidate covered by a mask accepted earlier in the
        same chunk is dropped unjudged. Random: each step draws ``random_points_per_step``
        free thing pixels not drawn before, offers the mask with the highest mean probability,
        and never draws again inside a mask that was refused; it ends after
        ``max_iterations`` steps or when no free thing pixel is left.
        """
        cfg = self.cfg
        height, width = semantic_prob.shape[-2:]
        thing_prob = 1.0 - semantic_prob[0]
        image_part = self.instance_head.image_part(features[None])[0]
        selector = GreedySelector(height, width, features.device, cfg.mask_threshold,
                                  cfg.min_area, cfg.max_overlap)
        if proposal_map is not None:
            queue = self.candidate_points(thing_prob, proposal_map).tolist()
            while queue and len(selector.masks) < cfg.max_instances:
                chunk: list[list[int]] = []
                while queue and len(chunk) < cfg.point_batch_size:
                    x, y = queue.pop(0)
                    if not selector.is_occupied(x, y):
                        chunk.append([x, y])
                if not chunk:
                    break
                probs = self._instance_probs(features, image_part, chunk, height, width)
                for (x, y), prob in zip(chunk, probs, strict=True):
                    selector.offer(x, y, prob)
                    if len(selector.masks) >= cfg.max_instances:
                        break
            return selector.result()

        generator = torch.Generator().manual_seed(cfg.inference_seed)
        tried = torch.zeros(height, width, dtype=torch.bool, device=features.device)
        for _ in range(cfg.max_iterations):
            if len(selector.masks) >= cfg.max_instances:
                break
            free = (thing_prob >= cfg.thing_threshold) & ~selector.occupied & ~tried
            ys, xs = torch.nonzero(free, as_tuple=True)
            if len(ys) == 0:
                break
            pick = torch.randperm(len(ys), generator=generator)[: cfg.random_points_per_step]
            pick = pick.to(ys.device)
            chunk = torch.stack([xs[pick], ys[pick]], dim=1).tolist()
            tried[ys[pick], xs[pick]] = True
            probs = self._instance_probs(features, image_part, chunk, height, width)
            hard = probs > cfg.mask_threshold
            quality = (probs * hard).flatten(1).sum(1) / hard.flatten(1).sum(1).clamp_min(1)
            best = int(torch.argmax(quality))
            if not selector.offer(chunk[best][0], chunk[best][1], probs[best]):
                tried |= hard[best]  # a region that gave a rejected mask is not drawn again
        return selector.result()

    def _instance_probs(self, features: Tensor, image_part: Tensor, points: list[list[int]],
                        height: int, width: int) -> Tensor:
        """Instance probabilities (P, H, W) of integer query pixels ``points`` [[x, y], ...]."""
        query = torch.tensor(points, dtype=features.dtype, device=features.device)
        logits = self.instance_logits(features, query, image_part)
        return torch.sigmoid(logits[:, :height, :width])

    def assemble(self, seg: Segmentation, semantic_prob: Tensor) -> dict[str, Tensor]:
        """Turn a :class:`Segmentation` into the output dict (module docstring).

        Label = 1 + argmax of the mean thing probabilities ``semantic_prob[1:]`` inside the
        mask; score = the mask's mean instance probability × that class's mean probability.
        """
        height, width = semantic_prob.shape[-2:]
        device = semantic_prob.device
        count = len(seg.masks)
        semantic = torch.zeros(height, width, dtype=torch.int64, device=device)
        if count == 0:
            return {"boxes": torch.zeros(0, 4, device=device),
                    "labels": torch.zeros(0, dtype=torch.int64, device=device),
                    "scores": torch.zeros(0, device=device),
                    "masks": torch.zeros(0, 1, height, width, device=device),
                    "points": seg.points, "semantic": semantic}
        masks = seg.masks.float()
        areas = masks.flatten(1).sum(1)
        class_means = torch.einsum("nhw,khw->nk", masks, semantic_prob[1:]) / areas[:, None]
        class_prob, class_index = class_means.max(dim=1)
        labels = class_index + 1
        for mask, label in zip(seg.masks, labels, strict=True):
            semantic[mask] = label

        boxes = masks_to_boxes(seg.masks)
        boxes[:, 2:] += 1.0
        return {"boxes": boxes, "labels": labels, "scores": seg.quality * class_prob,
                "masks": masks[:, None], "points": seg.points, "semantic": semantic}


# ----------------------------------------------------------------------------- builder


Config = AdaptISConfig
"""The model contract's name for this model's config (``clutterkit.train.models``)."""


def as_config(config: AdaptISConfig | dict | None) -> AdaptISConfig:
    """An :class:`AdaptISConfig` from itself, a dict of fields (checked) or None (defaults)."""
    return model_config(AdaptISConfig, config)


def build_adaptis(num_classes: int, input_spec: InputSpec | str | int = "rgb",
                  config: AdaptISConfig | dict | None = None) -> AdaptIS:
    """Build the AdaptIS-like model (the contract of :mod:`clutterkit.train.models`).

    ``num_classes``: thing categories + 1 (labels 1..K; class 0 of the semantic head is the
    stuff/background class); ``input_spec``: the input's
    :class:`~clutterkit.train.data.InputSpec` (or a kind name, :func:`as_input_spec`);
    ``config``: :class:`AdaptISConfig`, a dict of its fields, or None for defaults. Nothing is
    downloaded unless ``backbone_weights`` names torchvision weights; ``config.weights`` loads a
    checkpoint (:func:`load_weights`), e.g. stage 1's for ``stage=proposals``.
    """
    cfg = as_config(config)
    spec = as_input_spec(input_spec)
    if num_classes < 2:
        raise UserError(f"adaptis: num_classes={num_classes}; the dataset needs at least one "
                        "thing category (num_classes counts the background)")
    if cfg.backbone == "unet" and cfg.backbone_weights:
        raise UserError("model.backbone_weights: the unet backbone has no pretrained weights; "
                        "use a ResNet backbone (model.backbone=resnet50) or drop the weights")
    model = AdaptIS(num_classes, spec, cfg)
    if cfg.weights:
        load_weights(model, cfg.weights)
    return model


build = build_adaptis
"""The contract's builder name (``BUILDERS["adaptis"]`` calls it)."""


def load_weights(model: AdaptIS, path: str | Path) -> dict:
    """Load an AdaptIS checkpoint into ``model``; tensors of another shape stay as they are.

    Accepts a state dict, ``{"model": state_dict}`` (clutterkit runs) or ``{"state_dict":
    ...}``; a ``module.`` prefix (DDP) is stripped. Returns ``{"loaded": n, "reinitialised":
    [keys], "missing": [keys]}``; UserError when the file is unreadable or nothing matches.
    """
    return load_matching(model, read_state_dict(path), source=f"--weights {path}",
                         colour_channels=model.input_spec.colour_channels)
