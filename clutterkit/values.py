"""Small checks of JSON values, shared by the dataset checker (:mod:`clutterkit.validate`), the
results reader (:mod:`clutterkit.results`) and the COCO source reader."""

from __future__ import annotations

import math
from pathlib import Path, PurePosixPath
from typing import Any


def is_int(value: Any) -> bool:
    """An int that is not a bool."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A finite int or float: not a bool, not a str, not an int past the float range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def is_box(value: Any) -> bool:
    """A list of 4 finite numbers (a COCO ``[x, y, w, h]`` box, pixels)."""
    return isinstance(value, list) and len(value) == 4 and all(map(is_number, value))


def short_repr(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters, so no problem line grows unbounded."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 1] + "…"


def inside_root(root: Path, relative: Any) -> Path | None:
    """``root / relative`` for a relative POSIX path that stays inside ``root``, else None."""
    if not isinstance(relative, str) or not relative:
        return None
    pure = PurePosixPath(relative)
    if pure.is_absolute() or ".." in pure.parts or "\\" in relative:
        return None
    return root / pure
