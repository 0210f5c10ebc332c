"""YCB generator throughput per scene type, time shares, our render stage vs bare pyrender, and
this code beside an earlier commit's.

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
each stage, the ratio render / bare and the ratio of the whole image time to the bare render
(issue 30's target for cluttered scenes of real meshes: ≤ 3×), and the scene statistics the
physics shapes: mean amodal OoS and mean visible fraction of the objects in view. With
``--baseline REV`` (default ``f8c5c90``, before issue 30's physics work: compound collision
shapes, settling on net motion) the same measurement runs first on REV's code in a child
process (:mod:`baseline`) and both are printed side by side with the speed-up. No pass/fail.

    python benchmarks/synth_ycb.py                      # 4 images per scene type
    python benchmarks/synth_ycb.py --num 8 --scenes piled cluttered --objects YCB_ROOT
    python benchmarks/synth_ycb.py --baseline none --set physics.compound=false

Measured on the 2-core development machine (shared, so absolute seconds drift; steps do not):

- before the shared simulation world (commit 833e270: a copy of ``drop_and_settle`` inside
  ycb.py, collision hulls rebuilt for every scene), ``--num 4 --scenes cluttered piled`` on
  the idle machine: cluttered 0.24 images/s (physics 3.39 s, 77 % of the time), piled 0.62.
- before vs after (``physics.World``, hulls prepared once per worker), cluttered, 4 images,
  the two codes run alternately in one session under load: 0.234 → 0.347 and 0.314 → 0.487
  images/s (×1.5), physics 3.58 → 2.14 and 2.60 → 1.60 s per image, 1965 → 1630 steps per
  image (the settling rule is the same; the scenes differ since the target is now placed by
  its footprint centre).
- issue 30 (compound shapes, net-motion settling, waves of 5), ``--num 6 --objects
  ../shared/data/pybullet-object-models-ycb`` on the idle machine, old = f8c5c90: cluttered
  0.63 → 1.08 images/s, physics 0.887 → 0.339 s per image, image/bare 8.19× → 4.52× (the
  target, 3×, missed); packed physics 0.228 → 0.095 s; single and isolated unchanged.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from baseline import add_options, side_by_side

from clutterkit.dataset import write_sample
from clutterkit.masks import oos_from_regions
from clutterkit.rng import image_rng
from clutterkit.synth import ycb


def bench_scene(scenes: str, num: int, background: str, out: Path, objects: str | None = None,
                sets: list[str] | tuple[str, ...] = ()) -> dict:
    """Time ``num`` images of scene type ``scenes`` (real models from ``objects``, else the
    stand-ins; ``sets``: more generator overrides); returns seconds per stage (lists),
    simulation steps per image, and per image the amodal OoS and the mean visible fraction
    of the objects in view."""
    overrides = [f"scenes={scenes}", f"background={background}", *sets]
    if objects:
        overrides.append(f"objects.root={objects}")
    gen = ycb.build_generator(None, overrides)
    gen.setup()
    plan = gen.plan(num, seed=0)
    times = {"physics": [], "render": [], "masks": [], "write": [], "bare": [], "steps": [],
             "oos": [], "visible": []}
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
        seen = [i for i in sample.instances if i.visible.any()]
        times["oos"].append(oos_from_regions([i.amodal for i in seen]))
        times["visible"].append(float(np.mean([i.fields["visible_fraction"] for i in seen]))
                                if seen else 0.0)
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


def summarise(t: dict, num: int) -> dict:
    """Per-image figures of one :func:`bench_scene` result."""
    stages = ("physics", "render", "masks", "write")
    total = sum(sum(t[k]) for k in stages)
    return {"images_per_s": num / total,
            **{k: statistics.median(t[k]) for k in (*stages, "bare", "steps")},
            "render_bare": statistics.median(r / b for r, b in zip(t["render"], t["bare"],
                                                                   strict=True)),
            "image_bare": statistics.median(sum(t[k][i] for k in stages) / t["bare"][i]
                                            for i in range(num)),
            "shares": [sum(t[k]) / total for k in stages],
            "oos": float(np.mean(t["oos"])), "visible": float(np.mean(t["visible"]))}


def measure(args) -> dict[str, dict]:
    """:func:`summarise` per scene type of ``args.scenes``."""
    with tempfile.TemporaryDirectory() as tmp:
        return {scenes: summarise(bench_scene(scenes, args.num, args.background, Path(tmp),
                                              args.objects, args.set), args.num)
                for scenes in args.scenes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=4, help="images per scene type")
    parser.add_argument("--scenes", nargs="+", default=list(ycb.SCENES), choices=ycb.SCENES)
    parser.add_argument("--background", default="textured", choices=("plain", "textured"))
    parser.add_argument("--objects", default=None, help="YCB object folder (objects.root; "
                        "default: the built-in stand-ins)")
    parser.add_argument("--set", action="append", default=[], help="generator override "
                        "key=value, both sides (repeatable)")
    add_options(parser)
    args = parser.parse_args()
    figures = side_by_side(args, __file__, lambda: measure(args))
    if figures is None:  # the baseline child: its figures are written
        return
    old, new = figures
    print(f"YCB generator at 640x480, background={args.background}, {args.num} images per scene "
          f"type, objects {args.objects or 'stand-ins'}, one process (seconds are medians per "
          "image; image/bare = the whole image time over the bare pyrender render; OoS = amodal "
          f"overlap-of-sum, vis = mean visible fraction); old = {args.baseline}, new = this "
          "checkout")
    print(f"{'scene':<10} {'code':>4} {'img/s':>6} {'steps':>6} {'physics':>8} {'render':>7} "
          f"{'masks':>6} {'write':>6} {'bare':>6} {'rend/bare':>9} {'img/bare':>8} "
          f"{'OoS':>5} {'vis':>5}  shares phys/rend/mask/write")
    for scenes in args.scenes:
        for code, m in (("old", old.get(scenes)), ("new", new[scenes])):
            if m is None:
                continue
            print(f"{scenes:<10} {code:>4} {m['images_per_s']:>6.2f} {m['steps']:>6.0f} "
                  f"{m['physics']:>8.3f} {m['render']:>7.3f} {m['masks']:>6.3f} "
                  f"{m['write']:>6.3f} {m['bare']:>6.3f} {m['render_bare']:>8.2f}x "
                  f"{m['image_bare']:>7.2f}x {m['oos']:>5.3f} {m['visible']:>5.2f}  "
                  + "/".join(f"{100 * s:.0f}%" for s in m["shares"]))
        if scenes in old:
            print(f"{scenes:<10} {'new/old':>11} images/s "
                  f"{new[scenes]['images_per_s'] / old[scenes]['images_per_s']:.2f}x, physics "
                  f"seconds {new[scenes]['physics'] / old[scenes]['physics']:.2f}x")


if __name__ == "__main__":
    main()
