"""The CLI options every command shares, defined once (DESIGN.md, "CLI").

Each package's ``cli.py`` uses these objects as parameter defaults, so ``-o/--out``,
``-d/--data``, ``-c/--config``, ``--set``, ``--seed``, ``--device``, ``-j/--workers``,
``-n/--num``, ``--resume``, ``--overwrite`` and ``-q/--quiet`` mean the same everywhere.
(This module, not ``clutterkit/cli.py``, holds them: the root CLI imports every package's
``cli.py``, so options living there would be a circular import.)

Typed values stay typed: a command passes ``seed: int`` on as an int, never as a
``"seed=0"`` string.
"""

from __future__ import annotations

import typer


def out_option(help: str = "Folder to write.") -> typer.models.OptionInfo:
    """``-o/--out`` (required)."""
    return typer.Option(..., "--out", "-o", help=help)


def data_option(help: str = "Dataset folder.", required: bool = True) -> typer.models.OptionInfo:
    """``-d/--data``."""
    return typer.Option(... if required else None, "--data", "-d", help=help)


CONFIG = typer.Option(None, "--config", "-c", help="YAML file of config overrides (a partial "
                      "mapping; variants live in configs/).")
SET = typer.Option([], "--set", metavar="KEY=VALUE", help="Override one config key with a YAML "
                   "value, e.g. --set lr=1e-4; repeatable.")
SEED = typer.Option(0, "--seed", min=0, help="Master seed (image i of a dataset uses "
                    "default_rng((seed, i))).")
DEVICE = typer.Option("auto", "--device", metavar="auto|cpu|cuda", help="Where to run: auto = "
                      "cuda when available, else cpu.")
WORKERS = typer.Option(2, "--workers", "-j", min=1, help="Worker processes.")
NUM = typer.Option(200, "--num", "-n", min=1, help="Number of images.")
RESUME = typer.Option(False, "--resume", help="Continue an interrupted run in --out.")
OVERWRITE = typer.Option(False, "--overwrite", help="Replace what an earlier run of this "
                         "command wrote in --out (never anything else).")
QUIET = typer.Option(False, "--quiet", "-q", help="No progress bar.")
