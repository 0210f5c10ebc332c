"""The training loop's steps: :class:`TrainingLoop` (what :func:`clutterkit.train.engine.fit`
runs), the learning-rate schedule and optimizer, and the loop's helpers.

One :class:`TrainingLoop` trains one model into one run folder. Its steps, each readable
alone: :meth:`~TrainingLoop.resume` (model, optimizer, scheduler, scaler and step from a
checkpoint), :meth:`~TrainingLoop.train_step` (one optimizer step under autocast, the loss
averaged over processes, a non-finite loss stopped with :class:`TrainingDiverged`),
:meth:`~TrainingLoop.log` (the window of steps since the last record, to ``log.jsonl``),
:meth:`~TrainingLoop.validate` (the validator's record, ``best.pt`` when its score improves)
and :meth:`~TrainingLoop.checkpoint`. :meth:`~TrainingLoop.run` strings them together.
Only rank 0 logs, validates and writes; every process takes each step. With ``ema_decay`` a
:class:`WeightAverage` follows the weights after each step, and validation and the
checkpoint's ``model`` use it.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
import yaml
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
from torch import nn
from torch.optim.swa_utils import AveragedModel

from clutterkit import __version__
from clutterkit.config import to_dict
from clutterkit.errors import UserError
from clutterkit.evaluate.records import read_log
from clutterkit.outdir import atomic_write_text
from clutterkit.train import dist
from clutterkit.train.checkpoint import CHECKPOINT_FORMAT, load_checkpoint, save_checkpoint
from clutterkit.train.data import collate
from clutterkit.train.sampler import EpochKeyed, StepBatchSampler, batches

if TYPE_CHECKING:
    from clutterkit.train.engine import TrainConfig


# ----------------------------------------------------------------------------- schedule


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Learning-rate multiplier at optimizer step ``step`` (0-based): warm-up × schedule."""
    warm = 1.0
    if step < cfg.warmup_steps:
        alpha = step / cfg.warmup_steps
        warm = cfg.warmup_factor * (1 - alpha) + alpha
    if cfg.schedule == "multistep":
        passed = sum(step >= round(m * cfg.max_steps) for m in cfg.milestones)
        return warm * cfg.gamma ** passed
    if cfg.schedule == "cosine":
        span = max(cfg.max_steps - cfg.warmup_steps, 1)
        progress = min(max(step - cfg.warmup_steps, 0) / span, 1.0)
        return warm * 0.5 * (1 + math.cos(math.pi * progress))
    return warm


def make_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """SGD (momentum, weight decay) or AdamW over the trainable parameters."""
    params = [p for p in model.parameters() if p.requires_grad]
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum,
                               weight_decay=cfg.weight_decay)
    return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)


# ----------------------------------------------------------------------------- helpers


def step_seed(seed: int, rank: int, step: int) -> int:
    """The torch seed of optimizer step ``step`` on ``rank``."""
    return int(np.random.SeedSequence([seed, rank, step]).generate_state(1)[0])


def to_device(images: list[torch.Tensor], targets: list[dict], device: torch.device):
    """Move a batch to ``device`` (non-blocking from pinned memory)."""
    images = [im.to(device, non_blocking=True) for im in images]
    targets = [{k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v
                for k, v in t.items()} for t in targets]
    return images, targets


def unwrap(model: nn.Module) -> nn.Module:
    """The model inside a DistributedDataParallel wrapper (or the model itself)."""
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


class WeightAverage(AveragedModel):
    """An exponential moving average of a model's weights and buffers (torch's
    ``AveragedModel`` with ``use_buffers``): after each :meth:`update_parameters`
    ``avg += (1 − d)(w − avg)``, ``d = min(decay, (1 + n) / (10 + n))`` after ``n`` updates, so
    the average forgets the random start within a short run (``n`` = 90: d = 0.91). The first
    update copies the weights; integer buffers (BatchNorm's ``num_batches_tracked``) are copied,
    not averaged. ``module`` is the averaged copy of the model, hooks included."""

    def __init__(self, model: nn.Module, decay: float):
        self.decay = float(decay)
        super().__init__(model, avg_fn=self.blend, use_buffers=True)
        self.module.requires_grad_(False)

    def blend(self, averaged: torch.Tensor, current: torch.Tensor,
              updates: torch.Tensor) -> torch.Tensor:
        """The new average of one tensor after ``updates`` earlier updates."""
        if not averaged.is_floating_point():
            return current
        n = float(updates)
        decay = min(self.decay, (1 + n) / (10 + n))
        return averaged + (current - averaged) * (1 - decay)


class TrainingDiverged(UserError):
    """A non-finite loss stopped the run."""


def _trim_log(path: Path, step: int) -> None:
    """Drop log records after ``step`` (steps a crashed run did past its last checkpoint)."""
    kept = [r for r in read_log(path) if r.get("step", 0) <= step]
    atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in kept))


def _append(path: Path, record: dict) -> None:
    with open(path, "a") as fh:
        fh.write(json.dumps(record) + "\n")


class _Progress:
    """A rich progress bar with loss and it/s, or nothing."""

    def __init__(self, enabled: bool, total: int, start: int):
        self.bar = None
        if enabled:
            self.bar = Progress(TextColumn("train"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("loss {task.fields[loss]}"),
                                TextColumn("{task.fields[speed]} it/s"), transient=False)
            self.task = self.bar.add_task("train", total=total, completed=start, loss="-",
                                          speed="-")
            self.bar.start()

    def update(self, step: int, loss: float, speed: float) -> None:
        if self.bar:
            self.bar.update(self.task, completed=step, loss=f"{loss:.4f}", speed=f"{speed:.2f}")

    def close(self) -> None:
        if self.bar:
            self.bar.stop()


# ----------------------------------------------------------------------------- the loop


class TrainingLoop:
    """Train ``model`` on ``train_data`` for ``cfg.max_steps`` steps into ``out`` (the
    arguments of :func:`clutterkit.train.engine.fit`, which documents them)."""

    def __init__(self, model: nn.Module, train_data, val_data, cfg: TrainConfig, out: Path, *,
                 meta: dict | None, validator):
        self.model, self.val_data, self.cfg, self.meta = model, val_data, cfg, meta or {}
        self.validator = validator
        self.info = dist.env_info()
        self.device = dist.resolve_device(cfg.device, self.info)
        self.amp = bool(cfg.amp and self.device.type == "cuda")
        self.out, self.log_path = out, out / "log.jsonl"
        self.last_path = out / "checkpoints" / "last.pt"
        self.best_path = out / "checkpoints" / "best.pt"
        model.to(self.device)
        self.optimizer = make_optimizer(model, cfg)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer,
                                                           lambda s: lr_factor(s, cfg))
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp)
        self.train_data = train_data
        self.average = WeightAverage(model, cfg.ema_decay) if cfg.ema_decay else None
        self.step, self.best_map, self.last_saved = 0, -1.0, None
        self.last_loss = float("nan")
        self._new_window()

    def _new_window(self) -> None:
        self.window = {"data": 0.0, "step": 0.0, "n": 0, "losses": {}}

    def inference_model(self) -> nn.Module:
        """What validation and the checkpoint's ``model`` use: the weight average (with
        ``ema_decay``) or the model training updates."""
        return self.average.module if self.average is not None else unwrap(self.model)

    def resume(self, ckpt: dict | None) -> None:
        """Continue from ``ckpt`` (default: ``last.pt``, checksum verified): weights (training
        continues from ``train_model`` where the run kept a weight average, from ``model``
        otherwise), the average, optimizer, scheduler, scaler, step and best score."""
        if ckpt is None:
            if not self.last_path.is_file():
                raise UserError(f"--resume: {self.last_path} does not exist (nothing to "
                                "resume; start without --resume)")
            ckpt = load_checkpoint(self.last_path)
        try:
            self.model.load_state_dict(ckpt.get("train_model", ckpt["model"]))
            if self.average is not None:  # an average without its updates restarts there
                self.average.module.load_state_dict(ckpt["model"])
                self.average.n_averaged.fill_(int(ckpt.get("ema", {}).get("updates", 0)))
        except RuntimeError as err:
            raise UserError(f"--resume: {self.last_path} does not fit this model and config "
                            f"({str(err).splitlines()[0]})") from None
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.scheduler.load_state_dict(ckpt["scheduler"])
        self.scaler.load_state_dict(ckpt["scaler"])
        self.step, self.best_map = int(ckpt["step"]), float(ckpt.get("best_mAP", -1.0))
        self.last_saved = self.step

    def start_files(self, resumed: bool) -> None:
        """``config.yaml``, and ``log.jsonl`` emptied (or cut back to the resumed step)."""
        if not self.info.is_main:
            return
        atomic_write_text(self.out / "config.yaml",
                          yaml.safe_dump(to_dict(self.cfg), sort_keys=False))
        if resumed:
            _trim_log(self.log_path, self.step)
        else:
            atomic_write_text(self.log_path, "")

    def checkpoint(self, path: Path) -> None:
        """Everything a resume needs, at the current step, into ``path``: ``model`` the weights
        to predict with (:meth:`inference_model`), and with a weight average also
        ``train_model`` (training's own) and ``ema`` (its decay and update count)."""
        averaged = {} if self.average is None else {
            "train_model": unwrap(self.model).state_dict(),
            "ema": {"decay": self.average.decay, "updates": int(self.average.n_averaged)}}
        save_checkpoint({
            "format": CHECKPOINT_FORMAT, "clutterkit_version": __version__, "step": self.step,
            "model": self.inference_model().state_dict(), **averaged,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(), "scaler": self.scaler.state_dict(),
            "config": to_dict(self.cfg), "best_mAP": self.best_map, "meta": self.meta,
            "world_size": self.info.world_size,
            "rng": {"seed": self.cfg.seed, "per_step": "torch.manual_seed(SeedSequence([seed, "
                    "rank, step]))", "torch_cpu": torch.get_rng_state()},
        }, path)

    def train_step(self, train_model: nn.Module, images, targets) -> tuple[list[str], torch.Tensor]:
        """One optimizer step on a batch; the loss names and their process means (CPU)."""
        cfg, device = self.cfg, self.device
        torch.manual_seed(step_seed(cfg.seed, self.info.rank, self.step))
        train_model.train()
        images, targets = to_device(images, targets, device)
        with torch.autocast(device.type, dtype=torch.float16, enabled=self.amp):
            losses = train_model(images, targets)
        names = sorted(losses)
        reduced = dist.mean_across(torch.stack([losses[k].detach().float() for k in names])).cpu()
        total = float(reduced.sum())
        if not math.isfinite(total):
            bad = ", ".join(f"{k}={float(v):.4g}" for k, v in zip(names, reduced, strict=True))
            saved = (f"last good checkpoint: {self.last_path} (step {self.last_saved})"
                     if self.last_saved is not None else "no checkpoint was written yet")
            raise TrainingDiverged(
                f"training stopped at step {self.step + 1}: loss is {total} ({bad}); {saved}. "
                "Lower lr (--set lr=...), keep clip_grad_norm on, or check the data")
        loss = sum(losses.values())
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        if cfg.clip_grad_norm > 0:
            self.scaler.unscale_(self.optimizer)
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.clip_grad_norm)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        if self.average is not None:
            self.average.update_parameters(unwrap(self.model))
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        self.step += 1
        self.last_loss = total
        return names, reduced

    def count(self, names: list[str], reduced: torch.Tensor, data_s: float, step_s: float
              ) -> float:
        """Add one step to the log window; the window's steps per second."""
        window = self.window
        window["data"] += data_s
        window["step"] += step_s
        window["n"] += 1
        for k, v in zip(names, reduced.tolist(), strict=True):
            window["losses"][k] = window["losses"].get(k, 0.0) + v
        return window["n"] / max(window["step"], 1e-9)

    def log(self, steps_per_epoch: int, elapsed: float) -> None:
        """The window's mean losses and timings as one ``train`` record; a new window."""
        window, n = self.window, self.window["n"]
        _append(self.log_path, {
            "kind": "train", "step": self.step, "epoch": (self.step - 1) // steps_per_epoch,
            "lr": self.optimizer.param_groups[0]["lr"],
            "loss": sum(window["losses"].values()) / n,
            "losses": {k: v / n for k, v in window["losses"].items()},
            "time": round(elapsed, 4), "data_time": window["data"] / n,
            "step_time": window["step"] / n, "it_s": n / max(window["step"], 1e-9)})
        self._new_window()

    def validate(self) -> None:
        """Rank 0 runs the validator, logs a ``val`` record and keeps ``best.pt`` when the
        score improves; every process waits for it."""
        if self.info.is_main:
            fields, value = self.validator(self.inference_model(), self.val_data, self.device,
                                           self.cfg)
            _append(self.log_path, {"kind": "val", "step": self.step, **fields})
            if value is not None and value > self.best_map:
                self.best_map = value
                self.checkpoint(self.best_path)
        dist.barrier()

    def save_last(self) -> None:
        """``last.pt`` (rank 0); every process waits for it."""
        if self.info.is_main:
            self.checkpoint(self.last_path)
        self.last_saved = self.step
        dist.barrier()

    def run(self, *, progress: bool, stop_after: int | None) -> dict:
        """Train to ``cfg.max_steps`` (or ``stop_after`` total steps); the summary
        :func:`~clutterkit.train.engine.fit` returns."""
        cfg, info = self.cfg, self.info
        train_model = self.model
        if dist.active():
            train_model = nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda"
                else None, find_unused_parameters=cfg.ddp_find_unused)
        sampler = StepBatchSampler(len(self.train_data), cfg.batch_size, seed=cfg.seed,
                                   start_step=self.step, max_steps=cfg.max_steps,
                                   rank=info.rank, world_size=info.world_size)
        loader = torch.utils.data.DataLoader(
            EpochKeyed(self.train_data), batch_sampler=sampler, num_workers=cfg.workers,
            collate_fn=collate, pin_memory=self.device.type == "cuda",
            generator=torch.Generator().manual_seed(cfg.seed), persistent_workers=False)
        bar = _Progress(progress and info.is_main, cfg.max_steps, self.step)
        started = time.perf_counter()
        try:
            tick = time.perf_counter()
            for images, targets in batches(loader):
                data_s = time.perf_counter() - tick
                names, reduced = self.train_step(train_model, images, targets)
                now = time.perf_counter()
                bar.update(self.step, self.last_loss,
                           self.count(names, reduced, data_s, now - tick))
                finished = self.step >= cfg.max_steps or (stop_after is not None
                                                          and self.step >= stop_after)
                if info.is_main and (self.step % cfg.log_every == 0 or finished):
                    self.log(sampler.steps_per_epoch, now - started)
                if self.val_data is not None and cfg.val_every and (
                        self.step % cfg.val_every == 0 or finished):
                    self.validate()
                if self.step % cfg.ckpt_every == 0 or finished:
                    self.save_last()
                if finished:
                    break
                tick = time.perf_counter()
        finally:
            bar.close()
        return {"step": self.step, "loss": self.last_loss,
                "best_mAP": self.best_map if self.best_map >= 0 else None,
                "last": str(self.last_path),
                "best": str(self.best_path) if self.best_path.is_file() else None,
                "seconds": time.perf_counter() - started}
