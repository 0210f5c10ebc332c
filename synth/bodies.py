"""What the simulation world holds: rigid bodies, their collision shapes, containers.

:class:`RigidBody` describes a body (visual mesh, collision geometry, mass, contact
coefficients); :class:`ShapeCache` turns its collision geometry into what pybullet needs
(convex hulls, centre of mass, volume, bounding radius) once per worker and mesh;
:class:`Container` is a static open box or table. The world that simulates them is
:class:`clutterkit.synth.physics.World`. Units: metres, kilograms; frames as there.
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet
import trimesh

MAX_HULL_VERTICES = 64


@dataclass
class Capsule:
    """A capsule collision primitive in a body's frame: segment ``p0``–``p1`` (metres),
    ``radius`` (metres). Capsules collide far faster than convex meshes."""

    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float

    def volume(self) -> float:
        """Volume in m³."""
        length = float(np.linalg.norm(np.subtract(self.p1, self.p0)))
        return float(np.pi * self.radius ** 2 * length + 4.0 / 3.0 * np.pi * self.radius ** 3)

    def center(self) -> np.ndarray:
        """Midpoint (3,) of the segment, metres."""
        return (np.asarray(self.p0, float) + np.asarray(self.p1, float)) / 2


@dataclass
class RigidBody:
    """A body to simulate.

    ``mesh``: the visual mesh (metres, own frame). ``collision_parts``, in the same frame:
    all :class:`Capsule` (one compound shape: fast) or convex pieces given as (N, 3) vertex
    arrays (their hulls, thinned to ``MAX_HULL_VERTICES`` vertices each; several pieces
    become one body with one compound shape of convex hulls, so the body stays concave in
    contact, see :attr:`clutterkit.synth.physics.SettleOptions.compound`); default:
    the mesh's convex hull. ``shape_key``: any hashable naming this geometry (e.g.
    ``("ycb", "Banana")``), so the :class:`ShapeCache` prepares it once per worker; None:
    prepared per body. ``mass`` kg (None: ``density`` kg/m³ × the collision volume).
    ``friction``, ``restitution``, ``rolling_friction`` (also used as spinning friction):
    pybullet contact coefficients; ``linear_damping``/``angular_damping``: pybullet
    velocity damping.
    """

    mesh: trimesh.Trimesh
    collision_parts: Sequence[np.ndarray] | Sequence[Capsule] | None = None
    mass: float | None = None
    density: float = 950.0
    friction: float = 0.6
    restitution: float = 0.05
    rolling_friction: float = 0.002
    linear_damping: float = 0.04
    angular_damping: float = 0.2
    shape_key: Hashable | None = None


@dataclass
class PreparedShape:
    """A body's collision geometry ready for pybullet: ``com`` (3,) centre of mass in the
    mesh frame (uniform density over the collision volume), ``volumes`` (P,) m³ per piece,
    ``extent`` bounding radius of the visual mesh about ``com`` (m), and either
    ``capsules`` or ``hulls`` (convex vertex arrays, mesh frame)."""

    com: np.ndarray
    volumes: np.ndarray
    extent: float
    capsules: list[Capsule] = field(default_factory=list)
    hulls: list[np.ndarray] = field(default_factory=list)
    obj_file: str | None = None
    """The hulls, centred on ``com``, as one Wavefront OBJ with one object per hull (what
    pybullet turns into one compound shape); written by :meth:`ShapeCache.obj_file`."""


class ShapeCache:
    """Prepared collision shapes by :attr:`RigidBody.shape_key`, kept for the life of a
    worker (hull computation is most of the cost of adding a body). Bodies without a key
    are prepared every time."""

    def __init__(self) -> None:
        self._shapes: dict[Hashable, PreparedShape] = {}
        self._folder: Path | None = None
        self._files = 0

    def __len__(self) -> int:
        return len(self._shapes)

    def get(self, body: RigidBody) -> PreparedShape:
        """The prepared shape of ``body`` (from the cache when its key is known)."""
        key = body.shape_key
        if key is not None and key in self._shapes:
            return self._shapes[key]
        shape = prepare_shape(body)
        if key is not None:
            self._shapes[key] = shape
        return shape

    def obj_file(self, shape: PreparedShape) -> str:
        """Path of ``shape``'s hulls as one OBJ (see :attr:`PreparedShape.obj_file`), written
        once into this cache's temporary folder (removed with the cache)."""
        if shape.obj_file is None:
            if self._folder is None:
                self._folder = Path(tempfile.mkdtemp(prefix="clutterkit-shapes-"))
                weakref.finalize(self, shutil.rmtree, self._folder, True)
            path = self._folder / f"{self._files:05d}.obj"
            self._files += 1
            path.write_text(hulls_obj(shape.hulls, shape.com), encoding="ascii")
            shape.obj_file = str(path)
        return shape.obj_file


def hulls_obj(hulls: Sequence[np.ndarray], origin: np.ndarray) -> str:
    """Wavefront OBJ text of convex pieces ``hulls`` ((N, 3) vertex arrays, metres), shifted
    by −``origin`` (3,): one ``o`` object per piece with its convex hull's triangles."""
    lines, offset = [], 1
    for k, points in enumerate(hulls):
        hull = trimesh.convex.convex_hull(np.asarray(points, float) - origin)
        lines.append(f"o piece{k}")
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in hull.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in hull.faces]
        offset += len(hull.vertices)
    return "\n".join(lines) + "\n"


def hull_vertices(points: np.ndarray, max_points: int = MAX_HULL_VERTICES) -> np.ndarray:
    """At most ``max_points`` of the convex-hull vertices of ``points`` (N, 3), chosen by
    farthest-point sampling from the point farthest from their mean (deterministic), so
    pybullet's collision hulls stay cheap and keep their extremes."""
    hull = np.asarray(trimesh.convex.convex_hull(points).vertices, float)
    if len(hull) <= max_points:
        return hull
    chosen = [int(np.argmax(np.linalg.norm(hull - hull.mean(0), axis=1)))]
    dist = np.linalg.norm(hull - hull[chosen[0]], axis=1)
    for _ in range(max_points - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(hull - hull[chosen[-1]], axis=1))
    return hull[chosen]


def prepare_shape(body: RigidBody) -> PreparedShape:
    """Collision hulls, volumes and centre of mass of ``body`` (see :class:`PreparedShape`)."""
    capsules: list[Capsule] = []
    hulls: list[np.ndarray] = []
    parts = list(body.collision_parts) if body.collision_parts else [body.mesh.vertices]
    if all(isinstance(p, Capsule) for p in parts):
        capsules = parts
        volumes = np.array([p.volume() for p in parts])
        centres = np.array([p.center() for p in parts])
    else:
        hulls = [hull_vertices(np.asarray(p, float)) for p in parts]
        pieces = [trimesh.convex.convex_hull(p) for p in hulls]
        volumes = np.array([max(h.volume, 1e-9) for h in pieces])
        centres = np.array([h.center_mass for h in pieces])
    com = (centres * volumes[:, None]).sum(0) / volumes.sum()
    extent = float(np.linalg.norm(np.asarray(body.mesh.vertices) - com, axis=1).max())
    return PreparedShape(com=com, volumes=volumes, extent=extent, capsules=capsules,
                         hulls=hulls)


@dataclass
class Container:
    """A static open box: a floor and up to four walls, each a box collider.

    ``boxes``: list of ``(half_extents (3,), center (3,))`` in world metres (axis-aligned).
    ``inner_size``: (x, y) inner floor size; ``wall_height``: metres above the floor top
    (z = 0). ``color``: RGB uint8 of its render mesh. ``walls``: indices of ``boxes`` that
    are walls (the rest is floor).
    """

    inner_size: tuple[float, float]
    wall_height: float
    boxes: list[tuple[np.ndarray, np.ndarray]]
    color: tuple[int, int, int] = (150, 120, 90)
    walls: list[int] = field(default_factory=list)

    def mesh(self, include_walls: bool = True) -> trimesh.Trimesh:
        """The container as one vertex-coloured trimesh in world coordinates."""
        parts = []
        for k, (half, center) in enumerate(self.boxes):
            if not include_walls and k in self.walls:
                continue
            part = trimesh.creation.box(extents=2 * np.asarray(half))
            part.apply_translation(center)
            parts.append(part)
        mesh = trimesh.util.concatenate(parts)
        colors = np.tile(np.array([*self.color, 255], np.uint8), (len(mesh.vertices), 1))
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=colors)
        return mesh

    def contains_xy(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Bool per (N, ≥2) point: inside the inner floor area shrunk by ``margin``."""
        hx, hy = self.inner_size[0] / 2 - margin, self.inner_size[1] / 2 - margin
        pts = np.asarray(points)
        return (np.abs(pts[:, 0]) <= hx) & (np.abs(pts[:, 1]) <= hy)


def make_box_container(inner_size: tuple[float, float] = (0.40, 0.30), wall_height: float = 0.12,
                       wall_thickness: float = 0.01, floor_thickness: float = 0.01,
                       color: tuple[int, int, int] = (150, 120, 90),
                       floor_size: tuple[float, float] | None = None) -> Container:
    """An open box with inner floor ``inner_size`` (x, y) metres, floor top at z = 0.

    ``wall_height`` 0 gives a flat tray (floor only). ``floor_size``: (x, y) of the floor
    when it should reach beyond the box (a table under a removable box); default the box's
    outer footprint.
    """
    sx, sy = inner_size
    t, f, h = wall_thickness, floor_thickness, wall_height
    floor_half = ([sx / 2 + t, sy / 2 + t] if floor_size is None
                  else [floor_size[0] / 2, floor_size[1] / 2])
    boxes = [(np.array([*floor_half, f / 2]), np.array([0.0, 0.0, -f / 2]))]
    walls = []
    if h > 0:
        for sign in (-1.0, 1.0):
            boxes.append((np.array([t / 2, sy / 2 + t, h / 2]),
                          np.array([sign * (sx / 2 + t / 2), 0.0, h / 2])))
            boxes.append((np.array([sx / 2, t / 2, h / 2]),
                          np.array([0.0, sign * (sy / 2 + t / 2), h / 2])))
        walls = [1, 2, 3, 4]
    return Container(inner_size=(float(sx), float(sy)), wall_height=float(h), boxes=boxes,
                     color=color, walls=walls)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random 3×3 rotation (Shoemake's quaternion method) from ``rng``."""
    u1, u2, u3 = rng.random(3)
    q = np.array([np.sqrt(1 - u1) * np.sin(2 * np.pi * u2), np.sqrt(1 - u1) * np.cos(2 * np.pi * u2),
                  np.sqrt(u1) * np.sin(2 * np.pi * u3), np.sqrt(u1) * np.cos(2 * np.pi * u3)])
    return np.array(pybullet.getMatrixFromQuaternion(q.tolist())).reshape(3, 3)


def quat_from_matrix(rot: np.ndarray) -> list[float]:
    """xyzw quaternion (pybullet's order) of a 3×3 rotation matrix."""
    m = np.eye(4)
    m[:3, :3] = rot
    q = trimesh.transformations.quaternion_from_matrix(m)
    return [float(q[1]), float(q[2]), float(q[3]), float(q[0])]  # wxyz → xyzw


def rotation_z_to(direction: np.ndarray) -> list[float]:
    """xyzw quaternion turning +z onto ``direction`` (pybullet capsules lie along z)."""
    d = np.asarray(direction, float)
    d = d / max(np.linalg.norm(d), 1e-12)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s, c = float(np.linalg.norm(axis)), float(d[2])
    if s < 1e-9:
        return [0.0, 0.0, 0.0, 1.0] if c > 0 else [1.0, 0.0, 0.0, 0.0]
    angle = np.arctan2(s, c)
    axis = axis / s * np.sin(angle / 2)
    return [float(axis[0]), float(axis[1]), float(axis[2]), float(np.cos(angle / 2))]
