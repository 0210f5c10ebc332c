"""The order training reads samples in: per-step batches of ``(epoch, index)`` keys.

The order depends only on the run seed, the step and the rank, so a run resumed at step k reads
exactly the batches an uninterrupted run reads from step k on (see
:mod:`clutterkit.train.engine`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import torch

from clutterkit.errors import UserError


class StepBatchSampler(torch.utils.data.Sampler):
    """Batches of ``(epoch, index)`` keys for steps ``start_step .. max_steps-1`` of one rank.

    Epoch e orders the dataset by ``randperm(n)`` seeded with ``seed + e``, pads it to a
    multiple of ``world_size`` (wrapping round, like DistributedSampler) and gives rank r the
    entries r, r + world, …; each step takes the next ``batch_size`` of them, the last batch
    of an epoch may be shorter. The keys carry the epoch so augmentation can depend on it.
    """

    def __init__(self, num_items: int, batch_size: int, *, seed: int, start_step: int,
                 max_steps: int, rank: int = 0, world_size: int = 1):
        self.num_items, self.batch_size = num_items, batch_size
        self.seed, self.start_step, self.max_steps = seed, start_step, max_steps
        self.rank, self.world_size = rank, world_size
        self.per_rank = math.ceil(num_items / world_size)
        self.steps_per_epoch = math.ceil(self.per_rank / batch_size)

    def order(self, epoch: int) -> list[int]:
        """This rank's dataset indices for ``epoch``."""
        generator = torch.Generator().manual_seed(self.seed + epoch)
        perm = torch.randperm(self.num_items, generator=generator).tolist()
        total = self.per_rank * self.world_size
        perm = (perm * math.ceil(total / len(perm)))[:total]
        return perm[self.rank::self.world_size]

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        cached_epoch, order = -1, []
        for step in range(self.start_step, self.max_steps):
            epoch, batch = divmod(step, self.steps_per_epoch)
            if epoch != cached_epoch:
                cached_epoch, order = epoch, self.order(epoch)
            chunk = order[batch * self.batch_size:(batch + 1) * self.batch_size]
            yield [(epoch, i) for i in chunk]

    def __len__(self) -> int:
        return max(self.max_steps - self.start_step, 0)


class EpochKeyed(torch.utils.data.Dataset):
    """Wrap a dataset so ``wrapped[(epoch, i)]`` calls ``set_epoch(epoch)`` (if any) then ``[i]``."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: tuple[int, int]):
        epoch, index = key
        set_epoch = getattr(self.dataset, "set_epoch", None)
        if callable(set_epoch):
            set_epoch(epoch)
        return self.dataset[index]


def worker_error_line(message: str) -> str:
    """The user's one line inside a DataLoader worker's re-raised error.

    torch re-raises an exception of a worker process in the main process with the worker's
    traceback as its message ("Caught UserError in DataLoader worker process 0. Original
    Traceback ... clutterkit.errors.UserError: <line>"); this returns ``<line>`` (the message
    itself when it is not such a wrapper).
    """
    if "Original Traceback" not in message:
        return message
    last = [line for line in message.strip().splitlines() if line.strip()][-1]
    return last.split(": ", 1)[1] if ": " in last else last


def batches(loader) -> Iterator:
    """Iterate ``loader``; a UserError raised in a worker surfaces as its one line."""
    iterator = iter(loader)
    while True:
        try:
            batch = next(iterator)
        except StopIteration:
            return
        except UserError as err:
            raise UserError(worker_error_line(str(err))) from None
        yield batch
