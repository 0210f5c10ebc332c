"""Antipodal top-down grasp candidates on an object's collision geometry, tested in pybullet.

A candidate is a top-down parallel-jaw grasp: tool point ``centre`` (3,) world metres, ``yaw``
(rad about z; the jaws close along (−sin yaw, cos yaw)) and ``width`` (m, contact to
contact). Candidates come from rays cast against the world's collision shapes
(``pybullet.rayTestBatch``): a vertical ray finds the object's top at a sample point, two
horizontal rays along the closing axis at the grasp height find the contacts; a pair is
antipodal when both surface normals lie within ``cone_deg`` of the closing axis (a friction
cone), the width fits the opening with ``clearance`` to spare, and vertical rays where the
open fingers come down hit nothing above the fingertips. A candidate whose jaws or finger
paths first meet *another* body is kept with ``collides`` set (seed Algorithm 4 pushes then).

Testing (Jacquard's idea, labels from simulated trials): the object alone on a table at its
pose, the gripper comes down, closes, lifts ``lift`` m and shakes; the grasp is a label when
both fingers still touch the object and it rose with them.

Labelling a whole rendered scene (:func:`scene_grasps`, what ``synth ycb --set
grasps.enabled=true`` and ``synth sim`` run): per object, sample points among its visible
pixels (:func:`pixel_points`), cast the candidates in a world holding every object at its
settled pose (so jaws that would hit a neighbour are found), then test the best
non-colliding ones on the object alone (:func:`label_grasps`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet

from clutterkit.camera import back_project, camera_to_world
from clutterkit.grasp.rects import GraspCandidate
from clutterkit.synth.gripper import Gripper, GripperConfig
from clutterkit.synth.physics import RigidBody, ShapeCache, World, make_box_container


@dataclass
class LabelConfig:
    """How candidates are sampled and tested."""

    samples: int = field(default=40, metadata={"min": 1})
    """Sample points on the object (from its visible pixels, or its footprint)."""
    yaws: int = field(default=12, metadata={"min": 1})
    """Closing directions tried per point, evenly over 180°."""
    cone_deg: float = field(default=30.0, metadata={"min": 0.0, "max": 90.0})
    """Friction cone: most angle between a contact normal and the closing axis."""
    clearance: float = field(default=0.012, metadata={"min": 0.0})
    """Opening left over the width, metres."""
    grasp_depth: float = field(default=0.02, metadata={"min": 0.0})
    """Grasp height below the object's top at the point, metres."""
    lift: float = field(default=0.15, metadata={"min": 0.0})
    """Lift height of a test, metres."""
    shake: float = field(default=0.03, metadata={"min": 0.0})
    """Shake amplitude of a test, metres."""
    tests: int = field(default=6, metadata={"min": 1})
    """Most candidates tested per choice (best score first)."""


def _rays(client: int, starts: np.ndarray, ends: np.ndarray) -> list:
    out = []
    for k in range(0, len(starts), 8000):  # pybullet's batch limit
        out += pybullet.rayTestBatch(starts[k:k + 8000].tolist(), ends[k:k + 8000].tolist(),
                                     physicsClientId=client)
    return out


def grasp_candidates(client: int, body: int, points_xy: np.ndarray, com: np.ndarray,
                     gripper: GripperConfig, config: LabelConfig,
                     ignore: tuple[int, ...] = ()) -> list[GraspCandidate]:
    """Antipodal candidates on pybullet body ``body`` at the sample points ``points_xy``
    (P, 2) world metres (module doc), best ``score`` first. ``com`` (3,): the body's centre
    of mass (candidates far from it score lower). Bodies in ``ignore`` (the gripper) do not
    count as obstacles."""
    top, high = 0.6, 0.6
    pts = np.asarray(points_xy, float).reshape(-1, 2)
    down = _rays(client, np.c_[pts, np.full(len(pts), top)], np.c_[pts, np.full(len(pts), -0.01)])
    tops = [(p, hit[3][2]) for p, hit in zip(pts, down, strict=True) if hit[0] == body]
    if not tops:
        return []
    yaws = np.arange(config.yaws) * np.pi / config.yaws
    half = gripper.max_opening / 2
    cos_cone = np.cos(np.radians(config.cone_deg))
    out: list[GraspCandidate] = []
    for (x, y), z_top in tops:
        z = max(z_top - config.grasp_depth, gripper.tip_offset + 0.002)
        c = np.array([x, y, z])
        axes = np.stack([-np.sin(yaws), np.cos(yaws), np.zeros_like(yaws)], 1)
        starts = np.concatenate([c + axes * half, c - axes * half])
        hits = _rays(client, starts, np.tile(c, (2 * len(yaws), 1)))
        # finger columns: from above down to the fingertips, at the open finger positions
        col = half + gripper.finger_thickness / 2
        feet = np.concatenate([c + axes * col, c - axes * col])
        feet[:, 2] = z - gripper.tip_offset
        heads = feet.copy()
        heads[:, 2] = high
        columns = _rays(client, heads, feet)
        n = len(yaws)
        for k in range(n):
            a, b = hits[k], hits[n + k]
            if a[0] < 0 or b[0] < 0:
                continue
            blocked = [h[0] for h in (a, b, columns[k], columns[n + k])
                       if h[0] >= 0 and h[0] != body and h[0] not in ignore]
            if (columns[k][0] == body) or (columns[n + k][0] == body):
                continue  # a finger would land on the object itself: too wide here
            if a[0] != body or b[0] != body:
                if not blocked:
                    continue
                out.append(GraspCandidate(c, float(yaws[k]), 0.0, -1.0, collides=True))
                continue
            p1, p2 = np.array(a[3]), np.array(b[3])
            n1, n2 = np.array(a[4]), np.array(b[4])
            width = float((p1 - p2) @ axes[k])
            quality = min(float(n1 @ axes[k]), float(-(n2 @ axes[k])))
            if width <= 0 or width > gripper.max_opening - config.clearance or quality < cos_cone:
                continue
            middle = (p1 + p2) / 2
            centre = np.array([middle[0], middle[1], z])
            off = float(np.linalg.norm(centre[:2] - com[:2]))
            out.append(GraspCandidate(centre, float(yaws[k]), width, quality - 4.0 * off,
                                      collides=bool(blocked)))
    out.sort(key=lambda g: -g.score)
    return out


APPROACH = 0.12
"""Height above a grasp from which the open jaws come down onto it, metres."""


def execute_grasp(gripper: Gripper, grasp: GraspCandidate, approach: float = APPROACH,
                  clearance: float = 0.02) -> None:
    """Come down on ``grasp`` from ``approach`` m above, jaws open, and close: quickly to
    where the open jaws clear what is under them by ``clearance`` m, slowly (0.15 m/s) the
    rest (:meth:`Gripper.descend`)."""
    above = grasp.centre + [0.0, 0.0, approach]
    gripper.open(steps=10)
    gripper.move(above, yaw=grasp.yaw)
    gripper.descend(grasp.centre, grasp.yaw, clearance)
    gripper.close()


def test_grasp(body: RigidBody, pose: np.ndarray, grasp: GraspCandidate, shapes: ShapeCache,
               gripper_config: GripperConfig, config: LabelConfig) -> bool:
    """Test ``grasp`` on ``body`` alone on a table at 4×4 mesh-to-world ``pose`` (module
    doc): True when the object is still held, risen, after the lift and the shake."""
    with World(shapes=shapes) as world:
        world.add_container(make_box_container((1.0, 1.0), 0.0, floor_thickness=0.02))
        handle = world.place(body, pose)
        z0 = float(world.centre_of_mass(handle)[2])
        gripper = Gripper(world.client, world.step, world.options.time_step, gripper_config,
                          home=grasp.centre + [0.0, 0.0, APPROACH])
        gripper.teleport(grasp.centre + [0.0, 0.0, APPROACH], grasp.yaw)
        execute_grasp(gripper, grasp)
        up = grasp.centre + [0.0, 0.0, config.lift]
        gripper.move(up)
        axis = np.array([-np.sin(grasp.yaw), np.cos(grasp.yaw), 0.0])
        for direction in (axis, -axis, np.array([1.0, 0, 0]), np.array([-1.0, 0, 0])):
            gripper.move(up + config.shake * direction, speed=0.5)
        gripper.move(up, speed=0.5)
        risen = float(world.centre_of_mass(handle)[2]) > z0 + 0.5 * config.lift
        return bool(risen and gripper.holds(handle))


def label_grasps(body: RigidBody, pose: np.ndarray, candidates: list[GraspCandidate],
                 shapes: ShapeCache, gripper_config: GripperConfig,
                 config: LabelConfig, limit: int | None = None) -> list[GraspCandidate]:
    """The candidates (tested in order, at most ``config.tests``, colliding ones skipped)
    that pass :func:`test_grasp`: the simulated grasp labels, best first; with ``limit``
    testing stops once that many passed (the gt grasper needs only the one it tries)."""
    labels = []
    for grasp in [g for g in candidates if not g.collides][: config.tests]:
        if limit is not None and len(labels) >= limit:
            break
        if test_grasp(body, pose, grasp, shapes, gripper_config, config):
            labels.append(grasp)
    return labels


def pixel_points(mask: np.ndarray, depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray,
                 count: int, rng: np.random.Generator) -> np.ndarray:
    """World x, y (P, 2) metres of up to ``count`` pixels of ``mask`` (H, W bool), drawn
    from ``rng`` without replacement (all of them when fewer), back-projected with ``depth``
    (H, W float metres along the optical axis) through 3×3 intrinsics ``K`` and the 4×4
    ``cam_to_world`` (OpenCV camera frame, OpenCV pixel centres). Pixels with no depth
    reading are skipped."""
    v, u = np.nonzero(mask & (depth > 0))
    if len(u) > count:
        pick = np.sort(rng.choice(len(u), count, replace=False))
        u, v = u[pick], v[pick]
    d = depth[v, u].astype(float)
    return camera_to_world(back_project(u, v, d, K), cam_to_world)[:, :2]


def scene_grasps(bodies: list[RigidBody], poses: list[np.ndarray], masks: list[np.ndarray],
                 depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray,
                 shapes: ShapeCache, gripper: GripperConfig, config: LabelConfig,
                 rng: np.random.Generator) -> list[list[GraspCandidate]]:
    """The successful grasps (best first) of every object of a rendered, settled scene.

    ``bodies[k]`` rests at 4×4 mesh-to-world ``poses[k]`` (metres, table frame, table top
    z = 0) and shows the visible pixels ``masks[k]`` (H, W bool) in the camera image whose
    ``depth`` (H, W float metres), ``K`` and ``cam_to_world`` are given (see
    :func:`pixel_points`). The candidates are cast in one world holding every body on a
    table (:func:`grasp_candidates`), then tested one object at a time
    (:func:`label_grasps`). An object with no visible pixel gets ``[]``. Draws from
    ``rng``: each object's sample points, in object order.
    """
    points = [pixel_points(m, depth, K, cam_to_world, config.samples, rng) if m.any()
              else np.zeros((0, 2)) for m in masks]
    with World(shapes=shapes) as world:
        world.add_container(make_box_container((1.6, 1.6), 0.0, floor_thickness=0.02))
        handles = [world.place(b, p) for b, p in zip(bodies, poses, strict=True)]
        candidates = [grasp_candidates(world.client, h, pts, world.centre_of_mass(h), gripper,
                                       config) if len(pts) else []
                      for h, pts in zip(handles, points, strict=True)]
    return [label_grasps(b, p, c, shapes, gripper, config) if c else []
            for b, p, c in zip(bodies, poses, candidates, strict=True)]
