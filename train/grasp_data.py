"""GR-ConvNet's samples: a dataset split's images with the dense grasp maps of its
annotations' ``grasps`` (``clutterkit synth ycb --set grasps.enabled=true``).

A sample is a dict the engine's collate takes (:func:`clutterkit.train.data.collate`)::

    {"image": float32 tensor (C, H, W) in [0, 1] (the input kind's channels, as
              :func:`clutterkit.train.data.to_input` makes them; the model normalises with
              the kind's :class:`~clutterkit.train.data.InputSpec`),
     "target": {"maps": float32 (4, H, W): quality, cos 2θ, sin 2θ, width
                        (:func:`clutterkit.grasp.rects.grasp_maps` of every rectangle of the
                        image, width ÷ ``width_scale`` px, clipped to [0, 1]),
                "image_id": int64 scalar}}

Rectangles are ``[cx, cy, w, h, theta_deg]`` in pixels (:mod:`clutterkit.grasp.rects`).
Only images with at least one rectangle are samples.

Training (``crop`` S > 0): a square S × S window around one of the image's rectangles
(chosen at random), shifted by up to S/4 each way and kept inside the image (zero-padded
when the image is smaller); ``augment`` ``flip``: mirrored with probability 0.5, then turned
by a random multiple of 90° (GR-ConvNet's rotation augmentation). The rectangles are moved
with the pixels (mirror: x → S − 1 − x, θ → 180° − θ; a quarter turn: (x, y) →
(y, S − 1 − x), θ → θ − 90°) and the maps are built on the final window, so they are exact.
Random draws come from ``numpy.random.default_rng([seed, epoch, index])``. ``crop`` 0: whole
images, no augmentation (validation and evaluation: GR-ConvNet is fully convolutional).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from clutterkit.errors import UserError
from clutterkit.grasp.rects import grasp_maps
from clutterkit.train.data import SegmentationDataset, input_spec, load_raw, to_input
from clutterkit.train.grconv import accuracy_at, score_grasps

GRASP_AUGMENTS = ("none", "flip")
"""Augmentations grasp samples support (``thesis``'s scale and crop steps are not)."""


def image_rects(anns: list[dict]) -> list[list[float]]:
    """Every ``grasps`` rectangle of an image's annotations, in annotation order."""
    return [list(map(float, r)) for a in anns for r in a.get("grasps") or []]


def move_rects(rects: list[list[float]], offset: tuple[float, float], size: int, flip: bool,
               turns: int) -> list[list[float]]:
    """Rectangles of an image seen in a ``size``-px square window whose top-left pixel is
    ``offset`` (u0, v0), then mirrored (``flip``) and turned ``turns`` quarter turns the way
    ``numpy.rot90`` turns the window (module doc)."""
    out = []
    for cx, cy, w, h, theta in (r[:5] for r in rects):
        x, y = cx - offset[0], cy - offset[1]
        if flip:
            x, theta = size - 1 - x, 180.0 - theta
        for _ in range(turns % 4):
            x, y, theta = y, size - 1 - x, theta - 90.0
        out.append([x, y, w, h, theta % 180.0])
    return out


def window(array: np.ndarray, u0: int, v0: int, size: int) -> np.ndarray:
    """The ``size`` × ``size`` window of (H, W, C) ``array`` at top-left (u0, v0), zeros
    where it leaves the image."""
    out = np.zeros((size, size, array.shape[2]), array.dtype)
    h, w = array.shape[:2]
    a0, b0 = max(v0, 0), max(u0, 0)
    a1, b1 = min(v0 + size, h), min(u0 + size, w)
    if a1 > a0 and b1 > b0:
        out[a0 - v0:a1 - v0, b0 - u0:b1 - u0] = array[a0:a1, b0:b1]
    return out


class GraspDataset(torch.utils.data.Dataset):
    """Grasp samples (module doc) of split ``split`` of the dataset folder ``root``.

    ``input_kind``: rgb|fused|depth|rgbd (:data:`clutterkit.train.data.INPUT_SPECS`);
    ``crop``: training window side in pixels (0: whole images); ``augment``: none|flip;
    ``seed``: the run seed; ``width_scale``: pixels of opening a width target of 1 stands for.
    ``anns[image_id]``: the image's annotations of thing categories, id order (masks for
    evaluation). Reading and checking the split is
    :class:`~clutterkit.train.data.SegmentationDataset`'s; its images with a rectangle are
    the samples.
    """

    def __init__(self, root: str | Path, split: str, *, input_kind: str = "rgbd", crop: int = 0,
                 augment: str = "none", seed: int = 0, width_scale: float = 112.0):
        if augment not in GRASP_AUGMENTS:
            raise UserError(f"augment {augment!r}: grasp training supports "
                            f"{' or '.join(GRASP_AUGMENTS)} (its rectangles follow flips and "
                            "quarter turns only)")
        if crop < 0:
            raise UserError(f"input_size {crop}: expected ≥ 0 (0 = whole images)")
        source = SegmentationDataset(root, split, input_kind=input_kind)  # reads, checks
        self.ds, self.split, self.gt, self.anns = source.ds, split, source.gt, source.anns
        if not any("grasps" in a for a in self.gt["annotations"]):
            raise UserError(f"--data {root}: split {split!r} has no 'grasps' in its annotations "
                            "(make a labelled set with `clutterkit synth ycb --set "
                            "grasps.enabled=true`)")
        self.images = [im for im in source.images if image_rects(self.anns.get(im["id"], []))]
        if not self.images:
            raise UserError(f"--data {root}: split {split!r} has no image with a grasp "
                            "rectangle")
        self.input_kind = input_kind
        self.input_spec = input_spec(input_kind)
        self.channels = self.input_spec.num_channels
        self.crop = int(crop)
        self.augment = augment
        self.seed = int(seed)
        self.width_scale = float(width_scale)
        self.epoch = 0
        self.jaw_size = float(((self.ds.manifest.get("config") or {}).get("grasps") or {})
                              .get("gripper", {}).get("finger_width", 0.02))
        """Jaw size in metres (the generator's ``grasps.gripper.finger_width``)."""

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation stream of ``epoch``."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.images)

    def read(self, index: int) -> tuple[np.ndarray, list[list[float]], dict]:
        """Image ``index``'s input (H, W, C) float32 in [0, 1], its rectangles and record."""
        image = self.images[index]
        colour, depth = load_raw(self.ds, image, self.input_kind)
        return to_input(colour, depth), image_rects(self.anns[image["id"]]), image

    def __getitem__(self, index: int) -> dict:
        array, rects, image = self.read(index)
        if self.crop:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            size = self.crop
            cx, cy = rects[int(rng.integers(len(rects)))][:2]
            shift = rng.integers(-(size // 4), size // 4 + 1, 2)
            h, w = array.shape[:2]
            u0 = int(np.clip(round(cx) - size // 2 + shift[0], min(0, w - size), max(0, w - size)))
            v0 = int(np.clip(round(cy) - size // 2 + shift[1], min(0, h - size), max(0, h - size)))
            array = window(array, u0, v0, size)
            flip, turns = False, 0
            if self.augment == "flip":
                flip, turns = bool(rng.random() < 0.5), int(rng.integers(4))
                if flip:
                    array = array[:, ::-1]
                array = np.rot90(array, turns)
            rects = move_rects(rects, (u0, v0), size, flip, turns)
        maps = grasp_maps(rects, array.shape[:2], self.width_scale)
        target = {"maps": torch.from_numpy(np.stack([maps[k] for k in
                                                     ("quality", "cos", "sin", "width")])),
                  "image_id": torch.tensor(image["id"], dtype=torch.int64)}
        tensor = torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1),
                                                       dtype=np.float32))
        return {"image": tensor, "target": target}

    def camera(self, image: dict) -> tuple[np.ndarray | None, float | None]:
        """The image's depth (H, W float metres, 0 = no reading) and focal length fx (px),
        each None when the dataset lacks it (rectangle heights then fall back to w / 2)."""
        depth = None
        if "depth_file" in image:
            depth = self.ds.read_channel(image, "depth").astype(np.float32) / 1000.0
        K = (image.get("camera") or {}).get("K")
        fx = float(K[0][0]) if K is not None and math.isfinite(K[0][0]) else None
        return depth, fx


def datasets(data: str | Path, cfg) -> tuple[GraspDataset, GraspDataset | None]:
    """(training set, validation set or None when ``cfg.val_every`` is 0) of ``clutterkit
    train grconvnet``: ``cfg`` is its TrainConfig (``input``, ``input_size`` = the training
    crop, ``augment``, ``seed``, ``val_split``, ``model.width_scale``). Validation sees whole
    images."""
    scale = cfg.model.width_scale
    train = GraspDataset(data, "train", input_kind=cfg.input, crop=cfg.input_size,
                         augment=cfg.augment, seed=cfg.seed, width_scale=scale)
    train[0]  # the first sample decodes: a broken dataset fails before --out is touched
    if not cfg.val_every:
        return train, None
    try:
        val = GraspDataset(data, cfg.val_split, input_kind=cfg.input, width_scale=scale)
    except UserError as err:
        raise UserError(f"validation (val_split {cfg.val_split!r}): {err}; name a split the "
                        "dataset has (--set val_split=...) or train without validation "
                        "(--set val_every=0)") from None
    return train, val


def validator(model, dataset: GraspDataset, device: torch.device, cfg) -> tuple[dict, float]:
    """The engine's validation of a grasp model: (the ``log.jsonl`` record's fields, the
    score best.pt keeps: top-1 rectangle accuracy at IoU > 0.25 and angle < 30°) on the first
    ``cfg.val_max_images`` images of ``dataset`` (0: all)."""
    grid = score_grasps(model, dataset, device, max_images=cfg.val_max_images)
    accuracy = accuracy_at(grid)
    record = {"grasp": {"accuracy": accuracy, "num_instances": grid["num_instances"],
                        "accuracy_grid": grid["accuracy"],
                        "iou_thresholds": grid["iou_thresholds"],
                        "angle_thresholds_deg": grid["angle_thresholds_deg"]}}
    return record, (accuracy if accuracy is not None else -1.0)
