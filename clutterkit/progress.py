"""One progress bar for long commands: rich on stderr, or nothing (``--quiet``, tests).

``with ProgressBar("generating", total) as bar: bar.advance()`` — or hand ``bar.update``
to a function that reports ``(done, total)`` (e.g. :func:`clutterkit.validate.check`'s
``progress``). The bar goes to stderr, so a command's one-line summary on stdout stays
clean for scripts; it is drawn only on a terminal (not into logs or pipes) and only from the
first step on, so a command that fails at once prints its ``error:`` line alone. rich is
imported only when a bar may be shown.
"""

from __future__ import annotations

from typing import Any


class ProgressBar:
    """A rich progress bar (description, bar, done/total, elapsed, remaining) on stderr.

    ``enabled=False`` (or stderr not a terminal) makes every method a no-op. ``completed``
    starts the bar part-way (e.g. images done before a ``--resume``).
    """

    def __init__(self, description: str, total: int, *, enabled: bool = True,
                 completed: int = 0):
        self.description, self.total, self.completed = description, total, completed
        self.enabled = enabled
        self._progress: Any = None
        self._task: Any = None

    def __enter__(self) -> ProgressBar:
        if self.enabled:
            from rich.console import Console  # start-up: defers rich

            console = Console(stderr=True)
            self.enabled = console.is_terminal
            self._console = console
        return self

    def _start(self) -> bool:
        if self._progress is None and self.enabled:
            from rich.progress import (  # start-up: defers rich
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._progress = Progress("[progress.description]{task.description}", BarColumn(),
                                      MofNCompleteColumn(), TimeElapsedColumn(),
                                      TimeRemainingColumn(), console=self._console)
            self._progress.__enter__()
            self._task = self._progress.add_task(self.description, total=self.total,
                                                 completed=self.completed)
        return self._progress is not None

    def advance(self, steps: int = 1) -> None:
        """``steps`` more items done."""
        if self._start():
            self._progress.advance(self._task, steps)

    def update(self, done: int, total: int) -> None:
        """``done`` of ``total`` items done (the ``progress(done, total)`` hook form)."""
        if self._start():
            self._progress.update(self._task, completed=done, total=total)

    def __exit__(self, *exc: object) -> bool:
        if self._progress is not None:
            self._progress.__exit__(*exc)
            self._progress = None
        self.enabled = False
        return False
