"""Run many trials, in parallel worker processes, deterministically for a seed.

Trial ``i`` of scenario ``s`` uses ``numpy.random.default_rng([seed, SCENARIOS.index(s),
i])`` and nothing else, and its own physics client, so its result does not depend on the
worker count or order. Its target is ``TARGETS[s][i % len(TARGETS[s])]`` (every target in
turn, §4.3). Each worker loads the object models, the shape cache and the renderer once.
Workers are spawned (not forked: an EGL context must not cross a fork).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from clutterkit.sim.trial import TrialConfig, TrialResult, run_trial
from clutterkit.sim.world import ALL_NAMES, SCENARIOS, TARGETS, GraspWorld, make_renderer


@dataclass(frozen=True)
class TrialJob:
    """One trial to run: ``scenario``, ``index`` within it, ``seed``."""

    scenario: str
    index: int
    seed: int

    @property
    def target(self) -> str:
        """The target object of this trial."""
        targets = TARGETS[self.scenario]
        return targets[self.index % len(targets)]


def plan(scenarios: Sequence[str], trials: int, seed: int) -> list[TrialJob]:
    """The jobs: ``trials`` per scenario, in scenario then index order."""
    return [TrialJob(s, i, seed) for s in scenarios for i in range(trials)]


_WORKER: dict = {}


def _init(config: TrialConfig, objects_root: str | None) -> None:
    from clutterkit.synth.physics import ShapeCache
    from clutterkit.synth.ycb_meshes import load_models

    _WORKER["config"] = config
    _WORKER["models"] = load_models(list(ALL_NAMES), objects_root)
    _WORKER["shapes"] = ShapeCache()
    _WORKER["renderer"] = make_renderer(config.world)


def _run(job: TrialJob) -> dict:
    cfg = _WORKER["config"]
    world = GraspWorld(cfg.world, _WORKER["models"], _WORKER["shapes"], _WORKER["renderer"])
    try:
        rng = np.random.default_rng([job.seed, SCENARIOS.index(job.scenario), job.index])
        return run_trial(world, job.scenario, job.index, job.target, cfg, rng).to_dict()
    finally:
        world.close()


def run_jobs(jobs: Sequence[TrialJob], config: TrialConfig, objects_root: str | None,
             workers: int = 1) -> Iterator[dict]:
    """Run ``jobs`` (in this process when ``workers`` is 1), yielding each
    :class:`TrialResult` as a dict in job order."""
    if workers <= 1 or len(jobs) <= 1:
        _init(config, objects_root)
        for job in jobs:
            yield _run(job)
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(workers, len(jobs)), initializer=_init,
                  initargs=(config, objects_root)) as pool:
        yield from pool.imap(_run, jobs)


def run_all(jobs: Sequence[TrialJob], config: TrialConfig, objects_root: str | None,
            workers: int = 1, progress: Callable[[dict], None] | None = None) -> list[dict]:
    """All results of ``jobs`` (see :func:`run_jobs`), calling ``progress`` after each."""
    results = []
    for result in run_jobs(jobs, config, objects_root, workers):
        results.append(result)
        if progress is not None:
            progress(result)
    return results


__all__ = ["TrialJob", "TrialResult", "plan", "run_all", "run_jobs"]
