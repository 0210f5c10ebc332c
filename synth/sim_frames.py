"""The grasping world's own camera frames as a clutterkit dataset: ``clutterkit synth sim``.

The sim's detector and grasper should learn from what the sim's camera sees: its table,
trays, light and camera (:class:`~clutterkit.synth.grasp_world.GraspWorld`), not the YCB
generator's randomised scenes (a Mask R-CNN trained on those found nothing in the sim's
frames). This generator builds the §4.4 scenarios exactly as a trial does
(:meth:`GraspWorld.build`), renders the overhead camera and writes the standard dataset
(COCO instances + panoptic + manifest + card, through :mod:`clutterkit.synth.runner`: workers,
shards, ``--resume``, Ray) with the YCB generator's annotation fields
(:func:`clutterkit.synth.ycb.scene_sample`) and, with ``grasps.enabled`` (on by default),
every visible object's simulated grasp rectangles (:func:`clutterkit.synth.ycb.add_scene_grasps`:
close, lift, shake in pybullet). So one folder trains both ``clutterkit train maskrcnn`` (the
``sim grasp --detector``) and ``clutterkit train grconvnet`` (the ``--grasper``).

Per image (``default_rng([seed, i])``, the runner's): the plan gives the scenario (exact
shares of ``scenarios``, a permutation of the plan stream) and the target (each scenario's
:data:`~clutterkit.synth.grasp_world.TARGETS` in turn); the world draws which other objects and their
placements; the grasp tests draw their sample points from a stream seeded by the image rng's
next draw. Trials (``sim grasp``) seed from ``default_rng([seed, scenario, i])``, so a trial
never replays a training scene.

Coordinates as :mod:`clutterkit.synth.ycb`: world = table frame (z up, metres), camera =
OpenCV frame looking straight down (:class:`~clutterkit.synth.grasp_world.WorldConfig`: 320×240,
f 307.5 px by default); depth uint16 mm along the optical axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from clutterkit.config import load_config
from clutterkit.dataset import Sample
from clutterkit.errors import UserError
from clutterkit.rng import assign_exact
from clutterkit.synth.grasp_world import SCENARIOS, TARGETS, GraspWorld, WorldConfig, make_renderer
from clutterkit.synth.physics import ShapeCache
from clutterkit.synth.ycb import add_scene_grasps, scene_sample
from clutterkit.synth.ycb_config import GraspsConfig
from clutterkit.synth.ycb_meshes import describe_models, load_models
from clutterkit.synth.ycb_objects import OBJECT_NAMES, categories

__all__ = ["SimScenesConfig", "SimScenesGenerator", "build_generator"]


@dataclass
class SimGraspsConfig(GraspsConfig):
    """:class:`~clutterkit.synth.ycb_config.GraspsConfig`, on by default here."""

    enabled: bool = True
    """Run the grasp tests (seconds per image) and write ``grasps`` in every annotation."""


@dataclass
class SimScenesConfig:
    """``clutterkit synth sim``: frames of the grasping world's §4.4 scenarios."""

    scenarios: list[str] = field(default_factory=lambda: list(SCENARIOS))
    """Scenarios to build, in equal shares over the images (isolated, packed, piled, cluttered)."""
    objects_root: str | None = None
    """Folder of real YCB object models (as ``sim grasp --objects``); null: the stand-ins."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """Table, trays and camera: keep them as ``sim grasp``'s (the defaults) for its detector."""
    grasps: SimGraspsConfig = field(default_factory=SimGraspsConfig)
    """Grasp labels from simulated trials (on by default; seconds per image)."""
    splits: tuple[float, float, float] = (8.0, 1.0, 1.0)
    """train:val:test ratios."""

    def check(self) -> None:
        if not self.scenarios:
            raise UserError("scenarios: empty; name at least one of " + ", ".join(SCENARIOS))
        unknown = [s for s in self.scenarios if s not in SCENARIOS]
        if unknown:
            raise UserError(f"scenarios: unknown {unknown}; valid: {', '.join(SCENARIOS)}")
        if len(set(self.scenarios)) != len(self.scenarios):
            raise UserError("scenarios: a scenario is listed twice")


class SimScenesGenerator:
    """The runner's generator for frames of the grasping world (module doc)."""

    name = "sim"

    def __init__(self, config: SimScenesConfig):
        self.config = config
        self._models = None
        self._shapes = None
        self._renderer = None

    # -- runner protocol ------------------------------------------------------------------
    def categories(self) -> list[dict]:
        """The 16 Table 4.1 objects (1–16) and background (17, stuff), as ``synth ycb``."""
        return categories()

    def manifest_fields(self) -> dict:
        """``objects``: what each of the 16 objects used (real mesh or stand-in)."""
        return {"objects": describe_models(list(OBJECT_NAMES), self.config.objects_root)}

    def plan(self, num: int, seed: int) -> list[dict]:
        """Per image: ``scenario`` (exact equal shares) and ``target`` (the scenario's targets
        in turn)."""
        scenarios = self.config.scenarios
        which = assign_exact(num, [1.0] * len(scenarios), seed, "sim-scenario")
        seen = dict.fromkeys(scenarios, 0)
        plan = []
        for k in which:
            scenario = scenarios[int(k)]
            targets = TARGETS[scenario]
            plan.append({"scenario": scenario, "target": targets[seen[scenario] % len(targets)]})
            seen[scenario] += 1
        return plan

    def setup(self) -> None:
        """Per worker: object models, collision-shape cache and the offscreen renderer."""
        self._models = load_models(list(OBJECT_NAMES), self.config.objects_root)
        self._shapes = ShapeCache()
        self._renderer = make_renderer(self.config.world)

    # -- one image ------------------------------------------------------------------------
    def generate(self, index: int, rng: np.random.Generator, plan: dict) -> Sample:
        """Image ``index``: build the plan's scenario around its target, render the camera,
        annotate every object in view and (``grasps.enabled``) test its grasps."""
        if self._renderer is None:
            self.setup()
        world = GraspWorld(self.config.world, self._models, self._shapes, self._renderer)
        try:
            world.build(plan["scenario"], plan["target"], rng)
            result = world.render()
            poses = [world.physics.pose(h) for h in world.handles]
            sample = scene_sample(result, world.names, poses, world.cam_to_world, world.K,
                                  {"scenario": plan["scenario"], "background": "sim-table"})
            if self.config.grasps.enabled:  # after every other draw
                add_scene_grasps(sample, [world.body(n) for n in world.names], poses,
                                 result.depth, world.K, world.cam_to_world, self._shapes,
                                 self.config.grasps, np.random.default_rng(rng.integers(2**63)))
        finally:
            world.close()
        return sample


def build_generator(config_file: str | Path | None = None, sets: Sequence[str] = (),
                    **options) -> SimScenesGenerator:
    """The sim-frames generator from defaults ← ``config_file`` ← ``--set`` strings."""
    if options:
        raise UserError(f"synth sim: unknown option(s) {sorted(options)}; use --set key=value")
    config = load_config(SimScenesConfig, config_file, list(sets))
    config.check()
    describe_models(list(OBJECT_NAMES), config.objects_root)  # one-line error when incomplete
    return SimScenesGenerator(config)
