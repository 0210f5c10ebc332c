"""YCB generator throughput per scene type, time shares, and our render stage vs bare pyrender.

For each scene type (single, isolated, packed, piled, cluttered) this makes ``--num`` images
at 640×480 (the issue's default) in one process and times the stages of the recipe:

- physics: composing the scene (pybullet drop / place / settle, camera, lights, background;
  the ``steps`` column is simulation steps per image, a load-independent measure),
- render: our render stage (lit colour + depth, segmentation pass, one depth-only pass per
  object on its crop, background composite),
- masks: the z-test over the per-object depths, masks, visible fractions, occluders, poses,
  depth to uint16 mm,
- write: the PNGs and RLE of :func:`clutterkit.dataset.write_sample`,

and, on the very same scenes in the same run, a bare pyrender colour+depth render of the same
meshes, camera and lights (``SceneRenderer.render_bare``). It prints images/s, the share of
each stage and the ratio render / bare (the issue's target is ≤ 3×). No pass/fail.

    python benchmarks/synth_ycb.py                      # 4 images per scene type
    python benchmarks/synth_ycb.py --num 8 --scenes piled cluttered --background plain

Measured on the 2-core development machine (shared, so absolute seconds drift; steps do not):

- before the shared simulation world (commit 833e270: a copy of ``drop_and_settle`` inside
  ycb.py, collision hulls rebuilt for every scene), ``--num 4 --scenes cluttered piled`` on
  the idle machine: cluttered 0.24 images/s (physics 3.39 s, 77 % of the time), piled 0.62.
- before vs after (``physics.World``, hulls prepared once per worker), cluttered, 4 images,
  the two codes run alternately in one session under load: 0.234 → 0.347 and 0.314 → 0.487
  images/s (×1.5), physics 3.58 → 2.14 and 2.60 → 1.60 s per image, 1965 → 1630 steps per
  image (the settling rule is the same; the scenes differ since the target is now placed by
  its footprint centre).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from clutterkit.dataset import write_sample
from clutterkit.rng import image_rng
from clutterkit.synth import ycb


def bench_scene(scenes: str, num: int, background: str, out: Path) -> dict:
    """Time ``num`` images of scene type ``scenes``; returns seconds per stage (lists)."""
    gen = ycb.build_generator(None, [f"scenes={scenes}", f"background={background}"])
    gen.setup()
    plan = gen.plan(num, seed=0)
    times = {"physics": [], "render": [], "masks": [], "write": [], "bare": [], "steps": []}
    # warm-up: meshes uploaded once per worker in real runs too
    warm = gen.compose(image_rng(0, 10_000), plan[0])
    gen.render(warm)
    gen._renderer.render_bare(gen.render_objects(warm), warm.cam_to_world, warm.lights)
    for index in range(num):
        steps = gen.times.physics_steps
        t0 = time.perf_counter()
        scene = gen.compose(image_rng(0, index), plan[index])
        t1 = time.perf_counter()
        times["steps"].append(gen.times.physics_steps - steps)
        result = gen.render(scene)
        t2 = time.perf_counter()
        sample = gen.to_sample(scene, result)
        t3 = time.perf_counter()
        write_sample(out / scenes, index, "train", sample)
        t4 = time.perf_counter()
        objects = gen.render_objects(scene) + list(scene.distractors)
        gen._renderer.render_bare(objects, scene.cam_to_world, scene.lights,
                                  ambient=scene.ambient)
        t5 = time.perf_counter()
        for key, seconds in zip(("physics", "render", "masks", "write", "bare"),
                                (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            times[key].append(seconds)
    gen._renderer.close()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=4, help="images per scene type")
    parser.add_argument("--scenes", nargs="+", default=list(ycb.SCENES), choices=ycb.SCENES)
    parser.add_argument("--background", default="textured", choices=("plain", "textured"))
    args = parser.parse_args()
    print(f"YCB generator at 640x480, background={args.background}, {args.num} images per scene "
          "type, one process (seconds are medians per image)")
    header = (f"{'scene':<10} {'objects':>7} {'img/s':>7} {'steps':>6} {'physics':>8} {'render':>8} "
              f"{'masks':>7} {'write':>7} {'bare':>7} {'render/bare':>11}  shares phys/rend/mask/write")
    print(header)
    with tempfile.TemporaryDirectory() as tmp:
        for scenes in args.scenes:
            t = bench_scene(scenes, args.num, args.background, Path(tmp))
            med = {k: statistics.median(v) for k, v in t.items()}
            total = sum(sum(t[k]) for k in ("physics", "render", "masks", "write"))
            per_image = total / args.num
            shares = [sum(t[k]) / total for k in ("physics", "render", "masks", "write")]
            ratio = statistics.median(r / b for r, b in zip(t["render"], t["bare"], strict=True))
            n_obj = ycb.YcbConfig(scenes=scenes).objects_in(scenes)
            print(f"{scenes:<10} {n_obj:>7} {1 / per_image:>7.2f} {med['steps']:>6.0f} "
                  f"{med['physics']:>8.3f} "
                  f"{med['render']:>8.3f} {med['masks']:>7.3f} {med['write']:>7.3f} "
                  f"{med['bare']:>7.3f} {ratio:>10.2f}x  "
                  + "/".join(f"{100 * s:.0f}%" for s in shares))


if __name__ == "__main__":
    main()
