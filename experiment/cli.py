"""``clutterkit experiment list`` and ``clutterkit experiment run NAME|FILE --out X``.

Registered on the root app by :func:`register`; heavy imports (torch, the generators) happen
inside the commands, so ``clutterkit --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

import typer

from clutterkit.errors import handle_user_errors
from clutterkit.options import OVERWRITE, QUIET, RESUME, Device, out_option, set_option

experiment_app = typer.Typer(no_args_is_help=True, help="Re-run a source work's headline "
                             "experiment: synthesize, train, evaluate, compare with the paper.")


@experiment_app.command("list")
@handle_user_errors
def list_command() -> None:
    """The built-in experiments (configs/experiments/*.yaml) and their claims."""
    from clutterkit.experiment.recipe import builtin_names, load_recipe  # start-up: defers yaml
    from clutterkit.experiment.runner import describe  # start-up: defers numpy, cv2, pycocotools

    for name in builtin_names():
        recipe, _ = load_recipe(name)
        typer.echo(describe(recipe))


@experiment_app.command("run")
@handle_user_errors
def run_command(
    name: str = typer.Argument(..., metavar="NAME|FILE", help="A built-in experiment "
                               "(frgbd, dr, occlusion, cip) or a recipe YAML file."),
    out: Path = out_option("Experiment folder X to write."),
    scale: str = typer.Option("smoke", "--scale", metavar="smoke|cpu|paper", help="smoke: "
                              "seconds per stage; cpu: <= 30 min on 2 cores; paper: the "
                              "seed's counts and schedules (a GPU)."),
    sets: list[str] = set_option("arms.YRGB.cpu.steps=500"),
    device: Device | None = typer.Option(None, "--device", help="Where to train and predict "
                                         "(default: the recipe's, auto)."),
    reuse: Path | None = typer.Option(None, "--reuse", metavar="Y", help="A finished (or "
                                      "partly finished) experiment folder of the recipe this "
                                      "one uses (cip: an occlusion run): its stages with the "
                                      "same specification are read from Y in place, never "
                                      "rerun; Y is never written."),
    resume: bool = RESUME,
    overwrite: bool = OVERWRITE,
    quiet: bool = QUIET,
) -> None:
    """Run every stage (reusing finished ones), then write results.json and the report."""
    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.experiment.runner import run_experiment

    results = run_experiment(name, out, scale=scale, sets=sets, resume=resume,
                             overwrite=overwrite, device=device, quiet=quiet, reuse=reuse,
                             echo=typer.echo)
    for claim in results["claims"]:
        typer.echo(claim["sentence"])
    typer.echo(f"results: {Path(out) / 'results.json'}; report: {Path(out) / 'report.html'}")


def register(app: typer.Typer) -> None:
    """Add ``clutterkit experiment`` to the root app."""
    app.add_typer(experiment_app, name="experiment")
