"""Seeding. The caller owns every random generator; nothing here keeps state.

Image ``i`` of a dataset is made from :func:`image_rng` ``(seed, i)`` and nothing else.
Dataset-level decisions that must hold exactly over the whole dataset (the split of each
image, which images are complex-occlusion images) come from :func:`plan_rng`, a stream keyed
by the seed and a name, so every worker, shard and resumed run computes the same plan.
"""

from __future__ import annotations

import zlib

import numpy as np


def image_rng(seed: int, index: int) -> np.random.Generator:
    """The generator image ``index`` of a dataset with master ``seed`` is made from."""
    return np.random.default_rng([int(seed), int(index)])


def plan_rng(seed: int, name: str) -> np.random.Generator:
    """A dataset-level stream keyed by ``name`` (e.g. ``"split"``), independent of images.

    The key is ``[seed, 2**32 + crc32(name)]`` so it never collides with an image index.
    """
    return np.random.default_rng([int(seed), 2**32 + zlib.crc32(name.encode())])


def exact_counts(num: int, fractions: list[float], *, min_one: bool = False) -> list[int]:
    """Split ``num`` items into ``len(fractions)`` counts by largest remainder.

    The counts sum to ``num`` and each is within 1 of ``num * fraction / sum(fractions)``.
    ``min_one``: when ``num`` is at least the number of positive fractions, every class of
    positive fraction gets at least one item, each empty one taking an item from the class
    most above its share (ties: the lowest index); counts that already have no empty class
    are unchanged. A class of fraction 0 always stays empty.
    """
    total = float(sum(fractions))
    if total <= 0 or any(f < 0 for f in fractions):
        raise ValueError(f"fractions must be non-negative with a positive sum, got {fractions}")
    raw = [num * f / total for f in fractions]
    counts = [int(np.floor(r)) for r in raw]
    order = sorted(range(len(raw)), key=lambda k: (counts[k] - raw[k], k))
    for k in order[: num - sum(counts)]:
        counts[k] += 1
    wanted = [k for k, f in enumerate(fractions) if f > 0]
    if min_one and num >= len(wanted):
        for k in wanted:
            if counts[k] == 0:
                # Some class holds two or more: the others of positive fraction hold
                # fewer than num items in all when each holds at most one.
                donor = max((j for j in range(len(counts)) if counts[j] > 1),
                            key=lambda j: (counts[j] - raw[j], -j))
                counts[donor] -= 1
                counts[k] += 1
    return counts


def assign_exact(num: int, fractions: list[float], seed: int, name: str, *,
                 min_one: bool = False) -> np.ndarray:
    """Give each of ``num`` items a class ``0..len(fractions)-1`` with exact class counts.

    Returns an int64 array of shape (num,). Class sizes follow :func:`exact_counts` (with
    its ``min_one``); which items get which class is a permutation drawn from
    ``plan_rng(seed, name)``, the same permutation whatever the counts.
    """
    counts = exact_counts(num, fractions, min_one=min_one)
    labels = np.repeat(np.arange(len(fractions), dtype=np.int64), counts)
    return labels[plan_rng(seed, name).permutation(num)]


def assign_splits(num: int, ratios: list[float], seed: int) -> np.ndarray:
    """The split of each of ``num`` images: int64 (num,), 0 = train, 1 = val, 2 = test.

    :func:`assign_exact` over ``ratios`` (e.g. ``[8, 1, 1]``) with stream ``"split"`` and
    ``min_one``: with ``num`` ≥ 3 every split of positive ratio gets an image (``--num 6``
    at 8:1:1 gives 4/1/1, not 5/1/0), and wherever each split already got one (200 or 100
    images at 8:1:1) the labels are exactly those of plain ``assign_exact``.
    """
    return assign_exact(num, list(ratios), seed, "split", min_one=True)
