"""Cucumber piles: physics-dropped procedural cucumbers, RGB-D render, F-RGBD fusion.

Seed ``000_ab76e0d81fdef510.txt`` §2.2 (capture), §2.4 (fusion), §2.5 (priority labels),
§2.7 (grab lines). The recipe, top to bottom, as :meth:`CucumberGenerator.generate` runs it:

1. **Populate**: N cucumbers (``pile``: 1–50 by default; the seed empties a box of 50 one at
   a time), each a procedural mesh — tapered, straight to clearly bent, dark green with
   lighter stripes, small bumps, a slight sheen — with a chain of capsules for collisions.
2. **Simulate**: pybullet drops them into an open box and lets them settle
   (:mod:`clutterkit.synth.physics`); unsettled piles are re-dropped, cucumbers that left
   the box are not rendered.
3. **Render**: an eye-in-hand camera above the box looking down (RealSense D435-like
   intrinsics at 640×480, height/tilt/yaw jitter), light of a morning, afternoon or evening
   with the lamp on or off (§2.2) → RGB, depth, visible and amodal masks
   (:mod:`clutterkit.synth.render`).
4. **Post-process**: D435-like depth artefacts on a short frame burst, then the seed's
   temporal and hole-filling filters (:mod:`clutterkit.synth.depth`); F-RGBD (Eq. 1) from
   RGB and the filtered depth (:mod:`clutterkit.synth.fusion`).
5. **Label**: per image the occlusion level and OoS (seed 002's measures, for the card);
   per cucumber ``visible_fraction``, ``occluded_by``, ``depth_rank``,
   ``priority`` (§2.5, rule in :class:`PriorityConfig`) and ``grasp``: the ground-truth grab
   line from the 3-D model (cross-section at half the centreline length, projected, clipped
   to the visible mask; 3-D points and θ of Eq. 8 in the robot base frame).

Frames: the *box frame* has its origin at the centre of the box floor's top, z up; the
robot base holds the box at ``camera.box_in_base_m``; ``cam_to_base`` in each image record
is the 4×4 camera (OpenCV frame) → base transform, as hand-eye calibration gives (Eq. 7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from clutterkit.camera import PinholeCamera, pixels_at_depth, project, world_to_camera
from clutterkit.config import load_config
from clutterkit.dataset import Instance, Sample
from clutterkit.errors import UserError
from clutterkit.grasp.grabline import GRIPPER_EXTRA_MM, image_angle_deg, order_endpoints, theta_deg
from clutterkit.masks import occlusion_level, oos_all
from clutterkit.synth.cucumber_mesh import Cucumber, ShapeConfig, make_cucumber
from clutterkit.synth.depth import FilterConfig, postprocess, simulate_sensor, to_millimetres
from clutterkit.synth.fusion import FusionConfig, fuse_rgbd
from clutterkit.synth.physics import (
    RigidBody,
    SettleOptions,
    drop_and_settle,
    make_box_container,
)

CATEGORIES = [
    {"id": 1, "name": "cucumber", "supercategory": "cucumber", "isthing": 1},
    {"id": 2, "name": "background", "supercategory": "background", "isthing": 0},
]
CUCUMBER, BACKGROUND = 1, 2


# ----------------------------------------------------------------------------- config


@dataclass
class PileConfig:
    """Cucumbers per scene, uniform in [min, max] (the seed empties a box of 50, §2.2)."""

    min: int = field(default=1, metadata={"min": 1})
    max: int = field(default=50, metadata={"min": 1})


@dataclass
class BoxConfig:
    """The open box the cucumbers lie in."""

    inner_size_m: tuple[float, float] = field(default=(0.52, 0.38), metadata={"min": 0.01})
    """Inner floor size x, y (metres)."""
    wall_height_m: float = field(default=0.14, metadata={"min": 0.0})
    """Wall height (metres)."""
    color: tuple[int, int, int] = field(default=(168, 150, 122), metadata={"min": 0, "max": 255})
    """Box colour (RGB, a cardboard/plastic tone)."""
    color_jitter: int = field(default=25, metadata={"min": 0, "max": 255})
    """± per-channel colour jitter per image."""


@dataclass
class CameraConfig(PinholeCamera):
    """Eye-in-hand camera above the box (RealSense D435 colour stream at 640×480, §2.2).

    Image size and intrinsics as :class:`~clutterkit.camera.PinholeCamera` (defaults
    640×480, f = 615 px, principal point at the image centre (W − 1) / 2, (H − 1) / 2)."""

    height_m: tuple[float, float] = field(default=(0.60, 0.68), metadata={"min": 0.0})
    """Camera height above the box floor (metres): the image covers the whole box."""
    tilt_deg: float = field(default=4.0, metadata={"min": 0.0, "max": 90.0})
    """Largest tilt of the optical axis away from straight down (degrees)."""
    yaw_deg: float = field(default=4.0, metadata={"min": 0.0, "max": 180.0})
    """Largest yaw about the optical axis (degrees)."""
    xy_jitter_m: float = field(default=0.015, metadata={"min": 0.0})
    """Largest horizontal offset of the camera from above the box centre (metres)."""
    box_in_base_m: tuple[float, float, float] = (0.45, 0.0, 0.02)
    """Box-frame origin in the robot base frame (metres); axes aligned."""


@dataclass
class LightingConfig:
    """Morning / afternoon / evening, lamp on or off (§2.2)."""

    periods: tuple[str, ...] = ("morning", "afternoon", "evening")
    """Periods to draw from (uniformly)."""
    lamp_probability: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Probability that the lamp above the box is on."""


@dataclass
class PriorityConfig:
    """Priority grasp (§2.5): nothing lies on the cucumber and the gripper fits beside it."""

    min_visible_fraction: float = field(default=0.92, metadata={"min": 0.0, "max": 1.0})
    """Visible fraction a priority cucumber needs (the rest may be hidden by the box)."""
    clearance_mm: float = field(default=20.0, metadata={"min": 0.0})
    """Free space needed beyond each grab-line end for a finger: the seed opens the gripper
    10 mm wider than the grab line (§2.7.2), i.e. 5 mm per side, plus a 15 mm finger."""


@dataclass
class CucumbersConfig:
    """Everything the cucumber generator draws from; defaults follow seed 000."""

    shape: ShapeConfig = field(default_factory=ShapeConfig)
    pile: PileConfig = field(default_factory=PileConfig)
    box: BoxConfig = field(default_factory=BoxConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    physics: SettleOptions = field(default_factory=lambda: SettleOptions(
        settle_speed=0.01, settle_spin=0.15))
    """pybullet drop and settle (``SettleOptions``); a pile counts as settled when every
    cucumber moves < 1 cm/s and turns < 0.15 rad/s (slow creep does not change the image)."""
    depth: FilterConfig = field(default_factory=FilterConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    priority: PriorityConfig = field(default_factory=PriorityConfig)
    labels: Literal["all", "priority_only"] = "all"
    """"all": every cucumber annotated; "priority_only": only priority cucumbers (the
    seed's dataset style, §2.5)."""
    min_visible_px: int = field(default=20, metadata={"min": 0})
    """Cucumbers with fewer visible pixels are not annotated (they stay background)."""
    settle_retries: int = field(default=2, metadata={"min": 0})
    """Re-drops of a pile that did not settle before it is kept and flagged."""
    splits: tuple[float, float, float] = field(default=(8.0, 1.0, 1.0), metadata={"min": 0.0})
    """train:val:test ratios (§2.5: 8:1:1)."""

    def check(self) -> None:
        if not 1 <= self.pile.min <= self.pile.max:
            raise UserError(f"pile.min={self.pile.min}, pile.max={self.pile.max}: need "
                            "1 <= pile.min <= pile.max")
        bad = [p for p in self.lighting.periods if p not in PERIODS]
        if bad or not self.lighting.periods:
            raise UserError(f"lighting.periods={list(self.lighting.periods)}: choose from "
                            f"{sorted(PERIODS)}")
        for name in ("length_m", "diameter_m", "bend_deg", "taper"):
            lo, hi = getattr(self.shape, name)
            if not 0 <= lo <= hi:
                raise UserError(f"shape.{name}=[{lo}, {hi}]: need 0 <= low <= high")
        if self.camera.width < 8 or self.camera.height < 8:
            raise UserError("camera.width/height: at least 8 pixels")


# Light per period: (sun colour, sun intensity range, sun elevation range deg, ambient).
PERIODS = {
    "morning": ((0.95, 0.97, 1.0), (1.0, 2.0), (20.0, 45.0), 0.22),
    "afternoon": ((1.0, 0.98, 0.93), (1.8, 3.0), (45.0, 75.0), 0.28),
    "evening": ((1.0, 0.80, 0.60), (0.4, 1.0), (8.0, 25.0), 0.12),
}
LAMP = ((1.0, 0.96, 0.90), (0.8, 1.6))  # colour, intensity range (pyrender point-light units)


# ----------------------------------------------------------------------------- camera, light


def _rot(axis: str, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def draw_camera(rng: np.random.Generator, cfg: CameraConfig) -> np.ndarray:
    """Camera-to-box 4×4 (OpenCV frame): above the box centre looking down, image x along the
    box's long side, with height, tilt, yaw and offset jitter."""
    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # x→x, y→−y, z→−z (looks down)
    rot = (down @ _rot("z", rng.uniform(-cfg.yaw_deg, cfg.yaw_deg))
           @ _rot("x", rng.uniform(-cfg.tilt_deg, cfg.tilt_deg))
           @ _rot("y", rng.uniform(-cfg.tilt_deg, cfg.tilt_deg)))
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = [rng.uniform(-cfg.xy_jitter_m, cfg.xy_jitter_m),
                   rng.uniform(-cfg.xy_jitter_m, cfg.xy_jitter_m), rng.uniform(*cfg.height_m)]
    return pose


def draw_lights(rng: np.random.Generator, cfg: LightingConfig):
    """Lights for a period and lamp state; returns (lights, ambient, scenario string)."""
    from clutterkit.synth.render import Light  # start-up: defers pyrender

    period = cfg.periods[int(rng.integers(len(cfg.periods)))]
    color, (i0, i1), (e0, e1), ambient = PERIODS[period]
    elevation, azimuth = math.radians(rng.uniform(e0, e1)), rng.uniform(0, 2 * np.pi)
    direction = -np.array([math.cos(elevation) * math.cos(azimuth),
                           math.cos(elevation) * math.sin(azimuth), math.sin(elevation)])
    lights = [Light("directional", color=color, intensity=rng.uniform(i0, i1),
                    direction=tuple(direction))]
    lamp = bool(rng.random() < cfg.lamp_probability)
    if lamp:
        lights.append(Light("point", color=LAMP[0], intensity=rng.uniform(*LAMP[1]),
                            position=(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 0.9)))
        ambient += 0.05
    return lights, ambient, f"{period}/lamp-{'on' if lamp else 'off'}"


# ----------------------------------------------------------------------------- labels


def gt_grab_line(cuc: Cucumber, pose: np.ndarray, cam_to_box: np.ndarray, K: np.ndarray,
                 visible: np.ndarray, box_to_base: np.ndarray) -> dict | None:
    """Ground-truth grab line of one cucumber (see the module docstring, step 5).

    The cross-section at half the centreline length, seen from the camera, spans
    ``c ± r·w`` with ``w`` ⊥ the tangent and the viewing ray; it is sampled, projected and
    clipped to ``visible`` (bool (H, W)). 3-D points lie on the camera-facing surface (the
    centre on top, the ends on the silhouette), in the base frame. None when no sample is
    visible.
    """
    c = pose[:3, :3] @ cuc.mid_center + pose[:3, 3]
    tan = pose[:3, :3] @ cuc.mid_tangent
    eye = cam_to_box[:3, 3]
    view = c - eye
    view /= np.linalg.norm(view)
    w = np.cross(tan, view)
    if np.linalg.norm(w) < 1e-6:
        return None
    w /= np.linalg.norm(w)
    up = np.cross(w, tan)  # ⊥ tangent, towards the camera side
    if up @ view > 0:
        up = -up
    lam = np.linspace(-1.0, 1.0, 81)
    pts = (c[None] + cuc.mid_radius * (lam[:, None] * w[None]
                                       + np.sqrt(1 - lam ** 2)[:, None] * up[None]))
    uv = project(world_to_camera(pts, cam_to_box), K)
    h, wid = visible.shape
    ui, vi = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    inside = (ui >= 0) & (ui < wid) & (vi >= 0) & (vi < h)
    seen = np.zeros(len(lam), bool)
    seen[inside] = visible[vi[inside], ui[inside]]
    if not seen.any():
        return None
    a, b = int(np.argmax(seen)), len(seen) - 1 - int(np.argmax(seen[::-1]))
    ends_uv = [uv[a], uv[b]]
    ends_3d = [pts[a], pts[b]]
    p1, p2 = order_endpoints(ends_uv[0], ends_uv[1])
    if (p1[0], p1[1]) != (float(ends_uv[0][0]), float(ends_uv[0][1])):
        ends_3d = ends_3d[::-1]
    lam_mid = (lam[a] + lam[b]) / 2
    centre3 = c + cuc.mid_radius * (lam_mid * w + math.sqrt(max(1 - lam_mid ** 2, 0)) * up)
    to_base = lambda p: (box_to_base[:3, :3] @ p + box_to_base[:3, 3])  # noqa: E731
    P1, P2, P0 = to_base(ends_3d[0]), to_base(ends_3d[1]), to_base(centre3)
    width_mm = float(np.linalg.norm(P1 - P2) * 1000)
    # Stored rounded (pixels, degrees, mm to 1e-3; metres to 1e-6): numpy's and BLAS's SIMD
    # paths differ in the last bits of these (1e-7 px), so unrounded they changed a
    # dataset's bytes from one CPU to another.
    return _rounded({
        "points": [list(map(float, p1)), list(map(float, p2))],
        "center": [(p1[0] + p2[0]) / 2, (p1[1] + p2[1]) / 2],
        "angle_deg": image_angle_deg(p1, p2),
        "width_px": float(math.hypot(p1[0] - p2[0], p1[1] - p2[1])),
        "width_mm": width_mm, "gripper_opening_mm": width_mm + GRIPPER_EXTRA_MM,
        "theta_deg": theta_deg(P1, P2)}, 3) | _rounded({
        "points_base": [P1.tolist(), P2.tolist()], "center_base": P0.tolist()}, 6) | {
        "clipped": bool(a > 0 or b < len(lam) - 1)}


def _rounded(value, digits: int):
    """``value`` (a float, or dicts and lists of them) with every float rounded to
    ``digits`` decimals."""
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v, digits) for v in value]
    return round(float(value), digits)


def has_clearance(grasp: dict, k: int, ids: np.ndarray, depth: np.ndarray, K: np.ndarray,
                  clearance_mm: float, radius_m: float) -> bool:
    """True when beyond both grab-line ends, for ``clearance_mm``, no other cucumber rises
    above the target's axis level (depth < target centre depth + radius)."""
    p1, p2 = np.array(grasp["points"][0]), np.array(grasp["points"][1])
    d = p1 - p2
    if np.linalg.norm(d) < 1e-6:
        return False
    d /= np.linalg.norm(d)
    cu, cv = int(round(grasp["center"][0])), int(round(grasp["center"][1]))
    h, w = ids.shape
    if not (0 <= cu < w and 0 <= cv < h) or depth[cv, cu] <= 0:
        return False
    z = float(depth[cv, cu])
    reach_px = pixels_at_depth(clearance_mm / 1000.0, z, K)
    steps = np.linspace(0.5, reach_px, max(int(reach_px * 2), 2))
    for end, direction in ((p1, d), (p2, -d)):
        pts = end[None] + steps[:, None] * direction[None]
        ui, vi = np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int)
        ok = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
        other = ids[vi[ok], ui[ok]]
        dz = depth[vi[ok], ui[ok]]
        if ((other != 0) & (other != k + 1) & (dz > 0) & (dz < z + radius_m)).any():
            return False
    return True


# ----------------------------------------------------------------------------- generator


class CucumberGenerator:
    """The cucumber-pile generator (see the module docstring for the recipe)."""

    name = "cucumbers"

    def __init__(self, config: CucumbersConfig):
        self.config = config
        self._renderer = None

    def categories(self) -> list[dict]:
        return [dict(c) for c in CATEGORIES]

    def manifest_fields(self) -> dict:
        """No dataset-level records beyond the config (see the runner's ``Generator``)."""
        return {}

    def plan(self, num: int, seed: int) -> list[dict]:
        """No dataset-level decisions: every image is drawn from its own rng."""
        return [{} for _ in range(num)]

    def setup(self) -> None:
        """Create the worker's offscreen renderer (EGL contexts cannot be pickled)."""
        from clutterkit.synth.render import SceneRenderer  # start-up: defers pyrender

        cam = self.config.camera
        self._renderer = SceneRenderer(cam.width, cam.height, cam.intrinsics(), znear=0.05,
                                       zfar=3.0)

    # -- the recipe, split so the benchmark can time each stage ---------------------------
    def populate(self, rng: np.random.Generator) -> list[Cucumber]:
        n = int(rng.integers(self.config.pile.min, self.config.pile.max + 1))
        return [make_cucumber(rng, self.config.shape) for _ in range(n)]

    def simulate(self, cucumbers: list[Cucumber], rng: np.random.Generator):
        """Drop and settle; returns (kept cucumbers, their poses, settled, steps, container)."""
        cfg = self.config
        container = make_box_container(cfg.box.inner_size_m, cfg.box.wall_height_m)
        bodies = [RigidBody(c.mesh, collision_parts=c.capsules, density=960.0,
                            friction=0.5, restitution=0.05) for c in cucumbers]
        result = None
        steps = 0
        options = cfg.physics
        for _attempt in range(cfg.settle_retries + 1):
            result = drop_and_settle(bodies, container, rng, options)
            steps += result.steps
            if result.settled:
                break
            options = SettleOptions(**{**options.__dict__,
                                       "max_settle_steps": options.max_settle_steps * 2})
        kept = [k for k, inside in enumerate(result.inside) if inside]
        return ([cucumbers[k] for k in kept], [result.poses[k] for k in kept],
                bool(result.settled), steps, container)

    def render(self, cucumbers, poses, container, rng: np.random.Generator):
        """Camera, lights, box colour; returns (RenderResult, cam_to_box, scenario)."""
        from clutterkit.synth.render import RenderObject, colored_mesh  # start-up: defers pyrender

        if self._renderer is None:
            self.setup()
        cfg = self.config
        cam_to_box = draw_camera(rng, cfg.camera)
        lights, ambient, scenario = draw_lights(rng, cfg.lighting)
        jitter = rng.integers(-cfg.box.color_jitter, cfg.box.color_jitter + 1, 3)
        box_rgb = np.clip(np.array(cfg.box.color) + jitter, 0, 255).astype(np.uint8)
        box_mesh = colored_mesh(container.mesh(), box_rgb)
        objects = [RenderObject(c.mesh, p, roughness=cfg.shape.roughness)
                   for c, p in zip(cucumbers, poses, strict=True)]
        result = self._renderer.render(objects, cam_to_box, lights,
                                       scenery=[RenderObject(box_mesh, np.eye(4), roughness=0.9)],
                                       ambient=ambient)
        return result, cam_to_box, scenario

    def postprocess(self, result, rng: np.random.Generator):
        """Sensor burst → filtered depth (m), raw depth (m), F-RGBD, α used."""
        cfg = self.config
        frames = [simulate_sensor(result.depth, rng, cfg.depth.sensor)
                  for _ in range(cfg.depth.frames)]
        filtered = postprocess(frames, cfg.depth)
        foreground = result.instance_ids > 0
        fused, alpha = fuse_rgbd(result.color, filtered, cfg.fusion, foreground)
        return filtered, frames[-1], fused, alpha

    def label(self, cucumbers, poses, result, cam_to_box, filtered_depth) -> list[Instance]:
        """Instances with visible/amodal masks and the extra fields (module docstring, 5)."""
        cfg = self.config
        K = self._renderer.K
        box_to_base = np.eye(4)
        box_to_base[:3, 3] = cfg.camera.box_in_base_m
        fractions = result.visible_fractions()
        occluders = result.occluded_by()
        ranks = result.depth_ranks()
        records = []
        for k, (cuc, pose) in enumerate(zip(cucumbers, poses, strict=True)):
            visible = result.visible(k)
            if visible.sum() < cfg.min_visible_px:
                continue
            amodal = result.amodal[k]
            grasp = gt_grab_line(cuc, pose, cam_to_box, K, visible, box_to_base)
            priority = bool(not occluders[k] and fractions[k] >= cfg.priority.min_visible_fraction
                            and grasp is not None
                            and has_clearance(grasp, k, result.instance_ids, result.depth, K,
                                              cfg.priority.clearance_mm, cuc.mid_radius))
            records.append((k, cuc, visible, amodal, grasp, priority))
        if cfg.labels == "priority_only":
            records = [r for r in records if r[5]]
        position = {k: i for i, (k, *_rest) in enumerate(records)}
        order = sorted(position, key=lambda k: ranks[k])
        rank_of = {k: i for i, k in enumerate(order)}
        instances = []
        for k, cuc, visible, amodal, grasp, priority in records:
            instances.append(Instance(category_id=CUCUMBER, visible=visible, amodal=amodal, fields={
                "visible_fraction": round(float(visible.sum()) / max(int(amodal.sum()), 1), 6),
                "occluded_by": sorted(position[j] for j in occluders[k] if j in position),
                "depth_rank": rank_of[k], "priority": priority, "grasp": grasp,
                "length_mm": round(cuc.length * 1000, 1), "bend_deg": round(cuc.bend_deg, 1)}))
        return instances

    def generate(self, index: int, rng: np.random.Generator, plan: dict) -> Sample:
        """Image ``index``: populate → simulate → render → post-process → label."""
        cucumbers = self.populate(rng)
        kept, poses, settled, steps, container = self.simulate(cucumbers, rng)
        result, cam_to_box, scenario = self.render(kept, poses, container, rng)
        filtered, raw, fused, alpha = self.postprocess(result, rng)
        return self.assemble(kept, poses, result, cam_to_box, scenario, filtered, raw, fused,
                             alpha, settled, steps, len(cucumbers))

    def assemble(self, kept, poses, result, cam_to_box, scenario, filtered, raw, fused, alpha,
                 settled, steps, dropped) -> Sample:
        """The :class:`Sample` of one image (labels, channels, image fields)."""
        cfg = self.config
        instances = self.label(kept, poses, result, cam_to_box, filtered)
        box_to_base = np.eye(4)
        box_to_base[:3, 3] = cfg.camera.box_in_base_m
        channels = {"depth": to_millimetres(filtered), "fused": fused}
        if cfg.depth.keep_raw:
            channels["depth_raw"] = to_millimetres(raw)
        visible = [inst.visible for inst in instances]
        amodal = [inst.amodal for inst in instances]
        fields = {
            "occlusion": occlusion_level(visible, amodal),
            "oos": {k: round(v, 6) for k, v in oos_all(visible, amodal).items()},
            "camera": {"K": self._renderer.K.tolist(),
                       "cam_to_base": (box_to_base @ cam_to_box).tolist()},
            "scenario": scenario,
            "fusion": {"alpha": float(alpha), "near_m": cfg.fusion.near_m,
                       "far_m": cfg.fusion.far_m, "near_dark": cfg.fusion.near_dark},
            "pile": {"dropped": int(dropped), "in_box": len(kept), "settled": bool(settled),
                     "physics_steps": int(steps)},
        }
        return Sample(image=result.color, instances=instances, channels=channels,
                      fields=fields, stuff_category_id=BACKGROUND)


def build_generator(config_file: str | Path | None = None, sets: list[str] | tuple = (),
                    **_: object) -> CucumberGenerator:
    """The cucumber generator from defaults ← ``config_file`` ← ``sets``."""
    return CucumberGenerator(load_config(CucumbersConfig, config_file, list(sets)))
