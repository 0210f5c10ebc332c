"""``sim grasp`` throughput: trials/s per scenario, this code beside an earlier commit's.

It runs ``--trials`` trials of every scenario with the oracle detector and grasper
(``--detector gt --grasper gt``) through :func:`clutterkit.sim.batch.run_jobs` with
``--workers`` processes (1: in this process), here and, in a child process, on the code of
git revision ``--baseline`` (:mod:`baseline`; default ``f8c5c90``, the code before issue 30
made multi-piece collision one compound shape, settling a test of net motion and the
gripper's free-air travel short). Per scenario it prints simulation steps per trial (a
load-independent measure), trials/s (wall time from the previous scenario's last result to
this one's last; one warm-up trial per worker first, not counted, takes the start-up: models,
shape cache, renderer), the ratio new / old, successes, and the
scene statistics the physics changes: mean target visibility after the scene was built (the
trial's ``visibility``) and how many trials start with the target hidden (visibility < 10 %).
The trials are the same ones on both sides (seeded per trial), so the ratio compares equal
work; the settled poses differ, so the scenes do too. Peak resident memory is printed per
side. No pass/fail.

    python benchmarks/sim_trials.py                     # 4 trials per scenario, stand-ins
    python benchmarks/sim_trials.py --trials 8 --scenarios isolated piled --objects YCB_ROOT
    python benchmarks/sim_trials.py --baseline none     # this code only

Measured on the idle 2-core machine, ``--trials 8 --objects
../shared/data/pybullet-object-models-ycb``, 1 worker, old = f8c5c90: trials/s isolated
0.963 → 1.677 (1.74×), packed 0.273 → 0.593 (2.17×), piled 0.309 → 0.808 (2.61×), cluttered
0.071 → 0.288 (4.04×), all 3.14×; steps per trial 2233/7669/5575/10722 → 1703/4456/2811/3905.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

from baseline import add_options, side_by_side

from clutterkit.sim.batch import TrialJob, plan, run_jobs
from clutterkit.sim.trial import TrialConfig
from clutterkit.synth.grasp_world import SCENARIOS


def peak_rss_mb(who: int) -> float:
    """Peak resident set size of ``who`` (``resource.RUSAGE_SELF`` or ``RUSAGE_CHILDREN``:
    the largest waited-for child), MiB (Linux reports KiB)."""
    return resource.getrusage(who).ru_maxrss / 1024.0


def time_trials(scenarios: list[str], trials: int, seed: int, workers: int,
                objects: str | None) -> dict[str, dict]:
    """Per scenario: ``{"trials", "seconds", "trials_per_s", "steps_per_trial", "successes",
    "visibility", "hidden"}`` of one pass over every scenario's trials with ``workers``
    processes; ``"all"``: totals and the peak RSS (MiB) of this process and its workers."""
    jobs = plan(scenarios, trials, seed)
    warm_up = [TrialJob(scenarios[0], trials + k, seed) for k in range(workers)]
    out: dict[str, dict] = {}
    start = previous = None
    for k, result in enumerate(run_jobs(warm_up + jobs, TrialConfig(), objects, workers)):
        now = time.perf_counter()
        if k < len(warm_up):  # the workers' start-up and first meshes: not counted
            start = previous = now
            continue
        entry = out.setdefault(result["scenario"], {"trials": 0, "seconds": 0.0, "steps": 0,
                                                    "successes": 0, "visible": 0.0,
                                                    "hidden": 0})
        entry["trials"] += 1
        entry["seconds"] += now - previous
        entry["steps"] += result["sim_steps"]
        entry["successes"] += int(result["success"])
        entry["visible"] += result["visibility"]
        entry["hidden"] += int(result["visibility"] < 0.1)
        previous = now
    for entry in out.values():
        entry["trials_per_s"] = entry["trials"] / entry["seconds"]
        entry["steps_per_trial"] = entry.pop("steps") / entry["trials"]
        entry["visibility"] = entry.pop("visible") / entry["trials"]
    out["all"] = {"trials": len(jobs), "seconds": previous - start,
                  "trials_per_s": len(jobs) / (previous - start),
                  "rss_mb": max(peak_rss_mb(resource.RUSAGE_SELF),
                                peak_rss_mb(resource.RUSAGE_CHILDREN))}
    return out


def _cell(entry: dict | None, key: str, spec: str) -> str:
    return format(entry[key], spec) if entry and key in entry else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=4, help="Trials per scenario.")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--objects", default=None, help="YCB object folder (default stand-ins).")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="Worker processes per side.")
    add_options(parser)
    args = parser.parse_args()
    if args.trials < 1 or args.workers < 1:
        parser.error("--trials and --workers must be at least 1")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    figures = side_by_side(args, __file__, lambda: time_trials(
        args.scenarios, args.trials, args.seed, args.workers, args.objects))
    if figures is None:  # the baseline child: its figures are written
        return
    old, new = figures
    print(f"sim grasp --detector gt --grasper gt, {args.trials} trials per scenario, seed "
          f"{args.seed}, objects {args.objects or 'stand-ins'}, {args.workers} worker(s), "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; old = "
          f"{args.baseline}, new = this checkout")
    print(f"{'scenario':10s} {'steps old':>9s} {'steps new':>9s} {'t/s old':>8s} {'t/s new':>8s} "
          f"{'new/old':>8s} {'wins old/new':>12s} {'visible old/new':>15s} "
          f"{'hidden old/new':>14s}")
    for s in [*args.scenarios, "all"]:
        o, n = old.get(s), new[s]
        ratio = f"{n['trials_per_s'] / o['trials_per_s']:7.2f}x" if o else "-"
        wins = f"{_cell(o, 'successes', 'd')}/{_cell(n, 'successes', 'd')}" \
            if "successes" in n else ""
        vis = f"{_cell(o, 'visibility', '.2f')}/{_cell(n, 'visibility', '.2f')}" \
            if "visibility" in n else ""
        hidden = f"{_cell(o, 'hidden', 'd')}/{_cell(n, 'hidden', 'd')}" if "hidden" in n else ""
        print(f"{s:10s} {_cell(o, 'steps_per_trial', '9.0f'):>9s} "
              f"{_cell(n, 'steps_per_trial', '9.0f'):>9s} {_cell(o, 'trials_per_s', '8.3f'):>8s} "
              f"{n['trials_per_s']:8.3f} {ratio:>8s} {wins:>12s} {vis:>15s} {hidden:>14s}")
    print(f"peak RSS: old {_cell(old.get('all'), 'rss_mb', '.0f')} MiB, new "
          f"{new['all']['rss_mb']:.0f} MiB")


if __name__ == "__main__":
    main()
