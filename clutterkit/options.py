"""The CLI options every command shares, defined once (DESIGN.md, "CLI").

Each package's ``cli.py`` uses these objects as parameter defaults, so ``-o/--out``,
``-d/--data``, ``-c/--config``, ``--set``, ``--seed``, ``--device``, ``-j/--workers``,
``-n/--num``, ``--resume``, ``--overwrite`` and ``-q/--quiet`` mean the same everywhere.
(This module, not ``clutterkit/cli.py``, holds them: the root CLI imports every package's
``cli.py``, so options living there would be a circular import.)

Typed values stay typed: a command passes ``seed: int`` on as an int, never as a
``"seed=0"`` string. Ranges are checked by click before a command runs, so ``--seed -1``
or ``--num 1000000000000`` is one ``error:`` line (exit 2), never a traceback from deep
inside. Only typer is imported here: every ``cli.py`` imports this module at start-up.
"""

from __future__ import annotations

from typing import Literal

import typer

MAX_IMAGES = 1_000_000
"""Most images one command makes or reads: file stems have six digits (``000000.png``), and
the runner keeps one plan entry and split label per image in memory."""

MAX_WORKERS = 512
"""Most worker processes (each holds a generator and its buffers: hundreds of MB)."""


def out_option(help: str = "Folder to write.") -> typer.models.OptionInfo:
    """``-o/--out`` (required)."""
    return typer.Option(..., "--out", "-o", help=help)


def data_option(help: str = "Dataset folder.", required: bool = True) -> typer.models.OptionInfo:
    """``-d/--data``."""
    return typer.Option(... if required else None, "--data", "-d", help=help)


def set_option(example: str = "lr=1e-4") -> typer.models.OptionInfo:
    """``--set KEY=VALUE`` (repeatable), with an ``example`` the command really accepts."""
    return typer.Option([], "--set", metavar="KEY=VALUE", help="Override one config key with a "
                        f"YAML value, e.g. --set {example}; repeatable.")


def num_option(default: int = 200, help: str = "Number of images.") -> typer.models.OptionInfo:
    """``-n/--num``: a count from 1 to :data:`MAX_IMAGES`."""
    return typer.Option(default, "--num", "-n", min=1, max=MAX_IMAGES, help=help)


CONFIG = typer.Option(None, "--config", "-c", help="YAML file of config overrides (a partial "
                      "mapping; variants live in configs/).")
SET = set_option()
SEED = typer.Option(0, "--seed", min=0, help="Master seed (image i of a dataset uses "
                    "default_rng([seed, i])).")
Device = Literal["auto", "cpu", "cuda"]
"""Where to run (``--device``): annotate the parameter with it, so ``--help`` lists the
choices and a wrong one is refused before the command runs."""
DEVICE = typer.Option("auto", "--device", help="Where to run: auto = cuda when available, "
                      "else cpu.")
WORKERS = typer.Option(2, "--workers", "-j", min=1, max=MAX_WORKERS, help="Worker processes.")
NUM = num_option()
RESUME = typer.Option(False, "--resume", help="Continue an interrupted run in --out.")
OVERWRITE = typer.Option(False, "--overwrite", help="Replace what an earlier run of this "
                         "command wrote in --out (never anything else).")
QUIET = typer.Option(False, "--quiet", "-q", help="No progress bar.")
