"""The grasping world of seed 001 §4.1: a table, two trays, an overhead RGB-D camera, and the
§4.4 scenario placements of the 16 YCB objects.

Built on the project's one simulation world (:class:`clutterkit.synth.physics.World`: place,
drop, settle, gather, poses) and its one camera (:class:`clutterkit.synth.render.SceneRenderer`);
nothing here re-implements either.

Frames: world = table frame, z up, metres, table top z = 0, origin under the camera. The
target tray is centred at (+``tray_x``, 0), the non-target tray at (−``tray_x``, 0), both on
the table, outside the camera's view. The *detection area* (seed Algorithm 1's workspace) is
the rectangle of the table the camera sees, ``area_half`` about the origin. Camera: OpenCV
frame (x right, y down, z forward), looking straight down from ``camera_height``; image v
grows along world −y, u along world +x. Pixels: OpenCV centres.

Scenarios (§4.4, counts from :class:`clutterkit.synth.ycb_config.SceneConfig`): isolated:
target + 3 others upright at four spots; packed: target in the middle, 4 others on a ring,
gathered into a pack; piled: target upright in the middle of a temporary box, 5 others
dropped on it, box removed once they rest; cluttered: the same with 14 others.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from clutterkit.camera import PinholeCamera, back_project, look_at
from clutterkit.synth.physics import RigidBody, SettleOptions, ShapeCache, World, make_box_container
from clutterkit.synth.render import Light, RenderObject, SceneRenderer
from clutterkit.synth.ycb_config import SceneConfig
from clutterkit.synth.ycb_objects import OBJECTS, ObjectModel

SCENARIOS = ("isolated", "packed", "piled", "cluttered")
"""The four scenarios of §4.4."""

ALL_NAMES = tuple(o.name for o in OBJECTS)
TARGETS = {
    "isolated": ALL_NAMES,
    "packed": ALL_NAMES,
    "piled": tuple(n for n in ALL_NAMES if n != "CrackerBox"),  # §4.3: ungraspable flat
    "cluttered": ("FoamBrick", "MasterChefCan", "PowerDrill"),  # §4.3: the three tested
}
"""Which objects are targets per scenario (§4.3)."""


@dataclass
class WorldConfig:
    """Table, trays and camera of the grasping world (metres, pixels)."""

    camera: PinholeCamera = field(default_factory=lambda: PinholeCamera(320, 240, 307.5, 307.5))
    """Overhead camera: 320×240, f = 307.5 px (the generator's 640×480 / 615 px, halved)."""
    camera_height: float = field(default=0.75, metadata={"min": 0.1})
    """Camera height above the table top."""
    table_size: tuple[float, float] = (1.5, 0.9)
    """Table top x, y extent."""
    area_half: tuple[float, float] = (0.34, 0.25)
    """Half extents (x, y) of the detection area (inside the camera's view)."""
    tray_x: float = field(default=0.55, metadata={"min": 0.0})
    """Tray centres at x = ±tray_x, y = 0 (target tray +x)."""
    tray_size: tuple[float, float] = (0.24, 0.30)
    """Inner x, y size of a tray."""
    tray_wall: float = field(default=0.04, metadata={"min": 0.0})
    """Tray wall height."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """Scenario counts and box sizes, shared with the YCB generator."""
    physics: SettleOptions = field(default_factory=lambda: SettleOptions(
        spawn_margin=0.02, max_settle_steps=1500))
    """Stepping, dropping and settling of the world's physics."""


def upright_pose(model: ObjectModel, xy: Sequence[float], yaw: float) -> np.ndarray:
    """4×4 mesh-to-world pose: the mesh's own z up, turned ``yaw`` rad about z, its footprint
    centred on ``xy`` and its lowest point 2 mm above the table."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    points = np.asarray(model.mesh.convex_hull.vertices) @ rot.T
    middle = (points.min(0) + points.max(0)) / 2
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = [xy[0] - middle[0], xy[1] - middle[1], 0.002 - points[:, 2].min()]
    return pose


class GraspWorld:
    """One trial's world: physics (its own DIRECT client), trays, camera, the objects.

    ``models``: name → :class:`ObjectModel` (real meshes or stand-ins); ``shapes``: the
    worker's :class:`ShapeCache`; ``renderer``: the worker's :class:`SceneRenderer` (of
    ``config.camera``'s size). Objects are addressed by their index in :attr:`names`.
    """

    def __init__(self, config: WorldConfig, models: dict[str, ObjectModel],
                 shapes: ShapeCache, renderer: SceneRenderer):
        self.config = config
        self.models = models
        self.renderer = renderer
        self.physics = World(config.physics, shapes)
        self.names: list[str] = []
        self.handles: list[int] = []
        self.cam_to_world = look_at((0.0, 0.0, config.camera_height), (0.0, 0.0, 0.0))
        self.K = config.camera.intrinsics()
        self._table = make_box_container(config.table_size, 0.0, floor_thickness=0.02)
        tray = make_box_container(config.tray_size, config.tray_wall, floor_thickness=0.005,
                                  color=(90, 90, 100))
        self._trays = {sign: tray for sign in (1.0, -1.0)}
        self.lights = [Light("directional", intensity=3.0, direction=(0.2, 0.1, -1.0))]

    @property
    def client(self) -> int:
        """The pybullet client id of this world."""
        return self.physics.client

    def close(self) -> None:
        """Disconnect the physics client."""
        self.physics.close()

    def body(self, name: str) -> RigidBody:
        """The simulated body of object ``name`` (its mesh, collision pieces, mass, friction)."""
        m = self.models[name]
        return RigidBody(m.mesh, collision_parts=m.collision_parts, mass=m.mass_kg,
                         friction=0.8 if m.friction is None else max(m.friction, 0.5),
                         rolling_friction=0.002, shape_key=("ycb", name))

    # ------------------------------------------------------------------ scenarios
    def build(self, scenario: str, target: str, rng: np.random.Generator) -> None:
        """Place ``target`` and the scenario's other objects (module doc) and let them rest.
        Draws from ``rng``: which others (without replacement, from :attr:`models` in its
        order), then placements. The target is object 0."""
        sc = self.config.scene
        count = {"isolated": sc.isolated_objects, "packed": sc.packed_objects,
                 "piled": sc.piled_objects, "cluttered": sc.cluttered_objects}[scenario]
        others = [n for n in self.models if n != target]
        picked = rng.choice(len(others), size=min(count - 1, len(others)), replace=False)
        self.names = [target] + [others[int(k)] for k in picked]
        box = {"piled": sc.pile_box, "cluttered": sc.clutter_box}.get(scenario)
        world = self.physics
        if box is not None:
            world.add_container(make_box_container((box, box), sc.box_height, floor_thickness=0.02,
                                                   floor_size=self.config.table_size))
        else:
            world.add_container(self._table)
        for sign, tray in self._trays.items():
            world.add_static_boxes(tray.boxes, (sign * self.config.tray_x, 0.0, 0.0))
        bodies = [self.body(n) for n in self.names]
        if scenario == "isolated":
            sx, sy = sc.spot_spacing[0] / 2, sc.spot_spacing[1] / 2
            spots = [(-sx, -sy), (sx, sy), (sx, -sy), (-sx, sy)]
            poses = [upright_pose(self.models[n], spot, self._spot_yaw(n, rng))
                     for n, spot in zip(self.names, spots, strict=False)]
            self.handles = [world.place(b, p) for b, p in zip(bodies, poses, strict=False)]
        elif scenario == "packed":
            start = rng.uniform(0, 2 * np.pi)
            angles = start + np.linspace(0, 2 * np.pi, len(bodies) - 1, endpoint=False)
            spots = [(0.0, 0.0)] + [(sc.pack_ring * np.cos(a), sc.pack_ring * np.sin(a))
                                    for a in angles]
            poses = [upright_pose(self.models[n], spot, rng.uniform(0, 2 * np.pi))
                     for n, spot in zip(self.names, spots, strict=True)]
            self.handles = [world.place(b, p) for b, p in zip(bodies, poses, strict=True)]
            world.settle(300)
            world.gather(self.handles, speed=0.25, steps=150)
        else:
            target_pose = upright_pose(self.models[target], (0.0, 0.0), rng.uniform(0, 2 * np.pi))
            self.handles = [world.place(bodies[0], target_pose)]
            self.handles += world.drop(bodies[1:], rng)
        world.settle()
        if box is not None:  # Appendix A: the temporary box is removed once they rest
            world.remove_walls()
            world.settle()

    def _spot_yaw(self, name: str, rng: np.random.Generator) -> float:
        """A yaw whose footprint fits an isolated spot's cell (half the spot spacing minus
        2.5 cm per side), else the one laying the longest side along x."""
        cell = np.asarray(self.config.scene.spot_spacing) - 0.05
        points = np.asarray(self.models[name].mesh.convex_hull.vertices)[:, :2]
        best, best_over = 0.0, np.inf
        for yaw in rng.uniform(0, 2 * np.pi, 24):
            c, s = np.cos(yaw), np.sin(yaw)
            turned = points @ np.array([[c, s], [-s, c]])
            over = float(np.max(np.ptp(turned, axis=0) - cell))
            if over <= 0:
                return float(yaw)
            if over < best_over:
                best, best_over = float(yaw), over
        return best

    # ------------------------------------------------------------------ state
    def com(self, k: int) -> np.ndarray:
        """World centre of mass (3,) of object ``k``, metres."""
        return self.physics.centre_of_mass(self.handles[k])

    def in_area(self, k: int) -> bool:
        """Object ``k``'s centre of mass is over the detection area, on or above the table."""
        x, y, z = self.com(k)
        hx, hy = self.config.area_half
        return bool(abs(x) <= hx and abs(y) <= hy and z > -0.02)

    def in_tray(self, k: int) -> float:
        """+1 when object ``k`` rests in the target tray, −1 in the non-target tray, else 0."""
        x, y, z = self.com(k)
        tx, (sx, sy) = self.config.tray_x, self.config.tray_size
        for sign in (1.0, -1.0):
            if abs(x - sign * tx) <= sx / 2 and abs(y) <= sy / 2 and z > -0.01:
                return sign
        return 0.0

    def settle(self, steps: int = 600) -> None:
        """Let the objects rest (at most ``steps`` steps)."""
        self.physics.settle(steps)

    # ------------------------------------------------------------------ camera
    def render(self):
        """Render the camera's view of the objects in the detection area and beyond:
        a :class:`clutterkit.synth.render.RenderResult` (ids k + 1 = object k)."""
        objects = [RenderObject(self.models[n].mesh, self.physics.pose(h), cache_key=("ycb", n))
                   for n, h in zip(self.names, self.handles, strict=True)]
        table = RenderObject(self._table.mesh(), np.eye(4), cache_key=("sim", "table"))
        return self.renderer.render(objects, self.cam_to_world, self.lights,
                                    background=(0.8, 0.8, 0.8), scenery=[table])

    def pixel_to_world(self, u: np.ndarray, v: np.ndarray, z: float = 0.0) -> np.ndarray:
        """World points (N, 3) where the camera rays through pixels (``u``, ``v``) (N,) meet
        the horizontal plane at height ``z`` (metres)."""
        u, v = np.atleast_1d(u).astype(float), np.atleast_1d(v).astype(float)
        K, pose = self.K, self.cam_to_world
        rays = back_project(u, v, 1.0, K) @ pose[:3, :3].T
        t = (z - pose[2, 3]) / rays[:, 2]
        return pose[:3, 3] + rays * t[:, None]

    def world_to_pixel(self, points: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) ``[u, v]`` of world points (N, 3)."""
        return self.renderer.project(np.atleast_2d(points), self.cam_to_world)[:, :2]


def make_renderer(config: WorldConfig) -> SceneRenderer:
    """The worker's renderer for ``config.camera``."""
    cam = config.camera
    return SceneRenderer(cam.width, cam.height, cam.intrinsics())
