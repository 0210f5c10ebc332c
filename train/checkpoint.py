"""Checkpoint files: written atomically, carrying a checksum that every reader verifies.

A checkpoint is one ``torch.save`` file holding a plain dict (so ``torch.load(path)["model"]``
and ``--weights R/checkpoints/last.pt`` keep working)::

    {"format": "clutterkit-checkpoint", "clutterkit_version", "step", "model", "optimizer",
     "scheduler", "scaler", "config", "best_mAP", "meta", "world_size", "rng", ...,
     "checksum": {"algorithm": "sha256", "digest": hex str}}

The digest covers every other entry: each key path, each tensor's dtype, shape and raw bytes
(any dtype, read as uint8), and every plain value (int, float, str, bool, None). A file whose
bits were flipped either cannot be read by torch or no longer matches its digest; both are
one-line :class:`~clutterkit.errors.UserError` s naming the file. Checkpoints written before
checksums existed (no ``checksum`` entry) load unverified.
"""

from __future__ import annotations

import hashlib
import io
import math
from pathlib import Path
from typing import Any

import torch

from clutterkit.errors import UserError
from clutterkit.outdir import atomic_write_bytes

CHECKPOINT_FORMAT = "clutterkit-checkpoint"


def _feed(hasher, key: str, value: Any) -> None:
    """Add ``key`` and ``value`` (nested dicts/lists/tuples, tensors, plain values) to ``hasher``."""
    hasher.update(key.encode("utf-8", "surrogatepass") + b"\0")
    if torch.is_tensor(value):
        tensor = value.detach().cpu().contiguous()
        hasher.update(f"T{tensor.dtype}{tuple(tensor.shape)}".encode())
        if tensor.numel():
            hasher.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    elif isinstance(value, dict):
        hasher.update(f"D{len(value)}".encode())
        for k, v in value.items():
            _feed(hasher, f"{key}/{k!r}", v)
    elif isinstance(value, list | tuple):
        hasher.update(f"L{len(value)}".encode())
        for k, v in enumerate(value):
            _feed(hasher, f"{key}[{k}]", v)
    elif isinstance(value, float) and math.isnan(value):
        hasher.update(b"Fnan")
    elif value is None or isinstance(value, bool | int | float | str | bytes):
        hasher.update(f"{type(value).__name__}:{value!r}".encode("utf-8", "surrogatepass"))
    else:
        raise TypeError(f"checkpoint entry {key}: cannot checksum a {type(value).__name__}")


def checksum(payload: dict) -> str:
    """SHA-256 hex digest of a checkpoint dict, its ``checksum`` entry excluded."""
    hasher = hashlib.sha256()
    for key, value in payload.items():
        if key != "checksum":
            _feed(hasher, str(key), value)
    return hasher.hexdigest()


def save_checkpoint(payload: dict, path: str | Path) -> None:
    """Write ``payload`` (a dict with ``"format": CHECKPOINT_FORMAT``) to ``path`` atomically,
    with its checksum added under ``"checksum"``."""
    stamped = {**payload, "checksum": {"algorithm": "sha256", "digest": checksum(payload)}}
    buffer = io.BytesIO()
    torch.save(stamped, buffer)
    atomic_write_bytes(Path(path), buffer.getvalue())


def load_checkpoint(path: str | Path) -> dict:
    """Read and verify a clutterkit checkpoint on CPU.

    UserError naming the file when it is missing, not a readable torch file, not a clutterkit
    checkpoint, or does not match its checksum (a damaged file).
    """
    # start-up: defers numpy, torch, torchvision, cv2, pycocotools
    from clutterkit.train.models import load_torch_file

    path = Path(path)
    try:
        ckpt = load_torch_file(path, "checkpoint", weights_only=False)
    except UserError as err:
        raise UserError(str(err).splitlines()[0]) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {path}: not a clutterkit checkpoint (no "
                        f"format={CHECKPOINT_FORMAT!r}); for torchvision weights use --weights")
    stored = ckpt.get("checksum")
    if stored is not None:
        digest = stored.get("digest") if isinstance(stored, dict) else None
        try:
            actual = checksum(ckpt)
        except TypeError as err:
            raise UserError(f"checkpoint {path}: damaged ({err})") from None
        if actual != digest:
            raise UserError(f"checkpoint {path}: damaged file (its sha256 checksum does not "
                            "match the contents); use another checkpoint or retrain")
    return ckpt
