"""``clutterkit experiment run``: claim ``X``, run every stage, judge the claims, report.

Flow: load the recipe (:mod:`clutterkit.experiment.recipe`) → check ``X`` and, with
``--resume``, that it was started with the same resolved recipe and scale → claim ``X``
through :func:`clutterkit.outdir.claim_dir` (kind ``experiment``) → write
``X/experiment.json`` (resolved recipe, scale, clutterkit version, ``git describe``) → run
the stages of :mod:`clutterkit.experiment.stages` in order (a finished stage is reused;
with ``--reuse Y`` the stages of what the recipe ``uses`` are read from Y in place, after
:func:`clutterkit.experiment.reuse.plan_reuse` checked them, and ``experiment.json``
records them under ``reused``: stage id → folder) →
``X/results.json`` (per claim: ours, the seed's, the difference, reproduced, a sentence;
the seed tables with ours; per-arm summaries) → ``X/report.md`` + ``X/report.html``
(:mod:`clutterkit.experiment.report`).

Determinism: every dataset has its recipe seed, every run its config seed, and training on
CPU is deterministic, so the same command on the same machine gives the same numbers (the
timings, FPS and ms per image, excepted); a run resumed after a crash gives the numbers of
an uninterrupted one.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from pathlib import Path

from clutterkit import __version__
from clutterkit.config import to_dict
from clutterkit.dataset import read_json, utc_now
from clutterkit.errors import UserError
from clutterkit.experiment.recipe import SCALES, Recipe, load_recipe
from clutterkit.experiment.reuse import plan_reuse
from clutterkit.experiment.stages import (
    SCORES_DIR,
    STAGES_DIR,
    Context,
    check_folders,
    fetch_pretrained,
    plan_stages,
    run_stage,
)
from clutterkit.outdir import atomic_write_json, check_dir, claim_dir

KIND = "experiment"
"""The outdir kind of an experiment folder."""
OWNED = ("experiment.json", "results.json", "report.md", "report.html", "metrics.json",
         "figures", "data", "runs", "pred", "eval", "grasps", "trials", SCORES_DIR,
         STAGES_DIR)
"""Everything an experiment writes in ``X`` (``--overwrite`` deletes these only)."""


def code_version() -> dict:
    """``{"clutterkit": __version__, "git": "git describe --always --dirty" or None}``."""
    root = Path(__file__).resolve().parent.parent
    try:
        done = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty",
                               "--tags"], capture_output=True, text=True, timeout=10,
                              check=False)
        git = done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else None
    except (OSError, subprocess.SubprocessError):
        git = None
    return {"clutterkit": __version__, "git": git}


def _check_resume(out: Path, resolved: dict, scale: str) -> dict:
    """``--resume`` needs ``X/experiment.json`` of the same recipe (the device aside) and
    scale; returns that file's content."""
    path = out / "experiment.json"
    if not path.is_file():
        raise UserError(f"--resume: {out} holds no experiment.json (nothing to resume; start "
                        "without --resume or pass --overwrite)")
    previous = read_json(path)
    if not isinstance(previous, dict) or previous.get("scale") != scale:
        raise UserError(f"--resume: {out} was started at scale "
                        f"{previous.get('scale') if isinstance(previous, dict) else '?'}, "
                        f"now {scale}; resume with the same --scale")
    before = {k: v for k, v in (previous.get("recipe") or {}).items() if k != "device"}
    now = {k: v for k, v in resolved.items() if k != "device"}  # may change between tries
    for key, value in now.items():  # a key added since (e.g. uses) that this recipe leaves off
        if value is None:
            before.setdefault(key, None)
    if before != now:
        changed = sorted(k for k in set(now) | set(before) if now.get(k) != before.get(k))
        raise UserError(f"--resume: {out} was started with another recipe (differs in "
                        f"{', '.join(changed[:4])}); resume with the same recipe and --set, "
                        "or pass --overwrite")
    return previous


def _reuse_folder(out: Path, previous: dict | None, reuse: Path | None) -> Path | None:
    """The folder to read the used stages from: ``--reuse``, or on ``--resume`` the one
    ``X/experiment.json`` recorded (a different one, or a new one, is refused)."""
    if previous is None:
        return reuse
    recorded = sorted(set((previous.get("reused") or {}).values()))
    if reuse is None:
        return Path(recorded[0]) if recorded else None
    if not recorded:
        raise UserError(f"--resume: {out} was started without --reuse and runs those stages "
                        "itself; resume without --reuse (or start afresh with --overwrite)")
    if recorded != [str(Path(reuse).resolve())]:
        raise UserError(f"--resume: {out} was started reading stages from {recorded[0]}, not "
                        f"{Path(reuse).resolve()}; resume with that --reuse")
    return reuse


def run_experiment(name_or_file: str, out: Path, *, scale: str = "smoke",
                   sets: list[str] | tuple[str, ...] = (), resume: bool = False,
                   overwrite: bool = False, device: str | None = None, quiet: bool = True,
                   reuse: Path | None = None, echo: Callable[[str], None] = print) -> dict:
    """Run experiment ``name_or_file`` (a built-in name or a recipe YAML) into ``out``.

    ``reuse``: a (partly) finished experiment folder of the recipe this one ``uses``; those
    stages are read from it and never run (it is never written). Returns the
    ``results.json`` content. Raises :class:`UserError` on bad input, before ``out`` is
    touched.
    """
    if scale not in SCALES:
        raise UserError(f"--scale {scale!r}: expected one of {', '.join(SCALES)}")
    recipe, recipe_file = load_recipe(name_or_file, sets)
    if device is not None:
        recipe.device = device
    out = Path(out)
    resolved = to_dict(recipe)
    inputs = [] if reuse is None else [reuse]
    check_dir(out, KIND, owned=OWNED, resume=resume, overwrite=overwrite, inputs=inputs,
              legacy="experiment.json")
    previous = _check_resume(out, resolved, scale) if resume else None
    reuse = _reuse_folder(out, previous, reuse)
    ctx = Context(recipe, recipe_file, out, scale, device=recipe.device, quiet=quiet)
    check_folders(ctx)
    if reuse is not None:
        try:
            ctx.sources = plan_reuse(ctx, Path(reuse), echo)
        except UserError as err:
            if previous is None:
                raise
            raise UserError(f"{err} ({out} was started reading these stages from there; "
                            "restore that folder, or start afresh with --overwrite)") from None
    fetch_pretrained(ctx, resume=resume)  # offline, a pretrained start fails here, before X is touched
    claim = claim_dir(out, KIND, owned=OWNED, resume=resume, overwrite=overwrite,
                      inputs=[*inputs, *ctx.sources.values()], legacy="experiment.json")
    try:
        if not resume:
            atomic_write_json(out / "experiment.json", {
                "recipe": resolved, "recipe_file": str(recipe_file), "scale": scale,
                "sets": list(sets), "reused": {k: str(v) for k, v in ctx.sources.items()},
                "code": code_version(), "created": utc_now()})
        stages = plan_stages(recipe)
        echo(f"experiment {recipe.name} at scale {scale}: {len(stages)} stages → {out}")
        records = {}
        for k, stage in enumerate(stages, 1):
            echo(f"[{k}/{len(stages)}] {stage.label}")
            records[stage.id] = run_stage(ctx, stage, lambda line: echo(line))
        from clutterkit.experiment.report import write_results_and_report  # start-up: defers jinja2

        results = write_results_and_report(ctx, records)
    finally:
        claim.release()
    return results


def describe(recipe: Recipe) -> str:
    """One line of ``experiment list``: name, seed work, claims."""
    claims = "; ".join(c.statement for c in recipe.claims)
    return f"{recipe.name:<10} {recipe.title} ({recipe.seed_work}). Claims: {claims}"
