"""Commands of clutterkit.synth, registered on the root app by :func:`register`.

Every generator module ``synth/<name>.py`` exposes ``build_generator(config_file, sets,
**options) -> Generator`` (see :class:`clutterkit.synth.runner.Generator`);
``clutterkit synth <name>`` wraps it in the runner flags shared by all generators. A
generator's config dataclass may carry ``splits`` (train:val:test ratios, default 8:1:1).
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import typer

from clutterkit.errors import UserError, handle_user_errors

synth_app = typer.Typer(no_args_is_help=True, help="Generate datasets and merge shards.")

GENERATORS = {
    "plants": "Occluded plant cuttings: cut-and-paste composites with OoS control (seed 002).",
    "cucumbers": "Cucumber piles: physics-dropped, RGB-D rendered, F-RGBD fused (seed 000).",
    "ycb": "YCB objects over plain or VisTex-style randomised backgrounds (seed 001).",
}

OUT = typer.Option(..., "--out", "-o", help="Dataset folder to write.")
NUM = typer.Option(200, "--num", "-n", help="Number of images (over all shards).")
SEED = typer.Option(0, "--seed", help="Master seed; image i uses default_rng([seed, i]).")
WORKERS = typer.Option(2, "--workers", "-j", help="Worker processes.")
CONFIG = typer.Option(None, "--config", "-c", help="YAML file of config overrides.")
SET = typer.Option([], "--set", help="Override a config key, e.g. --set oos.range=[0.15,0.3]; "
                                    "repeatable.")
SHARD = typer.Option(None, "--shard", help="Generate only shard k of N (k/N, 1-based), for "
                                          "`synth merge` later.")
RESUME = typer.Option(False, "--resume", help="Continue an interrupted run in --out.")
OVERWRITE = typer.Option(False, "--overwrite", help="Replace the dataset in --out.")
QUIET = typer.Option(False, "--quiet", "-q", help="No progress bar.")
BACKEND = typer.Option("local", "--backend", help="local (this machine's --workers processes) "
                       "or ray (Ray tasks; pip install 'clutterkit[ray]').")
ADDRESS = typer.Option(None, "--address", help="--backend ray: the cluster, auto or "
                       "ray://HOST:PORT (default: a local Ray with --workers CPUs).")


def run_generator(name: str, *, out: Path, num: int, seed: int, workers: int,
                  config: Path | None, sets: list[str], shard: str | None, resume: bool,
                  overwrite: bool, quiet: bool, backend: str = "local",
                  address: str | None = None, **options) -> None:
    """Build generator ``name`` and run it; prints the one-line summary."""
    from clutterkit.synth.runner import RunOptions, parse_shard, run

    module = importlib.import_module(f"clutterkit.synth.{name}")
    generator = module.build_generator(config, list(sets), **options)
    ratios = tuple(getattr(generator.config, "splits", (8.0, 1.0, 1.0)))
    summary = run(generator, RunOptions(out=Path(out), num=num, seed=seed, workers=workers,
                                        shard=parse_shard(shard), resume=resume,
                                        overwrite=overwrite, split_ratios=ratios,
                                        progress=not quiet, backend=backend,
                                        address=address))
    typer.echo(summary.line())


@synth_app.command("plants", help=GENERATORS["plants"])
@handle_user_errors
def plants_command(
    out: Path = OUT, num: int = NUM, seed: int = SEED, workers: int = WORKERS,
    config: Path | None = CONFIG, set_: list[str] = SET, shard: str | None = SHARD,
    resume: bool = RESUME, overwrite: bool = OVERWRITE, quiet: bool = QUIET,
    backend: str = BACKEND, address: str | None = ADDRESS,
    source: str | None = typer.Option(None, "--source", help="Instances from annotated real "
                                      "images: coco:FILE or labelme:DIR (default: built-in "
                                      "procedural cuttings)."),
    backgrounds: Path | None = typer.Option(None, "--backgrounds", help="Folder of empty "
                                            "flat-surface images (default: procedural)."),
) -> None:
    run_generator("plants", out=out, num=num, seed=seed, workers=workers, config=config,
                  sets=set_, shard=shard, resume=resume, overwrite=overwrite, quiet=quiet,
                  backend=backend, address=address, source=source, backgrounds=backgrounds)


def _add_plain_generator(name: str) -> None:
    """``clutterkit synth <name>`` with only the shared flags (options go through --set)."""

    @handle_user_errors
    def command(
        out: Path = OUT, num: int = NUM, seed: int = SEED, workers: int = WORKERS,
        config: Path | None = CONFIG, set_: list[str] = SET, shard: str | None = SHARD,
        resume: bool = RESUME, overwrite: bool = OVERWRITE, quiet: bool = QUIET,
        backend: str = BACKEND, address: str | None = ADDRESS,
    ) -> None:
        run_generator(name, out=out, num=num, seed=seed, workers=workers, config=config,
                      sets=set_, shard=shard, resume=resume, overwrite=overwrite, quiet=quiet,
                      backend=backend, address=address)

    command.__name__ = f"{name}_command"
    synth_app.command(name, help=GENERATORS[name])(command)


for _name in ("cucumbers", "ycb"):
    if importlib.util.find_spec(f"clutterkit.synth.{_name}") is not None:
        _add_plain_generator(_name)


@synth_app.command("merge")
@handle_user_errors
def merge_command(
    inputs: list[Path] = typer.Argument(..., help="Datasets to merge, in order."),
    out: Path = OUT,
    overwrite: bool = OVERWRITE,
) -> None:
    """Merge datasets (e.g. the shards of one run): ids renumbered, card rewritten, validated."""
    import shutil

    from clutterkit.dataset import MANIFEST, merge, validate
    from clutterkit.synth.card import write_card

    if len(inputs) < 2:
        raise UserError("synth merge: give at least two datasets")
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise UserError(f"--out {out}: folder exists and is not empty; pass --overwrite")
        if not (out / MANIFEST).is_file():
            raise UserError(f"--overwrite: {out} is not a clutterkit dataset; refusing to delete")
        shutil.rmtree(out)
    if any(Path(d).resolve() == out.resolve() for d in inputs):
        raise UserError("synth merge: --out must differ from the inputs")
    counts = merge(list(inputs), out)
    write_card(out)
    validate(out)
    typer.echo(f"merged {len(inputs)} datasets into {out}: {sum(counts.values())} images "
               f"(train/val/test {counts['train']}/{counts['val']}/{counts['test']}); "
               f"card: {out / 'card.md'}")


@handle_user_errors
def validate_command(dataset: Path = typer.Argument(..., help="Dataset folder.")) -> None:
    """Check a dataset against the format contract; exit 2 and list problems when invalid."""
    from clutterkit.dataset import check

    problems = check(dataset)
    if len(problems) == 1:
        raise UserError(problems[0])
    if problems:
        for p in problems[:50]:
            typer.echo(f"  {p}", err=True)
        more = " (first 50 shown)" if len(problems) > 50 else ""
        raise UserError(f"{dataset}: {len(problems)} problem(s){more}")
    typer.echo(f"{dataset}: valid")


@handle_user_errors
def card_command(dataset: Path = typer.Argument(..., help="Dataset folder.")) -> None:
    """Rewrite DATASET/card.md from the data (not from the config)."""
    from clutterkit.synth.card import write_card

    path = write_card(dataset)
    typer.echo(f"wrote {path}")


@handle_user_errors
def show_command(
    dataset: Path = typer.Argument(..., help="Dataset folder."),
    split: str = typer.Option("train", "--split", help="Split to show."),
    num: int = typer.Option(16, "--num", "-n", help="Number of tiles."),
    out: Path = typer.Option(..., "--out", "-o", help="PNG to write (contact sheet)."),
) -> None:
    """A contact sheet: coloured instances, class legend and OoS per tile."""
    from clutterkit.synth.sheet import contact_sheet

    path = contact_sheet(dataset, split=split, num=num, out=out)
    typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Add ``clutterkit synth …``, ``validate``, ``card``, ``show`` (and generator extras)."""
    app.add_typer(synth_app, name="synth")
    app.command("validate")(validate_command)
    app.command("card")(card_command)
    app.command("show")(show_command)
    # Commands owned by generator modules, registered when the module is present.
    for module_name, attr, command_name in (("fusion", "fuse_command", "fuse"),
                                            ("augment", "augment_command", "augment")):
        if importlib.util.find_spec(f"clutterkit.synth.{module_name}") is not None:
            module = importlib.import_module(f"clutterkit.synth.{module_name}")
            app.command(command_name)(getattr(module, attr))
