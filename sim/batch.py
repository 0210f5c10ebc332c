"""Run many trials, in parallel worker processes, deterministically for a seed.

Trial ``i`` of scenario ``s`` uses ``numpy.random.default_rng([seed, SCENARIOS.index(s),
i])`` and nothing else, and its own physics client, so its result does not depend on the
worker count or order. Its target is ``TARGETS[s][i % len(TARGETS[s])]`` (every target in
turn, §4.3). Each worker loads the object models, the shape cache and the renderer once.
Workers are spawned (not forked: an EGL context must not cross a fork).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from clutterkit.sim.detector import load_detector
from clutterkit.sim.trial import TrialConfig, TrialResult, load_grasper, run_trial
from clutterkit.synth.grasp_world import ALL_NAMES, SCENARIOS, TARGETS, GraspWorld, make_renderer
from clutterkit.synth.physics import ShapeCache
from clutterkit.synth.ycb_meshes import load_models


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


def init_worker(config: TrialConfig, objects_root: str | None, threads: int = 0) -> None:
    """Load this process's object models, shape cache, renderer and networks (once per
    worker); ``threads`` > 0 caps torch's CPU threads (a share of the cores per worker)."""
    if threads > 0 and (config.grasper != "gt" or config.detector != "gt"):
        import torch  # start-up: defers torch

        torch.set_num_threads(threads)

    if config.grasper != "gt":  # torch first: importing it after EGL starts crashes

        load_grasper(config.grasper)
    if config.detector != "gt":
        load_detector(config.detector)
    _WORKER["config"] = config
    if "models" not in _WORKER or _WORKER.get("root", "") != objects_root:
        _WORKER["models"] = load_models(list(ALL_NAMES), objects_root)
        _WORKER["root"] = objects_root
    _WORKER["shapes"] = ShapeCache()
    _WORKER["renderer"] = make_renderer(config.world)


def worker_world() -> tuple[GraspWorld, TrialConfig]:
    """A fresh, empty world of this worker (see :func:`init_worker`) and its config."""
    cfg = _WORKER["config"]
    return GraspWorld(cfg.world, _WORKER["models"], _WORKER["shapes"], _WORKER["renderer"]), cfg


def _run(job: TrialJob) -> dict:
    world, cfg = worker_world()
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
        init_worker(config, objects_root)
        for job in jobs:
            yield _run(job)
        return
    ctx = multiprocessing.get_context("spawn")
    count = min(workers, len(jobs))
    threads = max(1, (os.cpu_count() or 1) // count)
    with ctx.Pool(count, initializer=init_worker,
                  initargs=(config, objects_root, threads)) as pool:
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


__all__ = ["TrialJob", "TrialResult", "init_worker", "plan", "run_all", "run_jobs", "worker_world"]
