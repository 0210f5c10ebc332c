"""Tiny datasets for the training tests: coloured rectangles and ellipses on noise.

Two categories (1 "box" = rectangles, 2 "disc" = ellipses) plus a stuff background, 80 px
images with depth (uint16 mm, objects nearer than the table) and an F-RGBD-like fused
channel, written with clutterkit.dataset so they follow the format contract exactly.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from clutterkit.dataset import (
    Instance,
    Sample,
    make_manifest,
    write_annotations,
    write_sample,
)

SIZE = 80
CATEGORIES = [
    {"id": 1, "name": "box", "supercategory": "shape", "isthing": 1},
    {"id": 2, "name": "disc", "supercategory": "shape", "isthing": 1},
    {"id": 3, "name": "background", "supercategory": "stuff", "isthing": 0},
]


def make_sample(rng: np.random.Generator, *, channels: bool, empty: bool = False) -> Sample:
    """One image: noise, 1–3 non-overlapping shapes; depth 800 mm table, shapes 700 mm."""
    image = rng.integers(0, 60, (SIZE, SIZE, 3)).astype(np.uint8)
    depth = np.full((SIZE, SIZE), 800, np.uint16)
    taken = np.zeros((SIZE, SIZE), bool)
    instances = []
    for _ in range(0 if empty else int(rng.integers(1, 4))):
        mask = np.zeros((SIZE, SIZE), np.uint8)
        cat = int(rng.integers(1, 3))
        cx, cy = (int(v) for v in rng.integers(18, SIZE - 18, 2))
        w, h = (int(v) for v in rng.integers(8, 16, 2))
        if cat == 1:
            cv2.rectangle(mask, (cx - w, cy - h), (cx + w, cy + h), 1, -1)
        else:
            cv2.ellipse(mask, (cx, cy), (w, h), 0, 0, 360, 1, -1)
        visible = mask.astype(bool) & ~taken
        if visible.sum() < 30:
            continue
        taken |= visible
        colour = (230, 40, 40) if cat == 1 else (40, 200, 230)
        image[visible] = colour
        depth[visible] = 700
        instances.append(Instance(category_id=cat, visible=visible))
    sample_channels = {}
    if channels:
        d8 = ((depth.astype(np.float32) - 700) / 100 * 255).astype(np.uint8)
        fused = np.clip(0.75 * image + d8[..., None] * 0.25, 0, 255).astype(np.uint8)
        sample_channels = {"depth": depth, "fused": fused}
    return Sample(image=image, instances=instances, channels=sample_channels,
                  stuff_category_id=3)


def build_dataset(root: Path, *, num_train: int = 8, num_val: int = 2, num_test: int = 2,
                  channels: bool = True, seed: int = 0) -> Path:
    """Write a tiny dataset at ``root``; the last train image has no instances."""
    parts = []
    index = 0
    for split, count in (("train", num_train), ("val", num_val), ("test", num_test)):
        for k in range(count):
            rng = np.random.default_rng([seed, index])
            empty = split == "train" and k == count - 1
            parts.append(write_sample(root, index, split, make_sample(rng, channels=channels,
                                                                      empty=empty)))
            index += 1
    manifest = make_manifest("test-shapes", {"size": SIZE}, seed, CATEGORIES,
                             {"train": num_train, "val": num_val, "test": num_test},
                             created="2026-01-01T00:00:00Z")
    write_annotations(root, manifest, parts)
    return root


@pytest.fixture(autouse=True)
def _threads(test_threads):
    torch.set_num_threads(test_threads)


@pytest.fixture(scope="session")
def shapes_dataset(tmp_path_factory) -> Path:
    """A tiny dataset with depth and fused channels (8 train, 2 val, 2 test images)."""
    return build_dataset(tmp_path_factory.mktemp("shapes"))


@pytest.fixture(scope="session")
def rgb_only_dataset(tmp_path_factory) -> Path:
    """The same kind of dataset without depth or fused channels."""
    return build_dataset(tmp_path_factory.mktemp("shapes_rgb"), num_train=3, num_val=1,
                         num_test=1, channels=False)


@pytest.fixture(scope="session")
def dataset_builder():
    """:func:`build_dataset` itself, for a test that needs a dataset of its own shape."""
    return build_dataset


@pytest.fixture
def tiny_model() -> dict:
    """Mask R-CNN config fields of a model small enough for CPU tests (a fresh dict)."""
    return dict(TINY_MODEL)


TINY_MODEL = {"backbone": "resnet18", "fpn_channels": 64, "head_norm": True, "anchor_sizes": [8, 16, 32, 64, 128],
              "rpn_pre_nms_top_n_train": 200, "rpn_post_nms_top_n_train": 100,
              "rpn_pre_nms_top_n_test": 100, "rpn_post_nms_top_n_test": 50,
              "rpn_batch_size_per_image": 64, "box_batch_size_per_image": 32,
              "box_representation_size": 128, "box_detections_per_img": 20,
              "mask_head_convs": 2, "mask_head_channels": 64}
"""A Mask R-CNN small enough for CPU tests."""


TINY_RUN_STEPS = 20


@pytest.fixture(scope="session")
def tiny_run(shapes_dataset, tmp_path_factory, test_threads, learning_seed) -> Path:
    """A Mask R-CNN run trained through the CLI with configs/train/tiny.yaml at 64 px.

    ``TINY_RUN_STEPS`` steps, a loss logged every step, validation and both checkpoints at
    the end; run seed ``learning_seed``. Raises when the command fails.
    """
    from typer.testing import CliRunner

    from clutterkit.cli import app

    torch.set_num_threads(test_threads)
    run = tmp_path_factory.mktemp("runs") / "tiny"
    repo = Path(__file__).resolve().parents[2]
    result = CliRunner().invoke(app, [
        "train", "maskrcnn", "--data", str(shapes_dataset), "--out", str(run), "--quiet",
        "--config", str(repo / "configs/train/tiny.yaml"), "--device", "cpu", "--workers", "0",
        "--seed", str(learning_seed), "--set", "input_size=64",
        "--set", f"max_steps={TINY_RUN_STEPS}", "--set", "log_every=1",
        "--set", "warmup_steps=3", "--set", f"val_every={TINY_RUN_STEPS}",
        "--set", "ckpt_every=10", "--set", "schedule=constant", "--set", "lr=0.03",
        "--set", "model.rpn_batch_size_per_image=64", "--set", "model.box_batch_size_per_image=32",
        "--set", "model.anchor_sizes=[8,16,32,64,128]", "--set", "model.box_score_thresh=0.0"])
    if result.exit_code != 0:
        raise RuntimeError(f"tiny training run failed: {result.output}")
    return run
