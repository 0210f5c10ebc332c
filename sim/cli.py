"""``clutterkit sim grasp``: seed 001's target-driven grasping experiment in simulation.

``clutterkit sim grasp --scenario isolated --trials 20 --detector gt --grasper gt --out X
[--objects YCB_ROOT] [--seed S] [--workers J]`` runs ``--trials`` trials per scenario (the
option repeats: ``--scenario isolated --scenario piled``) and writes into ``X`` (claimed
through :mod:`clutterkit.outdir`, kind ``sim``): ``trials.jsonl`` (one
:class:`~clutterkit.sim.trial.TrialResult` a line), ``metrics.json`` (see
:mod:`clutterkit.sim.report`), ``report.md``, ``report.html`` and ``figures/``.

``--objects``: a folder of YCB objects (PyBullet ``Ycb<Name>/model.urdf`` or official
layout, as ``synth ycb``'s ``objects.root``); without it the built-in stand-ins are used.
Only the oracle modes ``gt`` exist so far for ``--detector`` and ``--grasper``.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from clutterkit import options
from clutterkit.errors import UserError, handle_user_errors

KIND = "sim"
"""The outdir kind of a ``sim grasp`` folder."""
OWNED = ("trials.jsonl", "metrics.json", "report.md", "report.html", "figures")
"""What ``sim grasp`` writes in its folder."""
MODES = ("gt",)
"""The detector and grasper modes available."""

sim_app = typer.Typer(no_args_is_help=True, help="Simulated grasping experiments (seed 001).")


@sim_app.command("grasp")
@handle_user_errors
def grasp_command(
    out: Path = options.out_option("Folder to write (trials, metrics, report)."),
    scenario: list[str] = typer.Option(["isolated"], "--scenario", "-s", help="isolated, "
                                       "packed, piled or cluttered; repeatable."),
    trials: int = typer.Option(20, "--trials", "-n", min=1, max=100_000,
                               help="Trials per scenario."),
    detector: str = typer.Option("gt", "--detector", help="Target detector: gt (oracle)."),
    grasper: str = typer.Option("gt", "--grasper", help="Grasp chooser: gt (the best "
                                "simulated antipodal label)."),
    objects: Path = typer.Option(None, "--objects", help="Folder of YCB object models "
                                 "(default: the built-in stand-ins)."),
    seed: int = options.SEED,
    workers: int = options.WORKERS,
    overwrite: bool = options.OVERWRITE,
    quiet: bool = options.QUIET,
) -> None:
    """Run target-driven grasping trials and write their metrics and report."""
    from clutterkit.sim.world import SCENARIOS

    for s in scenario:
        if s not in SCENARIOS:
            raise UserError(f"--scenario {s}: not one of {', '.join(SCENARIOS)}")
    for flag, mode in (("--detector", detector), ("--grasper", grasper)):
        if mode not in MODES:
            raise UserError(f"{flag} {mode}: only {', '.join(MODES)} is available so far")
    if objects is not None:
        from clutterkit.synth.ycb_meshes import describe_models
        from clutterkit.synth.ycb_objects import OBJECTS

        describe_models([o.name for o in OBJECTS], objects)  # one-line error when incomplete
    run_grasp(out, list(dict.fromkeys(scenario)), trials, detector, grasper, objects, seed,
              workers, overwrite, quiet)


def run_grasp(out: Path, scenarios: list[str], trials: int, detector: str, grasper: str,
              objects: Path | None, seed: int, workers: int, overwrite: bool,
              quiet: bool) -> dict:
    """Run the trials, write ``out`` (module doc) and return the metrics dict."""
    import json

    from clutterkit.evaluate.render import write_report
    from clutterkit.outdir import atomic_write_text, claim_dir
    from clutterkit.sim.batch import plan, run_all
    from clutterkit.sim.report import build_report, summarise
    from clutterkit.sim.trial import TrialConfig

    claim = claim_dir(out, KIND, owned=OWNED, overwrite=overwrite)
    try:
        jobs = plan(scenarios, trials, seed)
        start = time.perf_counter()

        def progress(result: dict) -> None:
            if not quiet:
                state = "success" if result["success"] else result["failure"]
                typer.echo(f"{result['scenario']} {result['index']:4d} {result['target']:14s} "
                           f"{state}", err=True)

        results = run_all(jobs, TrialConfig(), str(objects) if objects else None, workers,
                          progress)
        seconds = time.perf_counter() - start
        atomic_write_text(out / "trials.jsonl",
                          "".join(json.dumps(r, sort_keys=True) + "\n" for r in results))
        metrics = {"scenarios": summarise(results), "detector": detector, "grasper": grasper,
                   "objects": str(objects) if objects else "stand-ins", "seed": seed,
                   "workers": workers, "seconds": round(seconds, 2),
                   "trials_per_second": len(results) / seconds if seconds > 0 else None}
        write_report(build_report(metrics), out)
    finally:
        claim.release()
    rates = ", ".join(f"{s} {m['success_rate']:.0%} of {m['trials']}"
                      for s, m in metrics["scenarios"].items())
    typer.echo(f"success: {rates}; {metrics['trials_per_second']:.3f} trials/s -> {out}")
    return metrics


def register(app: typer.Typer) -> None:
    """Add ``clutterkit sim`` to the root app."""
    app.add_typer(sim_app, name="sim")
