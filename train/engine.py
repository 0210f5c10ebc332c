"""The training engine: one loop for every model that follows torchvision's detection contract.

Python entry point::

    from clutterkit.train.engine import TrainConfig, fit
    summary = fit(model, train_data, val_data, TrainConfig(max_steps=100), "runs/r1")

``model(images, targets)`` must return a dict of scalar losses in train mode and
``model(images)`` a list of ``{"boxes", "labels", "scores", "masks"}`` in eval mode (see
:mod:`clutterkit.train.models`). ``train_data`` yields the sample dicts of
:mod:`clutterkit.train.data`; ``val_data`` is a
:class:`~clutterkit.train.data.SegmentationDataset` (COCO mask AP every ``val_every``
steps) or None. A model of task ``grasp`` (GR-ConvNet) trains on the dense-map samples of
:mod:`clutterkit.train.grasp_data` and validates with the rectangle metric
(:func:`clutterkit.train.grasp_data.validator`): ``fit``'s ``validator`` argument.
:func:`run_training` is what ``clutterkit train <model>`` calls: it builds the datasets and
the model, starts ``torch.distributed`` under ``torchrun``, then calls :func:`fit`, which runs
the steps of :class:`clutterkit.train.loop.TrainingLoop` (resume, one step, log, validate,
checkpoint).

The run folder ``R/``::

    R/config.yaml            resolved TrainConfig (with the model's sub-config)
    R/run.json               model name, dataset, categories, input channels, world size
    R/log.jsonl              one JSON line per logged step ({"kind": "train", ...}) and per
                             validation ({"kind": "val", "step", "segm": {...}, "bbox": {...}};
                             grasp models: "grasp": {"accuracy", ...})
    R/checkpoints/last.pt    every ckpt_every steps and at the end
    R/checkpoints/best.pt    the best validation score so far (mask mAP; grasp models: the
                             rectangle accuracy at IoU > 0.25, angle < 30°)

:func:`run_training` claims ``R/`` through :func:`clutterkit.outdir.claim_dir` (kind ``run``)
after every check has passed (the data's train and val splits read, the config built, the
checkpoint to resume from read and its checksum verified), so a failed start touches nothing;
``--overwrite`` replaces only a run folder. Every file is written atomically (log lines are
appended); checkpoints carry a checksum (:mod:`clutterkit.train.checkpoint`).

Validation scores the way ``clutterkit predict --ap`` does (one rule,
:func:`clutterkit.train.predict.score_results`): detections with score ≥ ``score_threshold``
on the first ``val_max_images`` images of ``val_split``, so ``predict --split val --ap`` on
the step's checkpoint prints the AP this log holds.

Determinism: the run seed fixes the model's initialisation (``torch.manual_seed(seed)`` once,
before building it), the sample order (epoch e is ``randperm`` with seed ``seed + e``) and
the augmentation (``default_rng([seed, epoch, index])``); every step re-seeds torch's global
generator from ``SeedSequence([seed, rank, step])``, so a resumed run draws the same RoI
samples as an uninterrupted one. On CPU a run resumed from a checkpoint ends with the same
weights as a run that was never stopped.
"""

from __future__ import annotations

from dataclasses import dataclass, field, make_dataclass
from pathlib import Path
from typing import Literal

import torch
from torch import nn

from clutterkit import __version__
from clutterkit.errors import UserError
from clutterkit.evaluate.records import read_log
from clutterkit.inputs import InputKind
from clutterkit.outdir import atomic_write_json, check_dir, claim_dir
from clutterkit.synth.sources import SEED_CLASS_NAMES
from clutterkit.train import dist, grasp_data
from clutterkit.train.checkpoint import CHECKPOINT_FORMAT, load_checkpoint
from clutterkit.train.data import SegmentationDataset
from clutterkit.train.dist import resolve_device
from clutterkit.train.loop import (
    TrainingDiverged,
    TrainingLoop,
    lr_factor,
    make_optimizer,
    step_seed,
    to_device,
    unwrap,
)
from clutterkit.train.predict import predict_dataset, score_results
from clutterkit.train.sampler import EpochKeyed, StepBatchSampler

__all__ = ["CHECKPOINT_FORMAT", "RUN_OWNED", "EpochKeyed", "StepBatchSampler", "TrainConfig",
           "TrainingDiverged", "fit", "load_checkpoint", "lr_factor", "make_optimizer",
           "read_log", "resolve_device", "run_training", "step_seed", "to_device",
           "train_config_class", "unwrap"]

RUN_OWNED = ("config.yaml", "run.json", "log.jsonl", "checkpoints")
"""What ``clutterkit train`` writes in a run folder (``--overwrite`` deletes these only)."""


@dataclass
class TrainConfig:
    """Training parameters shared by every model (the model's own are in ``model``).

    Defaults follow the thesis's Mask R-CNN settings (seed 001, Appendix A.1: SGD, lr 0.001,
    momentum 0.9, weight decay 1e-4, gradient clip norm 5.0, batch 4, 448² input) where it
    states them, torchvision's detection reference recipe otherwise (linear warm-up from
    1/1000, ×0.1 steps).
    """

    optimizer: Literal["sgd", "adamw"] = "sgd"
    """SGD with momentum (thesis) or AdamW."""
    lr: float = field(default=0.001, metadata={"min": 0.0})
    """Peak learning rate (thesis LEARNING_RATE 0.001)."""
    momentum: float = field(default=0.9, metadata={"min": 0.0, "max": 1.0})
    """SGD momentum (thesis LEARNING_MOMENTUM 0.9); ignored by AdamW."""
    weight_decay: float = field(default=1e-4, metadata={"min": 0.0})
    """L2 weight decay (thesis WEIGHT_DECAY 1e-4)."""
    warmup_steps: int = field(default=100, metadata={"min": 0})
    """Steps of linear warm-up from ``warmup_factor``·lr to lr."""
    warmup_factor: float = field(default=0.001, metadata={"min": 0.0, "max": 1.0})
    """Learning-rate factor at step 0 of the warm-up (torchvision reference: 1/1000)."""
    schedule: Literal["multistep", "cosine", "constant"] = "multistep"
    """After warm-up: ×gamma at each milestone, cosine decay to 0, or constant."""
    milestones: list[float] = field(default_factory=lambda: [0.75, 0.9])
    """Multistep milestones as fractions of max_steps."""
    gamma: float = field(default=0.1, metadata={"min": 0.0, "max": 1.0})
    """Multistep decay factor."""
    ema_decay: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    """Validate, checkpoint and predict with an exponential moving average of the weights and
    BatchNorm buffers instead of the last step's: after each step ``avg += (1 − d)(w − avg)``
    with ``d = min(ema_decay, (1 + n) / (10 + n))`` after ``n`` updates (the warm-up of
    TensorFlow's ``ExponentialMovingAverage(num_updates)``, so a short run does not keep its
    random start); :class:`clutterkit.train.loop.WeightAverage`. The checkpoint's ``model``
    then holds the average and ``train_model`` the weights training continues from. 0 = off."""
    clip_grad_norm: float = field(default=5.0, metadata={"min": 0.0})
    """Gradient clipping by global L2 norm (thesis GRADIENT_CLIP_NORM 5.0); 0 = off."""
    amp: bool = True
    """Mixed precision (float16 autocast + GradScaler) on CUDA; CPU runs always use float32."""
    batch_size: int = field(default=4, metadata={"min": 1})
    """Images per step per process (thesis BATCH_SIZE 4)."""
    workers: int = field(default=2, metadata={"min": 0})
    """DataLoader worker processes per training process (0 = load in the main process)."""
    seed: int = field(default=0, metadata={"min": 0})
    """Run seed: model init, sample order, augmentation, per-step torch RNG."""
    max_steps: int = field(default=1000, metadata={"min": 1})
    """Optimizer steps of the run."""
    log_every: int = field(default=10, metadata={"min": 1})
    """Write a log.jsonl line every this many steps (and at the last step)."""
    val_every: int = field(default=200, metadata={"min": 0})
    """Validate (COCO mask and box AP on ``val_split``) every this many steps; 0 = never."""
    val_split: str = "val"
    """Split used for validation; it must exist and be readable (set val_every 0 to train
    without validation)."""
    val_max_images: int = field(default=0, metadata={"min": 0})
    """Validate on at most this many images (0 = the whole split)."""
    score_threshold: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    """Validation keeps detections scoring ≥ this, and ``clutterkit predict`` uses it as its
    default, so both score alike. 0 keeps every detection the model returns (each model already
    drops its own weak candidates: Mask R-CNN ``model.box_score_thresh``, YOLACT++
    ``model.score_threshold`` before re-scoring), which COCO AP, a ranking measure, rewards."""
    ckpt_every: int = field(default=200, metadata={"min": 1})
    """Write checkpoints/last.pt every this many steps (and at the end)."""
    input: InputKind = "rgb"
    """Model input channels: rgb, fused (F-RGBD), depth, rgbd (4 channels)."""
    augment: Literal["none", "flip", "thesis"] = "none"
    """Training augmentation: none, horizontal flip, or the thesis's Table 3.1 pipeline."""
    input_size: int = field(default=448, metadata={"min": 0})
    """Square input side in pixels (thesis IMAGE_MIN/MAX_DIM 448, square); 0 = keep sizes.
    Grasp models: the side of the square training crop (validation sees whole images)."""
    crop_size: int | None = field(default=None, metadata={"min": 16})
    """Segmentation models: train on random ``crop_size``² windows of the stored pixels at
    native scale (9 in 10 around an instance; cut instances clipped, remnants under 24 px
    dropped: :func:`clutterkit.train.data.random_crop`); validation and ``predict`` still see
    whole images (at their stored size with ``input_size`` 0). None = whole images."""
    crop_roles: Literal["recompute", "keep"] = "recompute"
    """With ``crop_size``, on a dataset of the plant seed's four occlusion roles: re-derive each
    kept instance's role inside the window (``recompute``) or keep the stored one (``keep``);
    :mod:`clutterkit.train.data`, "Occlusion roles in a crop"."""
    crop_around: Literal["pixel", "instance"] = "pixel"
    """With ``crop_size``: an instance crop goes around a random mask pixel (``pixel``) or holds
    a random instance's whole box (``instance``); :func:`clutterkit.train.data.random_crop`."""
    crop_min_fraction: float = field(default=0.0, metadata={"min": 0, "max": 1})
    """With ``crop_size``: an instance the window cuts stays a training instance only with at
    least this share of its pixels inside (and ``24`` px); the rest become background."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """auto = CUDA when available, else CPU."""
    ddp_find_unused: bool = False
    """DistributedDataParallel's find_unused_parameters (for models with branches unused in a
    step)."""

    def check(self) -> None:
        """Cross-field checks; UserError naming the key."""
        positive = {"batch_size": self.batch_size, "max_steps": self.max_steps,
                    "log_every": self.log_every, "ckpt_every": self.ckpt_every}
        for key, value in positive.items():
            if value < 1:
                raise UserError(f"config key {key!r}: must be ≥ 1, got {value}")
        if not 0 <= self.ema_decay < 1:
            raise UserError(f"config key 'ema_decay': in [0, 1) (0 = off), got {self.ema_decay}")
        for key, value in {"lr": self.lr, "warmup_factor": self.warmup_factor}.items():
            if not value > 0:
                raise UserError(f"config key {key!r}: must be > 0, got {value}")
        if self.workers < 0 or self.val_every < 0 or self.warmup_steps < 0 or self.input_size < 0:
            raise UserError("config keys workers, val_every, warmup_steps, input_size must be ≥ 0")
        if any(not 0 < m < 1 for m in self.milestones):
            raise UserError(f"config key 'milestones': fractions in (0, 1) of max_steps, "
                            f"got {self.milestones}")


def train_config_class(model_name: str) -> type:
    """TrainConfig with a ``model`` field of model ``model_name``'s ``Config`` dataclass."""
    from clutterkit.train.models import model_module  # start-up: defers numpy, torch, torchvision

    model_cfg = model_module(model_name).Config
    return make_dataclass(f"{model_name.capitalize()}TrainConfig",
                          [("model", model_cfg, field(default_factory=model_cfg))],
                          bases=(TrainConfig,))


def check_occlusion_order(model_name: str, model_cfg, categories: list[dict]) -> None:
    """UserError unless a model with ``occlusion_order`` trains on the plant seed's four role
    classes in their order (its labels 1..4 are Target, Occluded, Singularized, Remains)."""
    if not getattr(model_cfg, "occlusion_order", False):
        return
    names = [c["name"] for c in categories]
    if names != list(SEED_CLASS_NAMES):
        raise UserError(f"model.occlusion_order: the dataset's thing classes are {names}; it "
                        f"needs the plant seed's {list(SEED_CLASS_NAMES)}, in that id order "
                        "(clutterkit synth plants)")


# ----------------------------------------------------------------------------- validation


def evaluate(model: nn.Module, dataset, device: torch.device, *, max_images: int = 0,
             amp: bool = False, score_threshold: float = 0.0) -> dict:
    """COCO mask and box AP of ``model`` on a SegmentationDataset, scored as ``predict --ap``
    scores (:func:`clutterkit.train.predict.score_results`).

    Returns ``{"segm": coco_eval(...), "bbox": coco_eval(...)}`` (see
    :func:`clutterkit.evaluate.coco.coco_eval`). Leaves the model in eval mode.
    """
    results, _ = predict_dataset(model, dataset, device, score_threshold=score_threshold,
                                 max_images=max_images, amp=amp)
    ids = [im["id"] for im in dataset.images][: max_images or None]
    return score_results(dataset.gt, results, ids)


def mask_ap_validator(model: nn.Module, dataset, device: torch.device,
                      cfg: TrainConfig) -> tuple[dict, float | None]:
    """The validation of segmentation models: (the ``log.jsonl`` record's fields, ``{"segm":
    {...}, "bbox": {...}}``, and the score best.pt keeps: mask mAP) of :func:`evaluate` on
    ``cfg.val_max_images`` images with ``cfg.score_threshold``."""
    amp = bool(cfg.amp and device.type == "cuda")
    metrics = evaluate(model, dataset, device, max_images=cfg.val_max_images, amp=amp,
                       score_threshold=cfg.score_threshold)
    keep = ("mAP", "AP50", "AP75", "AP_by_iou", "AR", "num_results")
    fields = {t: {k: m[k] for k in keep if k in m} for t, m in metrics.items()}
    return fields, metrics["segm"]["mAP"]


# ----------------------------------------------------------------------------- the loop


def fit(model: nn.Module, train_data, val_data, cfg: TrainConfig, out_dir: str | Path, *,
        resume: bool = False, meta: dict | None = None, progress: bool = False,
        stop_after: int | None = None, resume_checkpoint: dict | None = None,
        validator=mask_ap_validator) -> dict:
    """Train ``model`` for ``cfg.max_steps`` steps; log, validate and checkpoint into ``out_dir``.

    ``train_data``: a torch Dataset of sample dicts (``set_epoch`` is honoured).
    ``val_data``: a SegmentationDataset or None. ``resume``: continue from
    ``out_dir/checkpoints/last.pt`` (optimizer, scheduler, scaler and step restored; its
    checksum verified), or from ``resume_checkpoint`` when the caller has read it already.
    ``fit`` writes into ``out_dir`` without claiming it: :func:`run_training` claims first.
    ``meta``: extra JSON-able fields stored in every checkpoint (model name, categories…).
    ``stop_after``: end after this many total steps (as if interrupted; checkpoint written).
    ``validator(model, val_data, device, cfg) -> (record fields, score or None)``: what a
    validation logs and the score best.pt keeps (higher is better; default: mask AP,
    :func:`mask_ap_validator`; grasp models: :func:`clutterkit.train.grasp_data.validator`).
    Under ``torchrun`` the model is wrapped in DistributedDataParallel; only rank 0 logs,
    validates and writes. Returns ``{"step", "loss", "best_mAP", "last", "best", "seconds"}``.
    Raises :class:`TrainingDiverged` on a non-finite loss.
    """
    loop = TrainingLoop(model, train_data, val_data, cfg, Path(out_dir), meta=meta,
                        validator=validator)
    if resume:
        loop.resume(resume_checkpoint)
    loop.start_files(resume)
    return loop.run(progress=progress, stop_after=stop_after)


# ----------------------------------------------------------------------------- from the CLI


def skipped_annotations(dataset) -> dict[int, int]:
    """``{category_id: count}`` of a SegmentationDataset's split annotations that no thing
    category holds (unknown ids, stuff), which training and validation leave out."""
    known = dataset.category_to_label
    counts: dict[int, int] = {}
    for ann in dataset.gt["annotations"]:
        if ann.get("category_id") not in known and not ann.get("iscrowd", 0):
            counts[ann.get("category_id")] = counts.get(ann.get("category_id"), 0) + 1
    return counts


def validation_set(data: str | Path, cfg: TrainConfig):
    """The SegmentationDataset ``cfg.val_split`` of ``data``, or None when ``val_every`` is 0.

    A split that cannot be read or holds no images is an error (never a silent run without
    validation): the message says how to turn validation off.
    """
    if not cfg.val_every:
        return None
    try:
        return SegmentationDataset(data, cfg.val_split, input_kind=cfg.input,
                                   input_size=cfg.input_size)
    except UserError as err:
        raise UserError(f"validation (val_split {cfg.val_split!r}): {err}; name a split the "
                        "dataset has (--set val_split=...) or train without validation "
                        "(--set val_every=0)") from None


def _claim_run(out: Path, data: str | Path, *, resume: bool, overwrite: bool):
    """Claim ``out`` on rank 0 (the others learn the outcome); the Claim or None elsewhere."""
    info = dist.env_info()
    claim, failure = None, None
    if info.is_main:
        try:
            claim = claim_dir(out, "run", owned=RUN_OWNED, resume=resume, overwrite=overwrite,
                              inputs=[data], legacy="config.yaml")
        except UserError as err:
            failure = str(err)
    failure = dist.broadcast_object(failure)
    if failure is not None:
        raise UserError(failure)
    return claim


def run_training(model_name: str, data: str | Path, out: str | Path, cfg: TrainConfig, *,
                 resume: bool = False, overwrite: bool = False, progress: bool = True) -> dict:
    """``clutterkit train <model_name>``: checks, datasets, model, claim of ``out``, :func:`fit`.

    ``cfg`` must carry the model's sub-config (:func:`train_config_class`). Everything that
    can fail on the user's input (data, val split, model config, the checkpoint to resume
    from, the state of ``out``) is checked before ``out`` is touched. Returns fit's summary
    plus ``"world_size"`` and ``"skipped_annotations"`` (``{"train": n, "val": n}``:
    annotations of categories the model does not learn).
    """
    # start-up: defers numpy, torch, torchvision
    from clutterkit.train.models import BUILDERS, model_info

    out = Path(out)
    info = dist.env_info()
    device = resolve_device(cfg.device, info)
    check_dir(out, "run", owned=RUN_OWNED, resume=resume, overwrite=overwrite, inputs=[data],
              legacy="config.yaml")
    resume_checkpoint = None
    if resume:
        last = out / "checkpoints" / "last.pt"
        if not last.is_file():
            raise UserError(f"--resume: {out} holds no checkpoints/last.pt to continue from")
        resume_checkpoint = load_checkpoint(last)
    validator, task_meta = mask_ap_validator, {}
    if model_info(model_name).task == "grasp":
        train, val = grasp_data.datasets(data, cfg)
        validator = grasp_data.validator
        skipped = {"train": 0, "val": 0}
        num_classes, categories, label_to_category = 1, [], {}
        task_meta = {"task": "grasp", "grasps": {"jaw_size": train.jaw_size,
                                                 "width_scale": train.width_scale}}
    else:
        train = SegmentationDataset(data, "train", input_kind=cfg.input,
                                    input_size=cfg.input_size, augment=cfg.augment, seed=cfg.seed,
                                    crop_size=cfg.crop_size, crop_roles=cfg.crop_roles,
                                    crop_around=cfg.crop_around,
                                    crop_min_fraction=cfg.crop_min_fraction)
        train[0]  # the first image decodes: a broken dataset fails before --out is touched
        val = validation_set(data, cfg)
        skipped = {"train": sum(skipped_annotations(train).values()),
                   "val": sum(skipped_annotations(val).values()) if val is not None else 0}
        num_classes, categories = train.num_classes, train.categories
        label_to_category = train.label_to_category
        check_occlusion_order(model_name, cfg.model, categories)
    torch.manual_seed(cfg.seed)
    model = BUILDERS[model_name](num_classes, train.input_spec, cfg.model)
    info = dist.init(device.type)
    claim = None
    try:
        claim = _claim_run(out, data, resume=resume, overwrite=overwrite)
        meta = {"model_name": model_name, "data": str(Path(data).resolve()),
                "num_classes": num_classes, "in_channels": train.channels,
                "input": cfg.input, "input_size": cfg.input_size, "crop_size": cfg.crop_size,
                "input_spec": train.input_spec.to_dict(), "categories": categories,
                "label_to_category": {str(k): v for k, v in label_to_category.items()},
                "world_size": info.world_size, **task_meta}
        if info.is_main:
            atomic_write_json(out / "run.json", {**meta, "clutterkit_version": __version__,
                                                 "validation": val is not None,
                                                 "skipped_annotations": skipped})
        summary = fit(model, train, val, cfg, out, resume=resume, meta=meta,
                      progress=progress, resume_checkpoint=resume_checkpoint,
                      validator=validator)
        summary["world_size"] = info.world_size
        summary["skipped_annotations"] = skipped
        return summary
    finally:
        if claim is not None:
            claim.release()
        dist.barrier()
        dist.shutdown()
