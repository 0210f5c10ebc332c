import numpy as np
import pytest

from clutterkit.rng import assign_exact, assign_splits, exact_counts


def test_small_sets_give_every_split_an_image():
    assert exact_counts(6, [8, 1, 1]) == [5, 1, 0]
    assert [int((assign_splits(6, [8, 1, 1], 0) == k).sum()) for k in range(3)] == [4, 1, 1]
    for num in range(3, 40):
        counts = np.bincount(assign_splits(num, [8, 1, 1], 0), minlength=3)
        assert counts.sum() == num and counts.min() >= 1, (num, counts)
    # fewer images than splits: nothing to give, the largest-remainder counts stand
    assert exact_counts(2, [8, 1, 1], min_one=True) == [2, 0, 0]
    # a split the user gave ratio 0 stays empty
    assert exact_counts(5, [1, 0, 1], min_one=True) == [3, 0, 2]


@pytest.mark.parametrize("num", [100, 200])
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_default_sizes_keep_their_labels(num, seed):
    # Every split already had an image: the plan is exactly the one datasets were made with.
    before = assign_exact(num, [8.0, 1.0, 1.0], seed, "split")
    assert np.array_equal(assign_splits(num, [8.0, 1.0, 1.0], seed), before)
    assert np.bincount(before).tolist() == [num * 8 // 10, num // 10, num // 10]
