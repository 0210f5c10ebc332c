"""Grasp labels from simulation: scenes of the §4.4 scenarios, every visible object's
antipodal candidates tested in pybullet (close, lift, shake), the successful ones written
as grasp rectangles.

``clutterkit sim labels --scenario piled --num N --out D`` writes (``D`` claimed through
:mod:`clutterkit.outdir`, kind ``sim-labels``):

- ``scenes/000000.npz``: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres along the
  optical axis (0: no hit), ``ids`` (H, W) int32 (0 background, k + 1 object k), ``K``
  (3, 3) and ``cam_to_world`` (4, 4) float64 (OpenCV camera frame);
- ``grasps.json``: one entry per labelled object: ``{"image_id": i, "annotation_id":
  1000·i + k + 1, "object": name, "category_id": Table 4.1 id, "bbox": [x, y, w, h]
  (visible mask, px), "visible_pixels": n, "rects": [[cx, cy, w, h, theta_deg], ...]
  (successful grasps, best candidate first, :mod:`clutterkit.sim.rects`' convention)}``;
  objects with no successful grasp have ``"rects": []``;
- ``labels.json``: the scenario, seed, counts and label settings.

Scene ``i`` uses ``default_rng([seed, 1000 + SCENARIOS.index(scenario), i])``; targets
cycle over :data:`~clutterkit.sim.world.TARGETS`. GR-ConvNet's maps come on demand from
:func:`clutterkit.sim.rects.grasp_maps`.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clutterkit.sim.batch import init_worker, worker_world
from clutterkit.sim.labels import object_grasps
from clutterkit.sim.rects import grasp_rect, rect_record
from clutterkit.sim.trial import TrialConfig, detect, mask_points
from clutterkit.sim.world import SCENARIOS, TARGETS, GraspWorld
from clutterkit.synth.ycb_objects import BY_NAME

KIND = "sim-labels"
OWNED = ("scenes", "grasps.json", "labels.json")


@dataclass(frozen=True)
class SceneJob:
    """One labelled scene: ``scenario``, ``index``, ``seed``."""

    scenario: str
    index: int
    seed: int


def label_scene(world: GraspWorld, config: TrialConfig, job: SceneJob) -> tuple[dict, list[dict]]:
    """Build ``job``'s scene in the empty ``world`` and label it: (arrays for the npz, the
    ``grasps.json`` entries). Up to ``config.labels.tests`` candidates are tested per
    object."""
    rng = np.random.default_rng([job.seed, 1000 + SCENARIOS.index(job.scenario), job.index])
    targets = TARGETS[job.scenario]
    world.build(job.scenario, targets[job.index % len(targets)], rng)
    seen = detect(world, config)
    result = world.render()
    arrays = {"rgb": result.color, "depth": result.depth, "ids": result.instance_ids,
              "K": world.K, "cam_to_world": world.cam_to_world}
    entries = []
    for k, name in enumerate(world.names):
        if seen.pixels[k] == 0:
            continue
        handle = world.handles[k]
        pts = mask_points(world, seen, k, config.labels.samples, rng)
        _, labels = object_grasps(world.client, handle, world.body(name),
                                  world.physics.pose(handle), pts, world.com(k),
                                  world.physics.shapes, config.gripper, config.labels)
        v, u = np.nonzero(seen.visible[k])
        entries.append({
            "image_id": job.index, "annotation_id": 1000 * job.index + k + 1, "object": name,
            "category_id": BY_NAME[name].id,
            "bbox": [int(u.min()), int(v.min()), int(u.max() - u.min() + 1),
                     int(v.max() - v.min() + 1)],
            "visible_pixels": int(seen.pixels[k]),
            "rects": [rect_record(grasp_rect(g, world.K, world.cam_to_world,
                                             config.gripper.finger_width)) for g in labels]})
    return arrays, entries


def _run(job: SceneJob) -> tuple[bytes, list[dict]]:
    world, cfg = worker_world()
    try:
        arrays, entries = label_scene(world, cfg, job)
    finally:
        world.close()
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue(), entries


def write_labels(out: Path, scenario: str, num: int, seed: int, objects_root: str | None,
                 workers: int, config: TrialConfig | None = None) -> dict:
    """Label ``num`` scenes of ``scenario`` into the claimed folder ``out`` (module doc);
    returns the ``labels.json`` summary."""
    import multiprocessing

    from clutterkit.outdir import atomic_write_bytes, atomic_write_json
    cfg = config or TrialConfig()
    jobs = [SceneJob(scenario, i, seed) for i in range(num)]
    entries: list[dict] = []

    def keep(job: SceneJob, payload: bytes, found: list[dict]) -> None:
        atomic_write_bytes(out / "scenes" / f"{job.index:06d}.npz", payload)
        entries.extend(found)

    if workers <= 1 or num <= 1:
        init_worker(cfg, objects_root)
        for job in jobs:
            keep(job, *_run(job))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, num), initializer=init_worker,
                      initargs=(cfg, objects_root)) as pool:
            for job, (payload, found) in zip(jobs, pool.imap(_run, jobs), strict=True):
                keep(job, payload, found)
    atomic_write_json(out / "grasps.json", entries)
    summary = {"scenario": scenario, "num_scenes": num, "seed": seed,
               "objects": objects_root or "stand-ins", "labelled_objects": len(entries),
               "objects_with_grasps": sum(1 for e in entries if e["rects"]),
               "rects": sum(len(e["rects"]) for e in entries),
               "tests_per_object": cfg.labels.tests, "image_size": [cfg.world.camera.width,
                                                                    cfg.world.camera.height]}
    atomic_write_json(out / "labels.json", summary)
    return summary


def read_labels(root: Path) -> tuple[list[Path], list[dict]]:
    """The scene files (sorted) and ``grasps.json`` entries of a labels folder."""
    root = Path(root)
    scenes = sorted((root / "scenes").glob("*.npz"))
    entries = json.loads((root / "grasps.json").read_text())
    return scenes, entries
