"""YCB objects over plain or VisTex-style backgrounds, in physics-settled scenes (seed 001).

Seed ``001_3a30fc69cbf3b219.txt`` (Mak, "Target Driven Object Grasping in Highly Cluttered
Scenarios"): 16 YCB objects (Table 4.1), a training set of 100 single-object images per
object with a plain (standard) or texture (domain-randomised, 252 VisTex textures)
background (§3.1.2), and four test scenarios (§4.4): *isolated* (target + 3 others at fixed,
spread-out spots), *packed* (target + 4 others pushed into a pack), *piled* (target placed
first inside a temporary box, 5 objects dropped on top, box removed once they rest —
Appendix A, Fig. A.1) and *cluttered* (the same with 15 objects). A fixed overhead RGB-D
camera looks down on the table.

The recipe, per image (:meth:`YcbGenerator.generate`)::

    background seed  ← first draw of the image rng (so plain/textured share everything else)
    objects          ← the plan's target + others drawn without replacement
    simulate         ← synth/physics.py's World: place the target / spots, drop the others,
                       gather (packed), settle until every body rests, remove the box, settle
    camera, lights   ← overhead camera with jitter; 1–3 random lights
    background       ← plain colour or a texture from the bank (its own rng stream)
    render           ← synth/render.py: colour over the background, visible and amodal
                       masks, depth (distractors are scenery: they occlude, unannotated)
    post-process     ← visible_fraction, occluded_by, depth_rank, 6-D pose, depth in mm
                       (table plane filled in)
    grasps           ← with ``grasps.enabled``: each visible object's antipodal top-down
                       candidates (sample points among its visible pixels, from a stream
                       seeded by the image rng's next draw) tested in pybullet (close, lift,
                       shake; :func:`clutterkit.synth.grasp_labels.scene_grasps`), the successful
                       ones written in its annotation as ``grasps``: ``[[cx, cy, w, h,
                       theta_deg], ...]`` in pixels of the image (:mod:`clutterkit.grasp.rects`'
                       convention), best first, centres inside the image

Objects: :mod:`clutterkit.synth.ycb_objects` (Table 4.1, the built-in stand-ins) and, with
``objects.root``, the real meshes (:mod:`clutterkit.synth.ycb_meshes`: the PyBullet layout
``Ycb<Name>/model.urdf`` or the official ``<id>_<name>/google_16k/textured.obj``); what each
object used is in the manifest (``objects``) and the card. Configuration:
:mod:`clutterkit.synth.ycb_config`.

Coordinates: world = table frame (z up, metres, table top z = 0, origin under the camera);
camera frame = OpenCV (x right, y down, z forward), intrinsics with OpenCV pixel centres
(:class:`clutterkit.camera.PinholeCamera`). ``pose`` of an instance is the 4×4
object-to-camera transform in metres (the mesh's own frame; for stand-ins the bounding-box
centre). Depth is uint16 millimetres along the optical axis, 0 = no reading.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from clutterkit.camera import back_project
from clutterkit.config import load_config
from clutterkit.dataset import Instance, Sample
from clutterkit.errors import UserError
from clutterkit.grasp.rects import grasp_rect, rect_record
from clutterkit.masks import occlusion_level, oos_all
from clutterkit.rng import assign_exact
from clutterkit.synth.grasp_labels import scene_grasps
from clutterkit.synth.physics import RigidBody, SettleOptions, ShapeCache, World, make_box_container
from clutterkit.synth.render import Light, RenderObject, SceneRenderer, colored_mesh
from clutterkit.synth.textures import build_texture_bank
from clutterkit.synth.ycb_config import (
    CameraConfig,
    GraspsConfig,
    LightsConfig,
    ObjectsConfig,
    PhysicsConfig,
    SceneConfig,
    TexturesConfig,
    YcbConfig,
)
from clutterkit.synth.ycb_meshes import describe_models, load_models, load_ycb_model
from clutterkit.synth.ycb_objects import (
    BACKGROUND_ID,
    BY_NAME,
    OBJECT_NAMES,
    OBJECTS,
    SCENES,
    ObjectModel,
    ObjectSpec,
    categories,
    stand_in,
)

__all__ = ["YcbGenerator", "YcbConfig", "CameraConfig", "LightsConfig", "ObjectsConfig",
           "PhysicsConfig", "SceneConfig", "TexturesConfig", "ObjectModel", "ObjectSpec",
           "OBJECTS", "OBJECT_NAMES", "BY_NAME", "BACKGROUND_ID", "SCENES", "categories",
           "stand_in", "load_models", "load_ycb_model", "describe_models", "build_generator",
           "scene_sample", "add_scene_grasps"]

TABLE_SIZE = 1.6  # side of the simulated table top, metres (far wider than the view)


def _translation(offset: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = offset
    return m


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


def make_renderer(width: int, height: int, K: np.ndarray) -> SceneRenderer:
    """The shared offscreen renderer (:class:`clutterkit.synth.render.SceneRenderer`) of
    ``width``×``height`` pixels and intrinsics ``K`` (3×3, pixels)."""
    return SceneRenderer(width, height, K)


# ----------------------------------------------------------------------------- generator


@dataclass
class StageTimes:
    """Seconds spent per stage in this process, and simulation steps (read by the benchmark)."""

    physics: float = 0.0
    render: float = 0.0
    masks: float = 0.0
    grasps: float = 0.0
    images: int = 0
    physics_steps: int = 0


@dataclass
class YcbScene:
    """One composed image before rendering: object ``names`` and their settled 4×4
    mesh-to-world ``poses`` (metres), unannotated ``distractors`` (scenery RenderObjects),
    ``cam_to_world`` (OpenCV frame), ``lights``, ``ambient`` level and the ``background``
    image (H, W, 3) uint8."""

    names: list[str]
    poses: list[np.ndarray]
    distractors: list
    cam_to_world: np.ndarray
    lights: list
    ambient: float
    background: np.ndarray


class YcbGenerator:
    """The runner's generator for YCB scenes (see the module doc for the recipe)."""

    name = "ycb"

    def __init__(self, config: YcbConfig):
        self.config = config
        self.times = StageTimes()
        self._models: dict[str, ObjectModel] | None = None
        self._renderer: SceneRenderer | None = None
        self._bank = None
        self._shapes = ShapeCache()  # collision hulls per object, computed once per worker

    # -- runner protocol ------------------------------------------------------------------
    def categories(self) -> list[dict]:
        """The 16 Table 4.1 objects (1–16) and background (17, stuff)."""
        return categories()

    def manifest_fields(self) -> dict:
        """Extra ``dataset.json`` fields: ``objects``, per object of ``objects.names`` what
        was used (layout, visual mesh, texture, collision, mass; see
        :func:`clutterkit.synth.ycb_meshes.describe_models`)."""
        return {"objects": describe_models(self.config.objects.names, self.config.objects.root)}

    def plan(self, num: int, seed: int) -> list[dict]:
        """Per image: the target object, balanced exactly over ``objects.names``."""
        names = self.config.objects.names
        if self.config.scenes == "single" and self.config.per_object is not None:
            want = self.config.per_object * len(names)
            if num != want:
                raise UserError(f"per_object {self.config.per_object}: needs --num {want} "
                                f"({len(names)} objects × {self.config.per_object}), got {num}")
        targets = assign_exact(num, [1.0] * len(names), seed, "ycb-target")
        return [{"target": names[int(k)]} for k in targets]

    def setup(self) -> None:
        """Per worker: load meshes, texture bank and the offscreen renderer."""
        cfg = self.config
        self._models = load_models(cfg.objects.names, cfg.objects.root)
        self._bank = build_texture_bank(cfg.textures.root, cfg.textures.count)
        self._renderer = make_renderer(cfg.camera.width, cfg.camera.height, cfg.camera.intrinsics())

    @property
    def models(self) -> dict[str, ObjectModel]:
        if self._models is None:
            self.setup()
        return self._models

    # -- one image ------------------------------------------------------------------------
    def generate(self, index: int, rng: np.random.Generator, plan: dict) -> Sample:
        """Image ``index``: compose (simulate), render, build the instances and depth."""
        if self._renderer is None:
            self.setup()
        t0 = time.perf_counter()
        scene = self.compose(rng, plan)
        t1 = time.perf_counter()
        result = self.render(scene)
        t2 = time.perf_counter()
        sample = self.to_sample(scene, result)
        t3 = time.perf_counter()
        if self.config.grasps.enabled:  # after every other draw: the scene is unchanged
            self.add_grasps(scene, result, sample, np.random.default_rng(rng.integers(2**63)))
        self.times.physics += t1 - t0
        self.times.render += t2 - t1
        self.times.masks += t3 - t2
        self.times.grasps += time.perf_counter() - t3
        self.times.images += 1
        return sample

    def add_grasps(self, scene: YcbScene, result, sample: Sample,
                   rng: np.random.Generator) -> None:
        """Test grasps on the objects of a rendered scene and write each visible instance's
        successful ones as ``fields["grasps"]`` (module doc, step *grasps*; see
        :func:`add_scene_grasps`); ``rng`` draws the sample points. Distractors
        (``scene.distractors``, none by default) are not in the grasp world: they are no
        obstacles to the jaws."""
        add_scene_grasps(sample, self._bodies(scene.names), scene.poses, result.depth,
                         self._renderer.K, scene.cam_to_world, self._shapes, self.config.grasps,
                         rng)

    def compose(self, rng: np.random.Generator, plan: dict) -> YcbScene:
        """Everything random about one image, in a fixed order of draws from ``rng``:
        background seed, objects, physics, camera, lights; then the background image from
        its own stream (so ``background: plain`` and ``textured`` share the rest)."""
        if self._renderer is None:
            self.setup()
        background_seed = int(rng.integers(2**63 - 1))  # first draw: same scene either way
        names = self._pick_objects(plan["target"], rng)
        poses, distractors = self._simulate(names, rng)
        cam_to_world = self._camera_pose(rng)
        lights, ambient = self._lights(rng)
        background = self._background(np.random.default_rng(background_seed))
        return YcbScene(names, poses, distractors, cam_to_world, lights, ambient, background)

    def render_objects(self, scene: YcbScene) -> list[RenderObject]:
        """The scene's objects as :class:`clutterkit.synth.render.RenderObject` (cached meshes)."""
        return [RenderObject(self.models[n].mesh, p, cache_key=("ycb", n))
                for n, p in zip(scene.names, scene.poses, strict=True)]

    def render(self, scene: YcbScene):
        """Render a composed scene: :class:`clutterkit.synth.render.RenderResult` whose
        objects are ``scene.names`` in order; distractors are scenery (they occlude, get no
        id and no amodal mask)."""
        return self._renderer.render(self.render_objects(scene), scene.cam_to_world,
                                     scene.lights, background=scene.background,
                                     scenery=list(scene.distractors), ambient=scene.ambient)

    def _pick_objects(self, target: str, rng: np.random.Generator) -> list[str]:
        n = self.config.objects_in(self.config.scenes)
        others = [o for o in self.config.objects.names if o != target]
        chosen = rng.choice(len(others), size=min(n - 1, len(others)), replace=False) if n > 1 else []
        return [target] + [others[int(k)] for k in chosen]

    def _bodies(self, names: Sequence[str]) -> list[RigidBody]:
        ph = self.config.physics
        bodies = []
        for name in names:
            model = self.models[name]
            bodies.append(RigidBody(
                model.mesh, collision_parts=model.collision_parts, mass=model.mass_kg,
                friction=ph.friction if model.friction is None else model.friction,
                rolling_friction=ph.rolling_friction, shape_key=("ycb", name)))
        return bodies

    def _simulate(self, names: list[str], rng: np.random.Generator):
        """Settled mesh-to-world poses of ``names`` and the distractor render objects.

        single: the object dropped at a random pose over the middle of the table; isolated:
        upright at the four fixed spots; packed: the target in the middle and the others on
        a ring, gathered together; piled / cluttered: the target upright in the middle of a
        temporary box, the others dropped on it, the box removed once they rest (§4.4).
        Distractors are dropped last (or scattered, for isolated and packed).
        """
        cfg, sc, ph = self.config, self.config.scene, self.config.physics
        kind = cfg.scenes
        n_distractors = int(rng.integers(0, sc.distractors + 1)) if sc.distractors else 0
        distractor_meshes = [_distractor(rng) for _ in range(n_distractors)]
        bodies = self._bodies(names)
        dbodies = [RigidBody(m, mass=0.1) for m in distractor_meshes]
        box = {"piled": sc.pile_box, "cluttered": sc.clutter_box}.get(kind)
        inner = (box, box) if box is not None else (TABLE_SIZE, TABLE_SIZE)
        container = make_box_container(inner, sc.box_height if box else 0.0,
                                       floor_thickness=0.02, floor_size=(TABLE_SIZE, TABLE_SIZE))
        options = SettleOptions(
            bodies_per_wave=ph.bodies_per_wave, steps_per_wave=ph.steps_per_wave,
            max_settle_steps=ph.max_settle_steps, spawn_margin=0.02,
            solver_iterations=ph.solver_iterations, settle_speed=ph.settle_speed,
            settle_spin=ph.settle_spin, compound=ph.compound)
        with World(options, self._shapes) as world:
            world.add_container(container)
            if kind == "single":
                handles = world.drop(bodies + dbodies, rng, area=(0.2, 0.2))
            elif kind in ("piled", "cluttered"):
                target = self._placements(names[:1], rng, spots=[(0.0, 0.0)])
                handles = [world.place(bodies[0], target[0])]
                handles += world.drop(bodies[1:] + dbodies, rng)
            else:
                start = self._placements(names, rng)
                start += [_translation([rng.uniform(-0.3, 0.3), rng.uniform(-0.22, 0.22), 0.06])
                          for _ in dbodies]
                handles = [world.place(b, p) for b, p in zip(bodies + dbodies, start, strict=True)]
                if kind == "packed":  # §4.4.2: the objects pushed into a pack
                    world.gather(handles, speed=0.25, steps=ph.push_steps)
            world.settle()
            if box is not None:  # Appendix A: the temporary box is removed once they rest
                world.remove_walls()
                world.settle()
            poses = world.poses(handles)
            self.times.physics_steps += world.steps
        dposes = poses[len(bodies):]
        distractors = [RenderObject(m, p) for m, p in zip(distractor_meshes, dposes, strict=True)
                       if p[2, 3] > -0.05]
        return list(poses[: len(bodies)]), distractors

    def _placements(self, names: list[str], rng: np.random.Generator,
                    spots: list[tuple[float, float]] | None = None) -> list[np.ndarray]:
        """Start poses: upright (the mesh's own z up), random yaw, resting on the table, at
        ``spots`` when given, else the fixed spots (isolated) or the centre plus a ring."""
        sc = self.config.scene
        if spots is not None:
            pass
        elif self.config.scenes == "isolated":
            sx, sy = sc.spot_spacing[0] / 2, sc.spot_spacing[1] / 2
            spots = [(-sx, -sy), (sx, sy), (sx, -sy), (-sx, sy)]
        else:
            ring = [(sc.pack_ring * np.cos(a), sc.pack_ring * np.sin(a))
                    for a in np.linspace(0, 2 * np.pi, max(len(names) - 1, 1), endpoint=False)
                    + rng.uniform(0, 2 * np.pi)]
            spots = [(0.0, 0.0), *ring]
        poses = []
        for name, (x, y) in zip(names, spots, strict=False):
            # the hull's vertices: few, with the mesh's extremes (trimesh caches the hull)
            points = np.asarray(self.models[name].mesh.convex_hull.vertices)
            yaw = _yaw(rng.uniform(0, 2 * np.pi))
            if self.config.scenes == "isolated":
                yaw = self._fit_yaw(points, rng, yaw)
            turned = points @ yaw[:3, :3].T
            centre = (turned.min(0) + turned.max(0)) / 2  # footprint centre on the spot
            poses.append(_translation([x - centre[0], y - centre[1],
                                       -float(turned[:, 2].min()) + 0.002]) @ yaw)
        return poses

    def _fit_yaw(self, points: np.ndarray, rng: np.random.Generator,
                 yaw: np.ndarray) -> np.ndarray:
        """A yaw keeping the footprint of ``points`` (N, 3, mesh frame) inside its quadrant
        cell (so isolated objects never overlap): try random yaws, else the one aligning the
        long side with the longer cell side."""
        sc = self.config.scene
        cell = np.array(sc.spot_spacing) / 2 - 0.025  # half-cell minus a margin, per axis

        def half_size(rotation: np.ndarray) -> np.ndarray:
            xy = (points @ rotation[:3, :3].T)[:, :2]
            return (xy.max(0) - xy.min(0)) / 2

        for _ in range(24):
            if (half_size(yaw) <= cell).all():
                return yaw
            yaw = _yaw(rng.uniform(0, 2 * np.pi))
        best, best_excess = yaw, np.inf
        for angle in np.linspace(0, np.pi, 36, endpoint=False):
            cand = _yaw(angle)
            excess = float((half_size(cand) - cell).max())
            if excess < best_excess:
                best, best_excess = cand, excess
        return best

    def _camera_pose(self, rng: np.random.Generator) -> np.ndarray:
        """Overhead camera-to-world pose (OpenCV frame) with jitter."""
        cam = self.config.camera
        eye = np.array([rng.uniform(-cam.jitter_xy, cam.jitter_xy),
                        rng.uniform(-cam.jitter_xy, cam.jitter_xy),
                        (cam.single_distance if self.config.scenes == "single" else cam.distance)
                        + rng.uniform(-cam.jitter_distance, cam.jitter_distance)])
        tilt = np.radians(rng.uniform(0, cam.tilt_deg))
        azimuth = rng.uniform(0, 2 * np.pi)
        roll = np.radians(rng.uniform(-cam.roll_deg, cam.roll_deg))
        # optical axis: straight down, tilted by ``tilt`` towards ``azimuth``
        z = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)])
        helper = np.array([np.cos(roll), np.sin(roll), 0.0])
        x = helper - z * (helper @ z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
        return pose

    def _lights(self, rng: np.random.Generator) -> tuple[list[Light], float]:
        cfg = self.config.lights
        lights = []
        for _ in range(int(rng.integers(cfg.count[0], cfg.count[1] + 1))):
            elevation = np.radians(rng.uniform(*cfg.elevation_deg))
            azimuth = rng.uniform(0, 2 * np.pi)
            direction = -np.array([np.cos(elevation) * np.cos(azimuth),
                                   np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
            colour = tuple(float(c) for c in 1.0 - rng.uniform(0, cfg.color_jitter, 3))
            lights.append(Light("directional", color=colour, intensity=float(rng.uniform(*cfg.intensity)),
                                direction=tuple(direction)))
        return lights, float(rng.uniform(*cfg.ambient))

    def _background(self, rng: np.random.Generator) -> np.ndarray:
        """The background image (H, W, 3) uint8: plain colour, or a random bank texture
        (random 90° turn and flip), from the background stream only."""
        cam = self.config.camera
        if self.config.background == "plain":
            return np.broadcast_to(np.array(self.config.plain_color, np.uint8),
                                   (cam.height, cam.width, 3)).copy()
        index = int(rng.integers(len(self._bank)))
        turn = int(rng.integers(4))
        h, w = (cam.width, cam.height) if turn % 2 else (cam.height, cam.width)
        texture = np.rot90(self._bank.get(index, h, w), turn)
        if rng.random() < 0.5:
            texture = texture[:, ::-1]
        return np.ascontiguousarray(texture)

    def to_sample(self, scene: YcbScene, result) -> Sample:
        """The image of a rendered scene with its instances (:func:`scene_sample`)."""
        return scene_sample(result, scene.names, scene.poses, scene.cam_to_world,
                            self._renderer.K, {"scenario": self.config.scenes,
                                               "background": self.config.background})


def scene_sample(result, names: Sequence[str], poses: Sequence[np.ndarray],
                 cam_to_world: np.ndarray, K: np.ndarray, fields: dict) -> Sample:
    """The :class:`~clutterkit.dataset.Sample` of a rendered YCB scene.

    ``result``: the :class:`~clutterkit.synth.render.RenderResult` whose objects are
    ``names`` (Table 4.1 names) in order, at 4×4 mesh-to-world ``poses`` (metres), seen from
    ``cam_to_world`` (4×4, OpenCV camera frame) with intrinsics ``K`` (3×3, pixels).
    Instances get visible/amodal masks, visible_fraction, occluded_by, depth_rank, ``target``
    (object 0) and ``pose`` (4×4 object-to-camera, metres); the image record gets ``fields``
    plus camera, target category, occlusion level and OoS; depth is uint16 mm with the table
    plane filled in where nothing was hit."""
    world_to_cam = np.linalg.inv(cam_to_world)
    fractions = result.visible_fractions()
    occluders = result.occluded_by()
    ranks = result.depth_ranks()
    instances = []
    for k, name in enumerate(names):
        pose_cam = world_to_cam @ poses[k]
        instances.append(Instance(
            BY_NAME[name].id, result.visible(k), result.amodal[k],
            {"visible_fraction": round(fractions[k], 6), "occluded_by": occluders[k],
             "depth_rank": ranks[k], "target": k == 0,
             "pose": np.round(pose_cam, 6).tolist()}))
    depth_m = _fill_table_depth(result.depth, K, cam_to_world)
    depth_mm = np.clip(np.round(depth_m * 1000.0), 0, 65535).astype(np.uint16)
    visible = [i.visible for i in instances if i.visible.any()]
    amodal = [i.amodal for i in instances if i.visible.any()]
    record = {**fields,
              "camera": {"K": K.round(6).tolist(), "cam_to_base": np.round(cam_to_world, 6).tolist()},
              "target_category": BY_NAME[names[0]].id,
              "occlusion": occlusion_level(visible, amodal),
              "oos": {k: round(v, 6) for k, v in oos_all(visible, amodal).items()}}
    return Sample(image=result.color, instances=instances, channels={"depth": depth_mm},
                  fields=record, stuff_category_id=BACKGROUND_ID)


def add_scene_grasps(sample: Sample, bodies: Sequence[RigidBody], poses: Sequence[np.ndarray],
                     depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray,
                     shapes: ShapeCache, config: GraspsConfig,
                     rng: np.random.Generator) -> None:
    """Test grasps on the objects of a rendered, settled scene and write each visible
    instance's successful ones as ``fields["grasps"]``: ``[[cx, cy, w, h, theta_deg], ...]``
    in pixels (:mod:`clutterkit.grasp.rects`' convention), best first, centres inside the image.

    ``sample.instances[k]`` is ``bodies[k]`` at 4×4 mesh-to-world ``poses[k]``; ``depth``
    (H, W float metres along the optical axis), ``K`` and ``cam_to_world`` are the render's;
    ``config``: the candidate, test and gripper settings; ``rng`` draws the sample points
    (:func:`clutterkit.synth.grasp_labels.scene_grasps`)."""
    height, width = depth.shape
    masks = [inst.visible for inst in sample.instances]
    found = scene_grasps(list(bodies), list(poses), masks, depth, K, cam_to_world, shapes,
                         config.gripper, config, rng)
    for inst, grasps in zip(sample.instances, found, strict=True):
        if not inst.visible.any():
            continue
        rects = [rect_record(grasp_rect(g, K, cam_to_world, config.gripper.finger_width))
                 for g in grasps]
        inst.fields["grasps"] = [r for r in rects
                                 if 0 <= r[0] <= width - 1 and 0 <= r[1] <= height - 1]


def _fill_table_depth(depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """Depth (H, W) float32 metres with the table plane z = 0 filled in where nothing was hit
    (the table is not rendered, so the background can be composited behind the objects)."""
    missing = depth <= 0
    if not missing.any():
        return depth
    h, w = depth.shape
    # Pixel (u, v) looks along its camera-frame ray (clutterkit.camera.back_project at depth
    # 1; OpenCV pixel centres, as synth/render.py renders). Its world z component is a sum
    # of a column term and a row term; the plane z = 0 is met at camera depth t with
    # origin_z + t · dir_z = 0.
    rot = cam_to_world[:3, :3]
    x = back_project(np.arange(w), np.zeros(w), 1.0, K)[:, 0]
    y = back_project(np.zeros(h), np.arange(h), 1.0, K)[:, 1]
    dir_z = rot[2, 0] * x[None, :] + rot[2, 1] * y[:, None] + rot[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        plane = -cam_to_world[2, 3] / dir_z
    plane = np.where((plane > 0) & np.isfinite(plane), plane, 0.0)
    return np.where(missing, plane, depth).astype(np.float32)


def _distractor(rng: np.random.Generator) -> trimesh.Trimesh:
    """An unannotated primitive (box, sphere or cylinder, 3–10 cm, random colour)."""
    kind = int(rng.integers(3))
    size = rng.uniform(0.03, 0.10, 3)
    if kind == 0:
        mesh = trimesh.creation.box(extents=size)
    elif kind == 1:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0] / 2)
    else:
        mesh = trimesh.creation.cylinder(radius=size[0] / 2, height=size[1], sections=24)
    return colored_mesh(mesh, rng.integers(0, 256, 3).astype(np.uint8))


def build_generator(config_file: str | Path | None = None, sets: Sequence[str] = (),
                    **options) -> YcbGenerator:
    """The YCB generator from defaults ← ``config_file`` ← ``--set`` strings (see YcbConfig)."""
    if options:
        raise UserError(f"synth ycb: unknown option(s) {sorted(options)}; use --set key=value")
    config = load_config(YcbConfig, config_file, list(sets))
    generator = YcbGenerator(config)
    # validate user paths at the door, before any worker starts (meshes load in the workers)
    describe_models(config.objects.names, config.objects.root)
    if config.textures.root:
        build_texture_bank(config.textures.root)
    return generator
