"""``clutterkit sim grasp``: seed 001's target-driven grasping experiment in simulation.

``clutterkit sim grasp --scenario isolated --trials 20 --detector gt --grasper gt --out X
[--objects YCB_ROOT] [--seed S] [--workers J]`` runs ``--trials`` trials per scenario (the
option repeats: ``--scenario isolated --scenario piled``) and writes into ``X`` (claimed
through :mod:`clutterkit.outdir`, kind ``sim``): ``trials.jsonl`` (one
:class:`~clutterkit.sim.trial.TrialResult` a line), ``metrics.json`` (see
:mod:`clutterkit.sim.report`), ``report.md``, ``report.html`` and ``figures/``.

``--objects``: a folder of YCB objects (PyBullet ``Ycb<Name>/model.urdf`` or official
layout, as ``synth ycb``'s ``objects.root``); without it the built-in stand-ins are used.
``--detector``: ``gt`` (the oracle: every object with a few visible pixels, confidence 1) or
a training run folder of ``clutterkit train maskrcnn`` on YCB images
(:mod:`clutterkit.sim.detector`; its categories must be the sim's objects, else one line
and exit 2 before any trial), starting at confidence ``--threshold`` (0.8) and lowering it
as Algorithm 2 does. ``--grasper``: ``gt`` (the best simulated antipodal label) or a
GR-ConvNet run folder (``clutterkit train grconvnet``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from clutterkit import options
from clutterkit.errors import UserError, handle_user_errors
from clutterkit.outdir import atomic_write_text, claim_dir

KIND = "sim"
"""The outdir kind of a ``sim grasp`` folder."""
OWNED = ("trials.jsonl", "metrics.json", "report.md", "report.html", "figures")
"""What ``sim grasp`` writes in its folder."""
MODES = ("gt",)
"""The oracle mode of the detector and the grasper (besides run folders)."""

sim_app = typer.Typer(no_args_is_help=True, help="Simulated grasping experiments (seed 001).")

OBJECTS = typer.Option(None, "--objects", help="Folder of YCB object models (default: the "
                       "built-in stand-ins).")


@sim_app.command("grasp")
@handle_user_errors
def grasp_command(
    out: Path = options.out_option("Folder to write (trials, metrics, report)."),
    scenario: list[str] = typer.Option(["isolated"], "--scenario", "-s", help="isolated, "
                                       "packed, piled or cluttered; repeatable."),
    trials: int = typer.Option(20, "--trials", "-n", min=1, max=100_000,
                               help="Trials per scenario."),
    detector: str = typer.Option("gt", "--detector", help="Target detector: gt (oracle) or "
                                 "a Mask R-CNN run folder (clutterkit train maskrcnn)."),
    threshold: float = typer.Option(0.8, "--threshold", min=0.0, max=1.0, help="Starting "
                                    "detection confidence of a run detector (the thesis's "
                                    "0.8; lowered by 0.1 down to 0.45, Algorithm 2)."),
    grasper: str = typer.Option("gt", "--grasper", help="Grasp chooser: gt (the best "
                                "simulated antipodal label) or a GR-ConvNet run folder."),
    objects: Path = OBJECTS,
    seed: int = options.SEED,
    workers: int = options.WORKERS,
    overwrite: bool = options.OVERWRITE,
    quiet: bool = options.QUIET,
) -> None:
    """Run target-driven grasping trials and write their metrics and report."""
    _check_scenarios(scenario)
    scenarios = list(dict.fromkeys(scenario))
    checkpoint = None if detector in MODES else check_detector(Path(detector), scenarios)
    if grasper not in MODES:
        from clutterkit.train.grconv import is_grasp_run  # start-up: defers numpy, cv2

        if not is_grasp_run(grasper):
            raise UserError(f"--grasper {grasper}: neither gt nor a GR-ConvNet run folder "
                            "(from clutterkit train grconvnet)")
    _check_objects(objects)
    run_grasp(out, scenarios, trials, detector, grasper, objects, seed, workers, overwrite,
              quiet, threshold, checkpoint)


def run_grasp(out: Path, scenarios: list[str], trials: int, detector: str, grasper: str,
              objects: Path | None, seed: int, workers: int, overwrite: bool,
              quiet: bool, threshold: float = 0.8, checkpoint: dict | None = None) -> dict:
    """Run the trials, write ``out`` (module doc) and return the metrics dict;
    ``checkpoint``: the detector run's checkpoint ``{"path", "step"}`` (recorded)."""
    from clutterkit.evaluate.render import write_report  # start-up: defers numpy

    # start-up: defers numpy, cv2, pyrender, pybullet, trimesh, scipy
    from clutterkit.sim.batch import plan, run_all

    # start-up: defers numpy, cv2, pycocotools, pyrender, pybullet, trimesh, scipy
    from clutterkit.sim.report import build_report, summarise

    # start-up: defers numpy, cv2, pyrender, pybullet, trimesh, scipy
    from clutterkit.sim.trial import TrialConfig

    claim = claim_dir(out, KIND, owned=OWNED, overwrite=overwrite)
    try:
        jobs = plan(scenarios, trials, seed)
        start = time.perf_counter()

        def progress(result: dict) -> None:
            if not quiet:
                state = "success" if result["success"] else result["failure"]
                if detector not in MODES:
                    state += f" (target detection {result['perception']})"
                typer.echo(f"{result['scenario']} {result['index']:4d} {result['target']:14s} "
                           f"{state}", err=True)

        config = TrialConfig(grasper=_mode(grasper), detector=_mode(detector),
                             threshold=threshold)
        results = run_all(jobs, config, str(objects) if objects else None, workers, progress)
        seconds = time.perf_counter() - start
        atomic_write_text(out / "trials.jsonl",
                          "".join(json.dumps(r, sort_keys=True) + "\n" for r in results))
        metrics = {"scenarios": summarise(results), "detector": detector, "grasper": grasper,
                   "threshold": threshold, "detector_checkpoint": checkpoint,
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


def _mode(value: str) -> str:
    """``gt``, or the absolute path of a run folder (workers may run elsewhere)."""
    return value if value in MODES else str(Path(value).resolve())


def check_detector(run: Path, scenarios: list[str]) -> dict:
    """One-line UserError unless ``run`` is a training run whose categories cover the sim's
    objects and the scenarios' targets (before anything is written or simulated); returns
    its checkpoint's ``{"path", "step"}``."""
    from clutterkit.sim.detector import check_categories, read_run  # start-up: defers numpy

    # start-up: defers numpy, cv2, pyrender, pybullet, trimesh, scipy
    from clutterkit.synth.grasp_world import TARGETS

    path, ckpt = read_run(run)
    check_categories(run, ckpt, sorted({t for s in scenarios for t in TARGETS[s]}))
    return {"path": str(path.resolve()), "step": ckpt.get("step")}


def _check_scenarios(scenarios: list[str]) -> None:
    # start-up: defers numpy, cv2, pyrender, pybullet, trimesh, scipy
    from clutterkit.synth.grasp_world import SCENARIOS

    for s in scenarios:
        if s not in SCENARIOS:
            raise UserError(f"--scenario {s}: not one of {', '.join(SCENARIOS)}")


def _check_objects(objects: Path | None) -> None:
    if objects is not None:
        # start-up: defers numpy, pybullet, trimesh, scipy
        from clutterkit.synth.ycb_meshes import describe_models

        # start-up: defers numpy, pybullet, trimesh, scipy
        from clutterkit.synth.ycb_objects import OBJECTS

        describe_models([o.name for o in OBJECTS], objects)  # one-line error when incomplete


def register(app: typer.Typer) -> None:
    """Add ``clutterkit sim`` to the root app."""
    app.add_typer(sim_app, name="sim")
