"""Fixtures every test package shares: tiny datasets written through the real writer.

- ``box_mask(y0, y1, x0, x1, shape=(32, 40))``: a bool (H, W) mask, True on rows
  ``y0:y1`` and columns ``x0:x1``.
- ``write_dataset(root, samples, categories, splits="test", generator="toy", ...)``:
  writes :class:`~clutterkit.dataset.Sample` objects as a finished dataset (PNGs,
  annotations, manifest and, given ``card``, a ``card.md``) with
  :func:`~clutterkit.dataset.write_sample` and :func:`~clutterkit.dataset.write_annotations`;
  returns ``root``.
- ``make_toy_dataset(root, n=3, channels=True)`` and ``toy_dataset`` (a fresh one under
  ``tmp_path``): ``n`` images of 40×32 px in train/val/test order, each with two
  rectangles (the second on top of the first, which it occludes), amodal masks,
  ``occluded_by``, a stuff background and, with ``channels``, depth (uint16) and fused
  (RGB) channels. ``TOY_CATEGORIES`` are its categories.
- ``snapshot_tree(root)``: ``{relative path: bytes}`` of every file under ``root``, to
  assert a command changed nothing.

Learning tests (``@pytest.mark.learning``: they assert what training reaches) assert through
``expect(name, value, above=…)`` / ``below=…``, seed the model from ``learning_seed`` and use
``TEST_THREADS`` torch threads. ``tests/learning_matrix.py`` (``make test-matrix``) runs them
under other CPU kernel paths, thread counts and seeds, and once with a model that cannot learn.
The environment it sets, read here:

- ``CLUTTERKIT_TEST_SEED`` (default 0): added to every learning test's model seed;
- ``CLUTTERKIT_TEST_THREADS`` (default 1): torch threads of the training tests;
- ``CLUTTERKIT_LEARNING_LOG``: a JSONL file each ``expect`` appends its record to;
- ``CLUTTERKIT_NULL_LEARNING=1``: ``Tensor.backward`` does nothing, so no parameter moves
  (every learning assertion must then fail); ``expect`` records without raising, so each
  quantity is measured.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from clutterkit.dataset import Instance, Sample, make_manifest, write_annotations, write_sample

TOY_SHAPE = (32, 40)
TOY_CATEGORIES = [{"id": 1, "name": "thing", "supercategory": "x", "isthing": 1},
                  {"id": 2, "name": "background", "supercategory": "x", "isthing": 0}]
SPLIT_CYCLE = ("train", "val", "test")


def _box_mask(y0: int, y1: int, x0: int, x1: int,
              shape: tuple[int, int] = TOY_SHAPE) -> np.ndarray:
    mask = np.zeros(shape, bool)
    mask[y0:y1, x0:x1] = True
    return mask


def _write_dataset(root: Path, samples: Sequence[Sample], categories: list[dict],
                   splits: str | Sequence[str] = "test", *, generator: str = "toy",
                   config: dict | None = None, seed: int | None = 0,
                   created: str = "2026-01-01T00:00:00Z", card: str | None = None) -> Path:
    root = Path(root)
    names = [splits] * len(samples) if isinstance(splits, str) else list(splits)
    if len(names) != len(samples):
        raise ValueError(f"{len(samples)} samples but {len(names)} split names")
    parts = [write_sample(root, index, split, sample)
             for index, (split, sample) in enumerate(zip(names, samples, strict=True))]
    counts = {split: names.count(split) for split in SPLIT_CYCLE}
    write_annotations(root, make_manifest(generator, config, seed, categories, counts,
                                          created=created), parts)
    if card is not None:
        (root / "card.md").write_text(card)
    return root


def _toy_samples(n: int, channels: bool) -> list[Sample]:
    samples = []
    for i in range(n):
        bottom, top = _box_mask(2, 20, 2, 20), _box_mask(10 + i, 28, 10, 30)
        image = np.full(TOY_SHAPE + (3,), 40 * i, np.uint8)
        extra = {}
        if channels:
            extra = {"depth": np.full(TOY_SHAPE, 500 + i, np.uint16),
                     "fused": np.full(TOY_SHAPE + (3,), 10 * i, np.uint8)}
        samples.append(Sample(
            image=image,
            instances=[Instance(1, bottom & ~top, bottom, {"occluded_by": [1], "depth_rank": 1}),
                       Instance(1, top, top, {"occluded_by": [], "depth_rank": 0})],
            channels=extra, fields={"occlusion": "normal"}, stuff_category_id=2))
    return samples


def _make_toy_dataset(root: Path, n: int = 3, channels: bool = True) -> Path:
    splits = [SPLIT_CYCLE[i % 3] for i in range(n)]
    return _write_dataset(root, _toy_samples(n, channels), TOY_CATEGORIES, splits,
                          generator="test", config={"a": 1})


def _snapshot_tree(root: Path) -> dict[str, bytes]:
    root = Path(root)
    return {str(p.relative_to(root)): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="session")
def box_mask() -> Callable[..., np.ndarray]:
    """``box_mask(y0, y1, x0, x1, shape=(32, 40))`` → bool (H, W)."""
    return _box_mask


@pytest.fixture(scope="session")
def write_dataset() -> Callable[..., Path]:
    """``write_dataset(root, samples, categories, splits="test", generator="toy", config=None,
    seed=0, created=..., card=None)`` → ``root``, a finished dataset of ``samples`` (``card``:
    the text of its ``card.md``, none when ``None``)."""
    return _write_dataset


@pytest.fixture(scope="session")
def make_toy_dataset() -> Callable[..., Path]:
    """``make_toy_dataset(root, n=3, channels=True)`` → ``root`` (see the module doc)."""
    return _make_toy_dataset


@pytest.fixture
def toy_dataset(tmp_path: Path) -> Path:
    """A fresh 3-image toy dataset (train, val, test) at ``tmp_path / "toy"``."""
    return _make_toy_dataset(tmp_path / "toy")


@pytest.fixture
def toy_categories() -> list[dict]:
    """The toy dataset's categories: 1 ``thing`` (isthing 1), 2 ``background`` (stuff)."""
    return [dict(c) for c in TOY_CATEGORIES]


@pytest.fixture(scope="session")
def snapshot_tree() -> Callable[[Path], dict[str, bytes]]:
    """``snapshot_tree(root)`` → ``{relative path: bytes}`` of every file under ``root``."""
    return _snapshot_tree


LEARNING_SEED = int(os.environ.get("CLUTTERKIT_TEST_SEED", "0"))
"""Added to the model seed of every learning test (the matrix varies it)."""
TEST_THREADS = int(os.environ.get("CLUTTERKIT_TEST_THREADS", "1"))
"""Torch threads of the training tests (1 unless the matrix asks for more)."""
NULL_LEARNING = os.environ.get("CLUTTERKIT_NULL_LEARNING") == "1"
"""True in the matrix's null cell: gradients are never computed, so nothing learns."""


@pytest.fixture(scope="session", autouse=NULL_LEARNING)
def _null_learning():
    """In the null cell, make ``Tensor.backward`` a no-op for the whole session: losses are
    computed, no gradient reaches a parameter, every optimizer step leaves it where it was."""
    import torch

    original = torch.Tensor.backward
    torch.Tensor.backward = lambda self, *args, **kwargs: None
    yield
    torch.Tensor.backward = original


@pytest.fixture(scope="session")
def test_threads() -> int:
    """Torch threads for training tests (``CLUTTERKIT_TEST_THREADS``, default 1)."""
    return TEST_THREADS


@pytest.fixture(scope="session")
def learning_seed() -> int:
    """The seed offset of this run's learning tests (``CLUTTERKIT_TEST_SEED``, default 0)."""
    return LEARNING_SEED


def _expect(nodeid: str, name: str, value: float, *, above: float | None = None,
            below: float | None = None) -> None:
    __tracebackhide__ = True
    if (above is None) == (below is None):
        raise TypeError("expect needs exactly one of above= or below=")
    value = float(value)
    passed = value > above if above is not None else value < below
    log = os.environ.get("CLUTTERKIT_LEARNING_LOG")
    if log:
        record = {"test": nodeid, "name": name, "value": value, "passed": passed,
                  "op": ">" if above is not None else "<",
                  "threshold": above if above is not None else below}
        with open(log, "a") as f:
            f.write(json.dumps(record) + "\n")
    if not passed and not NULL_LEARNING:
        bound = f"> {above}" if above is not None else f"< {below}"
        raise AssertionError(f"{name} = {value:.4g}, expected {bound}")


@pytest.fixture
def expect(request) -> Callable[..., None]:
    """``expect(name, value, above=t)`` (or ``below=t``): assert ``value > t`` (``< t``) and,
    under the matrix, record the value. ``name`` says what the quantity is, e.g.
    ``"segm AP50"`` or ``"loss last/first"``."""
    return lambda name, value, **bound: _expect(request.node.nodeid, name, value, **bound)


STACK_PACKAGES = ("grasp", "evaluate", "synth", "train", "sim", "experiment")
"""The packages above the root one (README, "The dependency rule")."""


@pytest.fixture(scope="session")
def package_folders() -> dict[str, Path]:
    """Every clutterkit package → the folder it is imported from (pyproject's
    ``package-dir`` mapping, as the import system resolves it): the root package, the stack's
    packages and their subpackages (``clutterkit.train.models``)."""
    import importlib.util
    import pkgutil

    folders = {}
    for name in ("clutterkit", *(f"clutterkit.{p}" for p in STACK_PACKAGES)):
        folder = Path(list(importlib.util.find_spec(name).submodule_search_locations)[0])
        folders[name] = folder
        for found in pkgutil.walk_packages([str(folder)], f"{name}."):
            if found.ispkg:
                spec = importlib.util.find_spec(found.name)
                folders[found.name] = Path(list(spec.submodule_search_locations)[0])
    return folders
