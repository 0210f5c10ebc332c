"""The one error type users see, how it is printed, and the CLI decorator that prints it.

A :class:`UserError` is shown as one line, ``error: <message>``, and exits with code 2.
:func:`one_line` makes any message fit that line: a traceback quoted inside a message (e.g.
a DataLoader worker's, which torch copies into the re-raised exception) is cut to its last
line, whitespace runs collapse, and the line is capped at :data:`MAX_ERROR_CHARS`.

``clutterkit --debug`` prints the traceback too. The flag travels in the click context
(:data:`DEBUG_KEY` in ``ctx.meta``, which every sub-command's context shares), not in an
environment variable. ``click_exceptions`` is the click exception module typer really uses
(recent typer versions carry their own copy of click).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
import traceback
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import typer

try:  # typer 0.2x runs on its own copy of click: its contexts and errors are that copy's
    from typer._click import exceptions as click_exceptions
    from typer._click.globals import get_current_context
except ImportError:  # older typer runs on click itself
    from click import exceptions as click_exceptions  # noqa: F401  (re-exported)
    from click import get_current_context

F = TypeVar("F", bound=Callable[..., Any])

DEBUG_KEY = "clutterkit.debug"
"""Key in ``click.Context.meta`` set by ``clutterkit --debug``."""

MAX_ERROR_CHARS = 400
"""Longest error line printed (a few terminal lines); longer messages end in ``…``."""


class UserError(Exception):
    """Bad input from a user: a file, a field, a flag. Shown as one line, exit code 2.

    The message should say what is wrong, where (file and field), and how to fix it.
    """


def one_line(message: str, limit: int = MAX_ERROR_CHARS) -> str:
    """``message`` as one printable line of at most ``limit`` characters.

    A message that quotes a Python traceback keeps its text before the traceback and the
    traceback's last line (the exception itself, without the class-name prefix), so a
    worker's 26-line traceback becomes "Caught UserError in DataLoader worker process 0:
    <what went wrong>". Other line breaks become spaces.
    """
    text = str(message)
    marker = "Traceback (most recent call last):"
    if marker in text:
        head, _, tail = text.partition(marker)
        last = next((ln.strip() for ln in reversed(tail.splitlines()) if ln.strip()), "")
        name, sep, rest = last.partition(": ")
        if sep and name and " " not in name:  # "package.module.ErrorType: message"
            last = rest
        head = " ".join(head.split()).removesuffix("Original").strip().rstrip(".:")
        text = f"{head}: {last}" if head else last
    text = " ".join(text[: 8 * limit].split())  # what is past 8 x limit never shows
    if len(text) > limit:
        text = text[: limit - 1].rstrip() + "…"
    return text


def debug_enabled() -> bool:
    """Whether ``clutterkit --debug`` was given for the running command."""
    ctx = get_current_context(silent=True)
    return bool(ctx is not None and ctx.meta.get(DEBUG_KEY))


def print_error(message: str) -> None:
    """Print ``error: <message>`` as one line on stderr (see :func:`one_line`)."""
    sys.stderr.flush()
    print(f"error: {one_line(message)}", file=sys.stderr, flush=True)


def handle_user_errors(func: F) -> F:
    """Decorate a typer command so a :class:`UserError` prints one line and exits with 2.

    ``clutterkit --debug`` prints the traceback before that line.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except UserError as err:
            if debug_enabled():
                traceback.print_exc()
            print_error(str(err))
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def _flush_c_streams() -> None:
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def c_output_silenced(stdout: bool = True, stderr: bool = True) -> Iterator[None]:
    """Send what C code writes to file descriptor 1 (and/or 2) to /dev/null meanwhile.

    For libraries that print from C where Python cannot reach it: pybullet's "pybullet
    build time: …" banner (stderr) at import, libpng's "libpng error: …" when OpenCV decodes
    a broken PNG. Python's streams are flushed first and work as before afterwards.
    Process-wide while active: keep the block short.
    """
    fds = ([1] if stdout else []) + ([2] if stderr else [])
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:  # no /dev/null (a sandbox): leave the output alone
        yield
        return
    try:
        for fd in fds:
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # that descriptor is closed: nothing to silence
                continue
            os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_streams()  # C stdio buffers what it prints to a pipe: empty it while muted
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
