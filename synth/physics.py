"""The simulation world: place, drop, settle, push, remove, poses (pybullet, DIRECT mode).

The one home of rigid-body simulation for every generator (cucumbers, YCB, and later the
grasping simulation); nothing here is domain-specific. Bodies and containers are described
in :mod:`clutterkit.synth.bodies`.

Usage::

    shapes = ShapeCache()                                 # one per worker: hulls computed once
    with World(SettleOptions(), shapes) as world:
        world.add_container(make_box_container((0.40, 0.30), wall_height=0.12))
        target = world.place(RigidBody(mesh), pose)      # 4×4 mesh-to-world
        others = world.drop(bodies, rng)                 # waves from above, inside the box
        world.settle()                                   # until every body rests (or a cap)
        world.push(target, direction=(1, 0), distance=0.05)
        world.remove_walls(); world.settle()
        poses = world.poses()                            # 4×4 mesh-to-world, in add order

    drop_and_settle(bodies, box, rng)                    # the same in one call

World frame: z up, metres; the container's floor top is the plane z = 0 and its inner area
is centred on the origin. A pose is the 4×4 transform from the body's mesh frame to the
world (pybullet itself tracks the centre of mass; the offset is handled here).

Settling: every ``check_every`` steps each body's *net* motion since the last check (centre
of mass displacement and rotation angle over the interval's seconds) is compared with
``settle_speed`` and ``settle_spin``; a body *rests* after ``rest_checks`` checks in a row
below both, and the world has settled when every body rests (bodies that fell below
``FALLEN_Z`` no longer count), or after ``max_settle_steps`` (then ``settled`` is False).
Net motion, not the instantaneous velocity: the contact jitter of a resting pile (speeds of
1–2 cm/s that reverse from step to step) moves nothing, and a pile counts as settled as soon
as its objects stop going anywhere (about 40 % fewer settling steps for cluttered YCB piles
than the velocity test, which waited for the jitter to die down or the cap).

Determinism: a world is its own DIRECT client, so its result is a pure function of what is
added, in which order, and the draws from ``rng`` (no global state, no module-level RNG).
Drop positions and orientations are the only random draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet

from clutterkit.synth.bodies import (
    Capsule,
    Container,
    RigidBody,
    ShapeCache,
    make_box_container,
    quat_from_matrix,
    random_rotation,
    rotation_z_to,
)

__all__ = ["Capsule", "Container", "RigidBody", "ShapeCache", "SettleOptions", "SettleResult",
           "World", "drop_and_settle", "make_box_container", "random_rotation", "FALLEN_Z"]

FALLEN_Z = -0.05  # a body this far below the floor top has left the container for good


@dataclass
class SettleOptions:
    """How bodies are dropped and when a pile counts as settled.

    Bodies fall in waves of ``bodies_per_wave``, stacked from ``drop_height`` m above the
    pile top (or the wall top, while there are walls), bounding spheres ``wave_spacing`` m
    apart, at uniform x, y inside the drop area (shrunk by ``spawn_margin`` m, plus half the
    body's bounding radius while there are walls) with a uniform random orientation;
    ``steps_per_wave`` steps run before the next wave (the seed empties a box of cucumbers
    one at a time, 000 §2.2). Settling: see the module doc. ``remove_walls``: take the walls
    away after settling and settle again (piles that spread out on a tray).
    """

    time_step: float = field(default=1.0 / 240.0, metadata={"min": 1e-5, "max": 0.1})
    """Simulation step, seconds."""
    bodies_per_wave: int = field(default=4, metadata={"min": 1})
    """Bodies dropped together."""
    steps_per_wave: int = field(default=60, metadata={"min": 0})
    """Steps between two waves."""
    max_settle_steps: int = field(default=1200, metadata={"min": 0})
    """Most steps of one settling phase."""
    drop_height: float = field(default=0.06, metadata={"min": 0.0})
    """Height of the lowest drop above the pile top or wall top, metres."""
    wave_spacing: float = field(default=0.01, metadata={"min": 0.0})
    """Gap between the bounding spheres of bodies stacked in one wave, metres."""
    spawn_margin: float = field(default=0.03, metadata={"min": 0.0})
    """Drop points keep this far from the drop area's edge, metres."""
    settle_speed: float = field(default=0.005, metadata={"min": 0.0})
    """A body rests below this net linear speed (displacement between checks / time), m/s ..."""
    settle_spin: float = field(default=0.05, metadata={"min": 0.0})
    """... and below this net angular speed (rotation between checks / time), rad/s."""
    check_every: int = field(default=10, metadata={"min": 1})
    """Steps between two rest checks."""
    rest_checks: int = field(default=2, metadata={"min": 1})
    """Checks in a row below both speeds before a body counts as resting."""
    remove_walls: bool = False
    """Remove the container's walls after settling and settle again."""
    solver_iterations: int = field(default=30, metadata={"min": 1})
    """pybullet constraint-solver iterations per step."""
    compound: bool = True
    """A body of several convex pieces is one rigid body with one compound shape (Bullet's
    btCompoundShape, from an OBJ of the pieces); False: one fixed link per piece on a
    multibody (the older, slower way: the solver carries every link; ``python
    benchmarks/synth_ycb.py --set physics.compound=false`` measures it alone)."""


@dataclass
class SettleResult:
    """Settled state. ``poses``: 4×4 mesh-to-world per body; ``inside``: resting inside the
    container footprint (centre of mass within the inner area, above the floor);
    ``settled``: every settling phase ended with all bodies resting; ``steps``: simulation
    steps taken."""

    poses: list[np.ndarray]
    inside: list[bool]
    settled: bool
    steps: int


def _pose_matrix(position: Sequence[float], quaternion: Sequence[float]) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = np.array(pybullet.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
    pose[:3, 3] = position
    return pose


class World:
    """One pybullet world (its own DIRECT client): static boxes and rigid bodies.

    ``options``: stepping, dropping and settling (:class:`SettleOptions`). ``shapes``: the
    worker's :class:`ShapeCache`, so a mesh's collision hulls are computed once per worker
    (bodies with a ``shape_key``); inside one world, bodies with the same key share one
    pybullet shape. Bodies are addressed by the handle :meth:`place`/:meth:`drop` return.
    Use as a context manager (or call :meth:`close`).
    """

    def __init__(self, options: SettleOptions | None = None, shapes: ShapeCache | None = None):
        self.options = options or SettleOptions()
        self.shapes = shapes if shapes is not None else ShapeCache()
        self.client = pybullet.connect(pybullet.DIRECT)
        self.steps = 0
        self.container: Container | None = None
        self._walls: list[int] = []
        self._coms: dict[int, np.ndarray] = {}  # handle → centre of mass in the mesh frame
        self._extents: dict[int, float] = {}  # handle → bounding radius about the COM
        self._shape_ids: dict = {}  # shape key → pybullet collision shape(s) of this client
        pybullet.setGravity(0, 0, -9.81, physicsClientId=self.client)
        pybullet.setPhysicsEngineParameter(fixedTimeStep=self.options.time_step,
                                           numSolverIterations=self.options.solver_iterations,
                                           deterministicOverlappingPairs=1,
                                           physicsClientId=self.client)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Disconnect the pybullet client (the world cannot be used afterwards)."""
        if self.client is not None:
            pybullet.disconnect(physicsClientId=self.client)
            self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ building
    @property
    def bodies(self) -> list[int]:
        """Handles of the bodies in the world, in the order they were added."""
        return list(self._coms)

    def add_container(self, container: Container) -> None:
        """Add ``container``'s floor and walls as static boxes (friction 0.7)."""
        boxes = self.add_static_boxes(container.boxes)
        self._walls.extend(boxes[k] for k in container.walls)
        self.container = container

    def add_static_boxes(self, boxes: Sequence[tuple[np.ndarray, np.ndarray]],
                         offset: Sequence[float] = (0.0, 0.0, 0.0),
                         friction: float = 0.7) -> list[int]:
        """Add static boxes (half extents (3,), centre (3,), metres, world frame) shifted by
        ``offset`` (3,) metres, each with ``friction``; returns their pybullet ids. Unlike
        :meth:`add_container` they are not the container, so :meth:`remove_walls` leaves
        them (the grasping world's trays)."""
        ids = []
        c = self.client
        for half, centre in boxes:
            shape = pybullet.createCollisionShape(pybullet.GEOM_BOX,
                                                  halfExtents=np.asarray(half, float).tolist(),
                                                  physicsClientId=c)
            box = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                           basePosition=np.add(centre, offset).tolist(),
                                           physicsClientId=c)
            pybullet.changeDynamics(box, -1, lateralFriction=friction, physicsClientId=c)
            ids.append(box)
        return ids

    def remove_walls(self) -> None:
        """Take the container's walls away (the floor stays)."""
        for wall in self._walls:
            pybullet.removeBody(wall, physicsClientId=self.client)
        self._walls = []

    def _create(self, body: RigidBody) -> int:
        shape = self.shapes.get(body)
        c = self.client
        ids = self._shape_ids.get(body.shape_key) if body.shape_key is not None else None
        if ids is None:
            ids = self._create_shapes(shape)
            if body.shape_key is not None:
                self._shape_ids[body.shape_key] = ids
        mass = body.mass if body.mass is not None else body.density * float(shape.volumes.sum())
        if len(ids) == 1:
            handle = pybullet.createMultiBody(baseMass=float(mass), baseCollisionShapeIndex=ids[0],
                                              physicsClientId=c)
        else:  # convex pieces on fixed joints: one rigid, concave body
            masses = mass * shape.volumes / shape.volumes.sum()
            n = len(ids) - 1
            handle = pybullet.createMultiBody(
                baseMass=float(masses[0]), baseCollisionShapeIndex=ids[0],
                linkMasses=[float(m) for m in masses[1:]], linkCollisionShapeIndices=ids[1:],
                linkVisualShapeIndices=[-1] * n, linkPositions=[[0, 0, 0]] * n,
                linkOrientations=[[0, 0, 0, 1]] * n, linkInertialFramePositions=[[0, 0, 0]] * n,
                linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
                linkJointTypes=[pybullet.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
                physicsClientId=c)
        for link in range(-1, len(ids) - 1):
            pybullet.changeDynamics(handle, link, lateralFriction=body.friction,
                                    restitution=body.restitution,
                                    rollingFriction=body.rolling_friction,
                                    spinningFriction=body.rolling_friction,
                                    linearDamping=body.linear_damping,
                                    angularDamping=body.angular_damping,
                                    activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING,
                                    physicsClientId=c)
        self._coms[handle] = shape.com
        self._extents[handle] = shape.extent
        return handle

    def _create_shapes(self, shape) -> list[int]:
        """pybullet collision shapes of a prepared shape, centred on its centre of mass."""
        c, com = self.client, shape.com
        if shape.capsules:
            caps = shape.capsules
            return [pybullet.createCollisionShapeArray(
                shapeTypes=[pybullet.GEOM_CAPSULE] * len(caps),
                radii=[float(p.radius) for p in caps],
                lengths=[float(np.linalg.norm(np.subtract(p.p1, p.p0))) for p in caps],
                collisionFramePositions=[(p.center() - com).tolist() for p in caps],
                collisionFrameOrientations=[rotation_z_to(np.subtract(p.p1, p.p0)) for p in caps],
                physicsClientId=c)]
        if len(shape.hulls) > 1 and self.options.compound:
            return [pybullet.createCollisionShape(pybullet.GEOM_MESH,
                                                  fileName=self.shapes.obj_file(shape),
                                                  physicsClientId=c)]
        return [pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=(p - com).tolist(),
                                              physicsClientId=c) for p in shape.hulls]

    def _set_pose(self, handle: int, pose: np.ndarray) -> None:
        """Put the mesh frame of ``handle`` at the 4×4 ``pose`` (at rest)."""
        com_pose = np.asarray(pose, float).copy()
        com_pose[:3, 3] = com_pose[:3, :3] @ self._coms[handle] + com_pose[:3, 3]
        pybullet.resetBasePositionAndOrientation(handle, com_pose[:3, 3].tolist(),
                                                 quat_from_matrix(com_pose[:3, :3]),
                                                 physicsClientId=self.client)

    def place(self, body: RigidBody, pose: np.ndarray) -> int:
        """Add ``body`` with its mesh frame at the 4×4 mesh-to-world ``pose`` (metres), at
        rest; returns its handle. Nothing is stepped."""
        handle = self._create(body)
        self._set_pose(handle, pose)
        return handle

    def drop(self, bodies: Sequence[RigidBody], rng: np.random.Generator,
             area: tuple[float, float] | None = None) -> list[int]:
        """Drop ``bodies`` in waves (see :class:`SettleOptions`) over ``area`` (x, y inner
        size in metres centred on the origin; default the container's inner area), stepping
        ``steps_per_wave`` after each wave. Draws per body, in order: x, y of the drop
        point, then a uniform orientation. Returns the handles."""
        opt = self.options
        if area is None:
            if self.container is None:
                raise ValueError("World.drop: no container and no area to drop over")
            area = self.container.inner_size
        walls = bool(self._walls)
        wall_top = self.container.wall_height if (walls and self.container) else 0.0
        handles: list[int] = []
        for start in range(0, len(bodies), opt.bodies_per_wave):
            level = max(self.top(), wall_top) + opt.drop_height
            for body in bodies[start:start + opt.bodies_per_wave]:
                handle = self._create(body)
                extent = self._extents[handle]
                margin = opt.spawn_margin + (0.5 * extent if walls else 0.0)
                hx, hy = max(area[0] / 2 - margin, 0.0), max(area[1] / 2 - margin, 0.0)
                position = [rng.uniform(-hx, hx), rng.uniform(-hy, hy), level + extent]
                level += 2 * extent + opt.wave_spacing
                pybullet.resetBasePositionAndOrientation(
                    handle, position, quat_from_matrix(random_rotation(rng)),
                    physicsClientId=self.client)
                handles.append(handle)
            self.step(opt.steps_per_wave)
        return handles

    def remove(self, handle: int) -> None:
        """Take body ``handle`` out of the world."""
        pybullet.removeBody(handle, physicsClientId=self.client)
        del self._coms[handle], self._extents[handle]

    # ------------------------------------------------------------------ simulating
    def step(self, count: int = 1) -> None:
        """Advance the simulation ``count`` steps of ``options.time_step`` seconds."""
        for _ in range(count):
            pybullet.stepSimulation(physicsClientId=self.client)
        self.steps += count

    def settle(self, max_steps: int | None = None) -> tuple[bool, int]:
        """Step until every body rests (module doc), at most ``max_steps`` (default
        ``options.max_settle_steps``); returns (settled, steps taken)."""
        opt = self.options
        cap = opt.max_settle_steps if max_steps is None else max_steps
        quiet = dict.fromkeys(self._coms, 0)
        last = {h: self._base_state(h) for h in quiet}
        seconds = opt.check_every * opt.time_step
        taken = 0
        while taken < cap:
            self.step(opt.check_every)
            taken += opt.check_every
            for handle in quiet:
                now = self._base_state(handle)
                quiet[handle] = quiet[handle] + 1 if self._resting(last[handle], now,
                                                                   seconds) else 0
                last[handle] = now
            if all(n >= opt.rest_checks for n in quiet.values()):
                return True, taken
        return False, taken

    def _base_state(self, handle: int) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass (3,) and xyzw quaternion (4,) of body ``handle``."""
        position, quaternion = pybullet.getBasePositionAndOrientation(handle,
                                                                      physicsClientId=self.client)
        return np.asarray(position), np.asarray(quaternion)

    def _resting(self, before: tuple[np.ndarray, np.ndarray],
                 after: tuple[np.ndarray, np.ndarray], seconds: float) -> bool:
        """Whether a body that went from state ``before`` to ``after`` (see
        :meth:`_base_state`) in ``seconds`` rests (module doc)."""
        if after[0][2] < FALLEN_Z:
            return True  # fell off the container: it keeps falling and no longer counts
        angle = 2.0 * np.arccos(min(1.0, abs(float(before[1] @ after[1]))))
        speed = float(np.linalg.norm(after[0] - before[0])) / seconds
        return bool(speed < self.options.settle_speed and angle / seconds < self.options.settle_spin)

    def push(self, handle: int, direction: Sequence[float], distance: float,
             speed: float = 0.1, max_steps: int | None = None) -> float:
        """Push body ``handle`` along the horizontal ``direction`` (x, y; normalised here) by
        ``distance`` metres at ``speed`` m/s, as a pusher would: each step its horizontal
        velocity is set to ``speed`` along ``direction`` (vertical velocity and spin stay
        free), until its centre of mass has moved ``distance`` along ``direction`` or
        ``max_steps`` pass (default: twice the steps the distance needs). The body is left
        at rest horizontally. Returns the distance moved along ``direction``, metres (less
        than asked when something blocks it)."""
        d = np.asarray(direction, float)[:2]
        norm = float(np.linalg.norm(d))
        if norm < 1e-12 or distance <= 0 or speed <= 0:
            raise ValueError("World.push: needs a non-zero direction, distance > 0, speed > 0")
        d = d / norm
        c = self.client
        if max_steps is None:
            max_steps = 2 * int(np.ceil(distance / (speed * self.options.time_step)))
        start = np.array(pybullet.getBasePositionAndOrientation(handle, physicsClientId=c)[0])
        moved = 0.0
        for _ in range(max_steps):
            remaining = distance - moved
            if remaining <= 1e-5:
                break
            v, w = pybullet.getBaseVelocity(handle, physicsClientId=c)
            # never overshoot: the last step's speed covers only what is left
            s = min(speed, remaining / self.options.time_step)
            pybullet.resetBaseVelocity(handle, [s * d[0], s * d[1], v[2]], w, physicsClientId=c)
            self.step()
            now = np.array(pybullet.getBasePositionAndOrientation(handle, physicsClientId=c)[0])
            moved = float((now - start)[:2] @ d)
        v, w = pybullet.getBaseVelocity(handle, physicsClientId=c)
        pybullet.resetBaseVelocity(handle, [0.0, 0.0, v[2]], w, physicsClientId=c)
        return moved

    def gather(self, handles: Sequence[int], centre: Sequence[float] = (0.0, 0.0),
               speed: float = 0.25, steps: int = 150) -> None:
        """Push the bodies ``handles`` together towards the horizontal point ``centre`` for
        ``steps`` steps: each step every body's horizontal velocity points at ``centre`` with
        speed min(``speed``, 8 · its distance) m/s (the packing of seed 001 §4.4.2)."""
        c = self.client
        target = np.asarray(centre, float)[:2]
        for _ in range(steps):
            for handle in handles:
                (x, y, _z), _q = pybullet.getBasePositionAndOrientation(handle, physicsClientId=c)
                v, w = pybullet.getBaseVelocity(handle, physicsClientId=c)
                d = target - (x, y)
                n = float(np.linalg.norm(d))
                if n > 1e-3:
                    d = d / n * min(speed, n * 8)
                    pybullet.resetBaseVelocity(handle, [d[0], d[1], v[2]], w, physicsClientId=c)
            self.step()

    # ------------------------------------------------------------------ reading
    def pose(self, handle: int) -> np.ndarray:
        """4×4 mesh-to-world pose of body ``handle`` (metres)."""
        position, quaternion = pybullet.getBasePositionAndOrientation(handle,
                                                                      physicsClientId=self.client)
        pose = _pose_matrix(position, quaternion)
        pose[:3, 3] -= pose[:3, :3] @ self._coms[handle]
        return pose

    def poses(self, handles: Sequence[int] | None = None) -> list[np.ndarray]:
        """Poses (see :meth:`pose`) of ``handles`` (default: every body, in add order)."""
        return [self.pose(h) for h in (self.bodies if handles is None else handles)]

    def centre_of_mass(self, handle: int) -> np.ndarray:
        """World position (3,) of body ``handle``'s centre of mass, metres."""
        return np.array(pybullet.getBasePositionAndOrientation(
            handle, physicsClientId=self.client)[0])

    def z_range(self, handle: int) -> tuple[float, float]:
        """Lowest and highest z of body ``handle``'s bounding box (every link), metres."""
        c = self.client
        boxes = [pybullet.getAABB(handle, link, physicsClientId=c)
                 for link in range(-1, pybullet.getNumJoints(handle, physicsClientId=c))]
        return min(b[0][2] for b in boxes), max(b[1][2] for b in boxes)

    def top(self) -> float:
        """Highest z of any body's bounding box (0 = floor top when there are none)."""
        return max([0.0, *(self.z_range(h)[1] for h in self._coms)])


def drop_and_settle(bodies: Sequence[RigidBody], container: Container,
                    rng: np.random.Generator, options: SettleOptions | None = None,
                    shapes: ShapeCache | None = None) -> SettleResult:
    """Drop ``bodies`` into ``container`` in waves and simulate until the pile rests (then,
    with ``options.remove_walls``, without the walls until it rests again).

    Random draws (from ``rng`` only): per body, x and y of the drop point and a uniform
    orientation. Returns the settled mesh-to-world poses (4×4, metres) — see
    :class:`SettleResult`.
    """
    opt = options or SettleOptions()
    with World(opt, shapes) as world:
        world.add_container(container)
        handles = world.drop(bodies, rng)
        settled, _ = world.settle()
        if opt.remove_walls and container.walls:
            world.remove_walls()
            settled = world.settle()[0] and settled
        inside = []
        for handle in handles:
            com = world.centre_of_mass(handle)
            inside.append(bool(container.contains_xy(com[None])[0] and com[2] > -0.001))
        return SettleResult(poses=world.poses(handles), inside=inside, settled=settled,
                            steps=world.steps)
