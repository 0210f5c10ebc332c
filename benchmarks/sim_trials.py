"""``sim grasp`` throughput: trials/s per scenario with 1 and 2 worker processes, side by side.

For each worker count (1: in this process; 2: a spawned pool, as ``sim grasp --workers 2``)
it runs ``--trials`` trials of every scenario with the oracle detector and grasper
(``--detector gt --grasper gt``) through :func:`clutterkit.sim.batch.run_jobs` and prints,
per scenario, trials/s (wall time between the scenario's first and last result; the first
scenario of each worker count includes the workers' start-up: models, shape cache,
renderer), simulation steps per trial (a load-independent measure), the speed-up of 2
workers over 1, and the peak resident memory of this process and of the largest worker.
The trials are the same ones for both worker counts (seeded per trial), so the ratio
compares equal work. No pass/fail.

    python benchmarks/sim_trials.py                     # 4 trials per scenario, stand-ins
    python benchmarks/sim_trials.py --trials 8 --scenarios isolated piled --objects YCB_ROOT
"""

from __future__ import annotations

import argparse
import os
import resource
import time

from clutterkit.sim.batch import plan, run_jobs
from clutterkit.sim.trial import TrialConfig
from clutterkit.synth.grasp_world import SCENARIOS


def peak_rss_mb(who: int) -> float:
    """Peak resident set size of ``who`` (``resource.RUSAGE_SELF`` or ``RUSAGE_CHILDREN``:
    the largest waited-for child), MiB (Linux reports KiB)."""
    return resource.getrusage(who).ru_maxrss / 1024.0


def time_workers(scenarios: list[str], trials: int, seed: int, workers: int,
                 objects: str | None) -> dict[str, dict]:
    """Per scenario: ``{"trials", "seconds", "trials_per_s", "steps_per_trial", "successes"}``
    of one pass over every scenario's trials with ``workers`` processes."""
    jobs = plan(scenarios, trials, seed)
    out: dict[str, dict] = {}
    start = previous = time.perf_counter()
    for result in run_jobs(jobs, TrialConfig(), objects, workers):
        now = time.perf_counter()
        entry = out.setdefault(result["scenario"], {"trials": 0, "seconds": 0.0, "steps": 0,
                                                    "successes": 0})
        entry["trials"] += 1
        entry["seconds"] += now - previous
        entry["steps"] += result["sim_steps"]
        entry["successes"] += int(result["success"])
        previous = now
    for entry in out.values():
        entry["trials_per_s"] = entry["trials"] / entry["seconds"]
        entry["steps_per_trial"] = entry.pop("steps") / entry["trials"]
    out["all"] = {"trials": len(jobs), "seconds": previous - start,
                  "trials_per_s": len(jobs) / (previous - start)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=4, help="Trials per scenario.")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--objects", default=None, help="YCB object folder (default stand-ins).")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.trials < 1:
        parser.error("--trials must be at least 1")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    runs = {w: time_workers(args.scenarios, args.trials, args.seed, w, args.objects)
            for w in (1, 2)}
    print(f"sim grasp --detector gt --grasper gt, {args.trials} trials per scenario, seed "
          f"{args.seed}, objects {args.objects or 'stand-ins'}, {os.cpu_count()} CPUs, load "
          f"average {os.getloadavg()[0]:.2f}")
    print(f"{'scenario':10s} {'steps/trial':>11s} {'1 worker t/s':>13s} {'2 workers t/s':>14s} "
          f"{'speed-up':>9s} {'successes 1/2':>14s}")
    for s in [*args.scenarios, "all"]:
        one, two = runs[1][s], runs[2][s]
        steps = f"{one['steps_per_trial']:11.0f}" if "steps_per_trial" in one else " " * 11
        wins = f"{one['successes']}/{two['successes']}" if "successes" in one else ""
        print(f"{s:10s} {steps} {one['trials_per_s']:13.3f} {two['trials_per_s']:14.3f} "
              f"{two['trials_per_s'] / one['trials_per_s']:8.2f}x {wins:>14s}")
    print(f"peak RSS: this process (1 worker) {peak_rss_mb(resource.RUSAGE_SELF):.0f} MiB, "
          f"largest pool worker {peak_rss_mb(resource.RUSAGE_CHILDREN):.0f} MiB")


if __name__ == "__main__":
    main()
