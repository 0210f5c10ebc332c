"""torch.distributed helpers: one code path for a single process and for ``torchrun``.

``torchrun --nproc_per_node=N -m clutterkit.cli train maskrcnn ...`` sets ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK`` and ``MASTER_ADDR``/``MASTER_PORT``; :func:`init` reads them and
starts a process group (nccl on CUDA, gloo on CPU). Without them it is a no-op and every
helper below behaves as for a world of one. Multi-node works the same way
(``torchrun --nnodes=M --node_rank=k --rdzv_endpoint=HOST:PORT ...``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as torch_dist

from clutterkit.errors import UserError


@dataclass(frozen=True)
class DistInfo:
    """Where this process sits: global ``rank`` of ``world_size``, ``local_rank`` on its node."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        """True on the process that logs and writes checkpoints (rank 0)."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def resolve_device(name: str, info: DistInfo | None = None) -> torch.device:
    """``auto|cpu|cuda`` → a torch.device (``cuda:LOCAL_RANK`` under torchrun)."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA GPU is visible to torch (use --device cpu "
                            "or auto)")
        return torch.device("cuda", info.local_rank if info else 0)
    if name != "cpu":
        raise UserError(f"--device {name!r}: expected auto, cpu or cuda")
    return torch.device("cpu")


def env_info() -> DistInfo:
    """The DistInfo the environment (torchrun's variables) describes; a world of one without."""
    return DistInfo(rank=int(os.environ.get("RANK", 0)),
                    world_size=int(os.environ.get("WORLD_SIZE", 1)),
                    local_rank=int(os.environ.get("LOCAL_RANK", 0)))


def init(device_type: str) -> DistInfo:
    """Start the process group when launched by torchrun (``device_type`` "cuda" → nccl, else gloo).

    On CUDA also selects ``cuda:LOCAL_RANK``. Returns the process's :class:`DistInfo`.
    """
    info = env_info()
    if info.distributed and not torch_dist.is_initialized():
        backend = "nccl" if device_type == "cuda" else "gloo"
        if device_type == "cuda":
            torch.cuda.set_device(info.local_rank)
        torch_dist.init_process_group(backend=backend)
    return info


def active() -> bool:
    """True when a process group with more than one process is running."""
    return torch_dist.is_available() and torch_dist.is_initialized() and \
        torch_dist.get_world_size() > 1


def barrier() -> None:
    """Wait for every process (no-op in a single process)."""
    if active():
        torch_dist.barrier()


def mean_across(values: torch.Tensor) -> torch.Tensor:
    """The mean of ``values`` (any shape, float) over all processes (itself when single)."""
    if not active():
        return values
    values = values.clone()
    torch_dist.all_reduce(values, op=torch_dist.ReduceOp.SUM)
    return values / torch_dist.get_world_size()


def broadcast_object(obj, src: int = 0):
    """``obj`` of rank ``src`` on every process (itself when single)."""
    if not active():
        return obj
    box = [obj]
    torch_dist.broadcast_object_list(box, src=src)
    return box[0]


def shutdown() -> None:
    """Destroy the process group if this process started one."""
    if torch_dist.is_available() and torch_dist.is_initialized():
        torch_dist.destroy_process_group()
