"""Commands of clutterkit.synth, registered on the root app by :func:`register`.

``clutterkit synth <name>`` runs one generator of :data:`GENERATORS` through the runner
(:mod:`clutterkit.synth.runner`) with the flags every generator shares; ``synth merge``,
``validate``, ``card``, ``show``, ``fuse`` and ``augment`` work on datasets and captures.

Start-up stays cheap (``clutterkit --help`` in a fraction of a second; generating plants
never imports torch): this module imports only typer and the shared option objects, and
each command imports what it needs when it runs. :data:`GENERATORS` maps a name to a plain
builder function; each builder imports its own generator module.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import typer

from clutterkit.errors import UserError, c_output_silenced, handle_user_errors
from clutterkit.options import (
    CONFIG,
    OVERWRITE,
    QUIET,
    RESUME,
    SEED,
    WORKERS,
    num_option,
    out_option,
    set_option,
)
from clutterkit.outdir import check_dir, claim_dir
from clutterkit.progress import ProgressBar

synth_app = typer.Typer(no_args_is_help=True, help="Generate datasets and merge shards.")


# ----------------------------------------------------------------------------- generators


def build_plants(config: Path | None, sets: list[str], **options: Any):
    """The plant-cuttings generator (``synth/plants.py``); ``options``: source, backgrounds."""
    # start-up: defers numpy, cv2, pycocotools, PIL
    from clutterkit.synth.plants import build_generator

    return build_generator(config, sets, **options)


def build_cucumbers(config: Path | None, sets: list[str]):
    """The cucumber-pile generator (``synth/cucumbers.py``)."""
    with c_output_silenced():  # pybullet prints its build time from C when imported
        # start-up: defers numpy, cv2, pycocotools, pybullet, trimesh, scipy
        from clutterkit.synth.cucumbers import build_generator
    return build_generator(config, sets)


def build_ycb(config: Path | None, sets: list[str]):
    """The YCB-objects generator (``synth/ycb.py``)."""
    with c_output_silenced():  # pybullet prints its build time from C when imported
        # start-up: defers numpy, cv2, pycocotools, pyrender, pybullet, trimesh, scipy
        from clutterkit.synth.ycb import build_generator
    return build_generator(config, sets)


def build_sim(config: Path | None, sets: list[str]):
    """The grasping world's frames (``synth/sim_frames.py``)."""
    with c_output_silenced():  # pybullet prints its build time from C when imported
        # start-up: defers numpy, cv2, pycocotools, pyrender, pybullet, trimesh, scipy
        from clutterkit.synth.sim_frames import build_generator
    return build_generator(config, sets)


GENERATORS: dict[str, Callable[..., Any]] = {
    "plants": build_plants,
    "cucumbers": build_cucumbers,
    "ycb": build_ycb,
    "sim": build_sim,
}
"""``clutterkit synth <name>``: the builder of each generator, ``(config, sets) -> Generator``."""

GENERATOR_HELP = {
    "plants": "Occluded plant cuttings: cut-and-paste composites with OoS control (seed 002).",
    "cucumbers": "Cucumber piles: physics-dropped, RGB-D rendered, F-RGBD fused (seed 000).",
    "ycb": "YCB objects over plain or VisTex-style randomised backgrounds (seed 001).",
    "sim": "Frames of the grasping simulation's camera (sim grasp's scenarios), with masks and "
           "simulated grasp labels: trains its --detector and --grasper (seed 001).",
}
SET_EXAMPLES = {"plants": "oos.range=[0.15,0.3]", "cucumbers": "pile.max=20",
                "ycb": "scenes=cluttered", "sim": "scenarios=[piled,cluttered]"}
"""A ``--set`` each generator accepts, shown in its help."""

OUT = out_option("Dataset folder to write.")
NUM = num_option(help="Number of images (over all shards).")
SHARD = typer.Option(None, "--shard", metavar="K/N", help="Generate only shard k of N "
                     "(1-based), for `synth merge` later.")
Backend = Literal["local", "ray"]
"""Where generation runs (``--backend``)."""
BACKEND = typer.Option("local", "--backend", help="local (this machine's "
                       "--workers processes) or ray (Ray tasks; pip install 'clutterkit[ray]').")
ADDRESS = typer.Option(None, "--address", help="--backend ray: the cluster, auto or "
                       "ray://HOST:PORT (default: a local Ray with --workers CPUs).")
DATASET = typer.Argument(..., metavar="DATASET", help="Dataset folder.")


def run_generator(name: str, *, out: Path, num: int, seed: int, workers: int,
                  config: Path | None, sets: list[str], shard: str | None, resume: bool,
                  overwrite: bool, quiet: bool, backend: str = "local",
                  address: str | None = None, **options: Any) -> None:
    """Build generator ``name`` of :data:`GENERATORS` and run it; prints the one-line summary."""
    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.synth.runner import RunOptions, parse_shard, run

    shard_range = parse_shard(shard)
    generator = GENERATORS[name](config, list(sets), **options)
    summary = run(generator, RunOptions(out=Path(out), num=num, seed=seed, workers=workers,
                                        shard=shard_range, resume=resume,
                                        overwrite=overwrite,
                                        split_ratios=tuple(generator.config.splits),
                                        progress=not quiet, backend=backend,
                                        address=address))
    typer.echo(summary.line())


@synth_app.command("plants", help=GENERATOR_HELP["plants"])
@handle_user_errors
def plants_command(
    out: Path = OUT, num: int = NUM, seed: int = SEED, workers: int = WORKERS,
    config: Path | None = CONFIG, set_: list[str] = set_option(SET_EXAMPLES["plants"]),
    shard: str | None = SHARD, resume: bool = RESUME, overwrite: bool = OVERWRITE,
    quiet: bool = QUIET, backend: Backend = BACKEND, address: str | None = ADDRESS,
    source: list[str] = typer.Option([], "--source", metavar="coco:FILE|labelme:DIR",
                                     help="Instances from annotated real images, repeatable "
                                     "(default: built-in procedural cuttings). --set "
                                     "source_labels=keep keeps their labels as categories; "
                                     "--set source_categories=[a,b] picks labels."),
    backgrounds: Path | None = typer.Option(None, "--backgrounds", help="Folder of empty "
                                            "flat-surface images (default: procedural)."),
) -> None:
    run_generator("plants", out=out, num=num, seed=seed, workers=workers, config=config,
                  sets=set_, shard=shard, resume=resume, overwrite=overwrite, quiet=quiet,
                  backend=backend, address=address, source=(source[0] if len(source) == 1 else source) or None,
                  backgrounds=backgrounds)


def _add_plain_generator(name: str) -> None:
    """``clutterkit synth <name>`` with only the shared flags (options go through --set)."""

    @handle_user_errors
    def command(
        out: Path = OUT, num: int = NUM, seed: int = SEED, workers: int = WORKERS,
        config: Path | None = CONFIG, set_: list[str] = set_option(SET_EXAMPLES[name]),
        shard: str | None = SHARD, resume: bool = RESUME, overwrite: bool = OVERWRITE,
        quiet: bool = QUIET, backend: Backend = BACKEND, address: str | None = ADDRESS,
    ) -> None:
        run_generator(name, out=out, num=num, seed=seed, workers=workers, config=config,
                      sets=set_, shard=shard, resume=resume, overwrite=overwrite, quiet=quiet,
                      backend=backend, address=address)

    command.__name__ = f"{name}_command"
    synth_app.command(name, help=GENERATOR_HELP[name])(command)


for _name in GENERATORS:
    if _name != "plants":
        _add_plain_generator(_name)


# ----------------------------------------------------------------------------- datasets


@synth_app.command("merge")
@handle_user_errors
def merge_command(
    inputs: list[Path] = typer.Argument(..., metavar="DATASET...", help="Datasets to merge, "
                                        "in order."),
    out: Path = OUT,
    overwrite: bool = OVERWRITE,
    quiet: bool = QUIET,
) -> None:
    """Merge datasets (e.g. the shards of one run): ids renumbered, card rewritten, validated."""
    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.merge import read_inputs, write_merged
    from clutterkit.synth.card import write_card  # start-up: defers numpy, cv2, pycocotools
    from clutterkit.synth.runner import (  # start-up: defers numpy, cv2, pycocotools
        DATASET_KIND,
        DATASET_OUTPUTS,
        dataset_legacy,
    )
    from clutterkit.validate import validate  # start-up: defers numpy, cv2, pycocotools

    if len(inputs) < 2:
        raise UserError("synth merge: give at least two datasets")
    claim = {"owned": DATASET_OUTPUTS, "overwrite": overwrite, "inputs": inputs,
             "legacy": dataset_legacy(out)}
    check_dir(out, DATASET_KIND, **claim)  # --out vs the inputs, before reading anything
    read = read_inputs(list(inputs))  # every input and each file it names, before --out
    folder = claim_dir(out, DATASET_KIND, **claim)
    try:
        with ProgressBar("merging", read.num_images, enabled=not quiet) as bar:
            counts = write_merged(read, out, on_image=bar.advance)
        write_card(out)
        with ProgressBar("validating", 0, enabled=not quiet) as bar:
            validate(out, progress=bar.update)
    except BaseException:  # e.g. inputs of two generators: leave no half dataset behind
        folder.discard()
        raise
    finally:
        folder.release()
    typer.echo(f"merged {len(inputs)} datasets into {out}: {sum(counts.values())} images "
               f"(train/val/test {counts['train']}/{counts['val']}/{counts['test']}); "
               f"card: {out / 'card.md'}")


@handle_user_errors
def validate_command(
    dataset: Path = DATASET,
    quick: bool = typer.Option(False, "--quick", help="Skip decoding images/ and the channel "
                               "PNGs (their presence is still checked)."),
    workers: int = WORKERS,
    quiet: bool = QUIET,
) -> None:
    """Check a dataset against the whole format contract; list every problem, exit 2 if any."""
    from clutterkit.validate import check, summarize  # start-up: defers numpy, cv2, pycocotools

    with ProgressBar("validating", 0, enabled=not quiet) as bar:
        problems = check(dataset, quick=quick, workers=workers, progress=bar.update)
    if len(problems) > 1:
        for problem in problems:
            typer.echo(f"  {problem}", err=True)
    if problems:
        raise UserError(summarize(dataset, problems))
    typer.echo(f"{dataset}: valid{' (quick check)' if quick else ''}")


@handle_user_errors
def card_command(dataset: Path = DATASET) -> None:
    """Rewrite DATASET/card.md from the data (not from the config)."""
    from clutterkit.dataset import read_manifest  # start-up: defers numpy, cv2, pycocotools
    from clutterkit.synth.card import write_card  # start-up: defers numpy, cv2, pycocotools

    read_manifest(dataset)  # a dataset, or one line saying why not
    path = write_card(dataset)
    typer.echo(f"wrote {path}")


@handle_user_errors
def show_command(
    dataset: Path = DATASET,
    split: str = typer.Option("train", "--split", help="Split to show."),
    num: int = typer.Option(16, "--num", "-n", min=1, help="Number of tiles (at most 400)."),
    out: Path = out_option("PNG to write (contact sheet)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a contact sheet that "
                                   "`clutterkit show` wrote (never another file)."),
) -> None:
    """A contact sheet: coloured instances, class legend and OoS per tile."""
    from clutterkit.synth.sheet import contact_sheet  # start-up: defers numpy, cv2, pycocotools

    path = contact_sheet(dataset, split=split, num=num, out=out, overwrite=overwrite)
    typer.echo(f"wrote {path}")


# ----------------------------------------------------------------------------- captures


@handle_user_errors
def fuse_command(
    rgb: Path = typer.Option(..., "--rgb", help="Folder of colour PNGs."),
    depth: Path = typer.Option(..., "--depth", help="Folder of 16-bit depth PNGs, same names."),
    out: Path = out_option("Folder to write fused/ (and depth/ when filtered) into."),
    alpha: str = typer.Option("0.75", "--alpha", help="α of Eq. 1 (>= 0), or 'auto'."),
    filters: str = typer.Option("", "--filters", help="Depth filters, comma-separated: "
                                "temporal (frames in name order as one sequence), holes."),
    depth_scale: float = typer.Option(0.001, "--depth-scale", help="Metres per depth unit."),
    near: float = typer.Option(0.35, "--near", help="Depth (m) mapped to D = 0."),
    far: float = typer.Option(0.75, "--far", help="Depth (m) mapped to D = 255."),
    near_bright: bool = typer.Option(False, "--near-bright", help="Invert D (near bright)."),
    hole_mode: str = typer.Option("farthest", "--hole-mode", metavar="farthest|nearest",
                                  help="Which neighbour fills a depth hole."),
    overwrite: bool = OVERWRITE,
    quiet: bool = QUIET,
) -> None:
    """Fuse real RGB-D captures into F-RGBD images (seed 000 Eq. 1)."""
    from clutterkit.synth.fusion import fuse_folders  # start-up: defers numpy, cv2

    line = fuse_folders(rgb, depth, out, alpha=alpha, filters=filters, depth_scale=depth_scale,
                        near=near, far=far, near_bright=near_bright, hole_mode=hole_mode,
                        overwrite=overwrite, progress=not quiet)
    typer.echo(line)


@handle_user_errors
def augment_command(
    dataset: Path = typer.Argument(..., metavar="DATASET", help="Source dataset folder."),
    out: Path = OUT,
    copies: int = typer.Option(2, "--copies", "-k", min=1, help="Augmented copies per "
                               "image."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed; copy c of image i is drawn from "
                             "default_rng([seed, i, c])."),
    splits: str = typer.Option("train", "--splits", help="Comma list of splits to augment; "
                               "other splits are copied unchanged."),
    no_originals: bool = typer.Option(False, "--no-originals", help="Leave the original images "
                                      "of the augmented splits out."),
    overwrite: bool = OVERWRITE,
    quiet: bool = QUIET,
) -> None:
    """Augment a dataset offline with the thesis's Table 3.1 (seed 001): writes a valid dataset
    with its own card."""
    # start-up: defers numpy, torch, cv2, pycocotools, scipy, albumentations
    from clutterkit.synth.augment import augment_to

    typer.echo(augment_to(dataset, out, copies=copies, seed=seed, splits=splits,
                          keep_originals=not no_originals, overwrite=overwrite,
                          progress=not quiet))


def register(app: typer.Typer) -> None:
    """Add ``clutterkit synth …``, ``validate``, ``card``, ``show``, ``fuse``, ``augment``."""
    app.add_typer(synth_app, name="synth")
    app.command("validate")(validate_command)
    app.command("card")(card_command)
    app.command("show")(show_command)
    app.command("fuse")(fuse_command)
    app.command("augment")(augment_command)
