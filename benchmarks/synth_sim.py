"""``synth sim`` throughput with and without grasp labels, and its peak memory at two --num.

Each row runs the sim-frames generator through the runner in a fresh process (one worker,
seed 0, the four scenarios in equal shares) and prints images/s, CPU seconds per image
(``time.process_time`` of that process: waiting for a busy CPU does not count) and peak RSS
(VmHWM). The grasp labels' cost is the ratio of the two CPU columns; streaming shows as equal
peak RSS at ``--num N`` and ``2N``. No pass/fail.

    python benchmarks/synth_sim.py                    # 4 and 8 images, stand-in meshes
    python benchmarks/synth_sim.py --num 8 --objects ../shared/data/pybullet-object-models-ycb

Measured on the 2-core development machine with the real meshes while three trainings ran
(so wall figures are slow): 240 frames without grasps in 604 s (0.40 images/s); 60 and 120
frames with grasps (6 tests per object) in 602 s and 1095 s (0.10 and 0.11 images/s).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

PROBE = """
import json, sys, time
from pathlib import Path
from clutterkit.synth.sim_frames import build_generator
from clutterkit.synth.runner import RunOptions, run
num, grasps, objects, out = int(sys.argv[1]), sys.argv[2], sys.argv[3], Path(sys.argv[4])
sets = [f"grasps.enabled={grasps}"] + ([f"objects_root={objects}"] if objects else [])
wall, cpu = time.perf_counter(), time.process_time()
run(build_generator(None, sets), RunOptions(out=out, num=num, seed=0, workers=1, progress=False))
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0]
print(json.dumps({"wall": time.perf_counter() - wall, "cpu": time.process_time() - cpu,
                  "rss_mib": int(hwm.split()[1]) / 1024}))
"""


def measure(num: int, grasps: bool, objects: str, out: Path) -> dict:
    """One generation run in a fresh process: wall and CPU seconds, peak RSS MiB."""
    result = subprocess.run([sys.executable, "-c", PROBE, str(num), str(grasps).lower(),
                             objects, str(out)], capture_output=True, text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num", type=int, default=4, help="images of the small run (the large one: 2x)")
    parser.add_argument("--objects", default="", help="real YCB models folder (default: stand-ins)")
    args = parser.parse_args()
    print(f"synth sim, 1 worker, objects: {args.objects or 'stand-ins'}")
    print(f"{'grasps':>7} {'--num':>6} {'images/s':>9} {'cpu s/img':>10} {'peak RSS MiB':>13}")
    cpu = {}
    with tempfile.TemporaryDirectory() as tmp:
        for grasps in (False, True):
            for num in (args.num, 2 * args.num):
                r = measure(num, grasps, args.objects, Path(tmp) / f"{grasps}_{num}")
                cpu[grasps] = r["cpu"] / num
                print(f"{'on' if grasps else 'off':>7} {num:>6} {num / r['wall']:>9.3f} "
                      f"{r['cpu'] / num:>10.2f} {r['rss_mib']:>13.0f}")
    print(f"grasp labels cost {cpu[True] / cpu[False]:.1f}x the CPU time of the frames alone "
          f"(at --num {2 * args.num})")


if __name__ == "__main__":
    main()
