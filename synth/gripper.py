"""A floating parallel-jaw gripper in pybullet, driven by a constraint and finger motors.

The gripper is one multibody: a palm (base) and two box fingers on prismatic joints that
close along the palm's y axis. A fixed constraint to the world carries the palm (moved a
little every step, so it follows straight-line trajectories and pushes what is in its way
with at most ``max_force`` newtons); the fingers are position-controlled with at most
``grip_force`` newtons each, so a grasp holds only by contact friction. No robot arm: the
thesis's UR5e only carries the gripper, and its reach is not what the experiments test.

Frames: world z up, metres. A gripper pose is its *tool point* (between the fingertips,
``tip_offset`` above their lower ends) and a yaw about world z; the fingers close along
(−sin yaw, cos yaw). ``opening`` is the distance between the fingers' inner faces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet


@dataclass
class GripperConfig:
    """Size, strength and speeds of the gripper (metres, newtons, m/s)."""

    max_opening: float = field(default=0.10, metadata={"min": 0.01})
    """Widest distance between the finger faces."""
    finger_length: float = field(default=0.06, metadata={"min": 0.01})
    """Finger length below the palm."""
    finger_thickness: float = field(default=0.012, metadata={"min": 0.002})
    """Finger thickness along the closing axis."""
    finger_width: float = field(default=0.02, metadata={"min": 0.002})
    """Finger width across the closing axis (the jaw size)."""
    tip_offset: float = field(default=0.008, metadata={"min": 0.0})
    """Height of the tool point above the fingertips."""
    grip_force: float = field(default=40.0, metadata={"min": 0.0})
    """Most force per finger motor."""
    max_force: float = field(default=400.0, metadata={"min": 0.0})
    """Most force of the constraint carrying the palm."""
    speed: float = field(default=0.3, metadata={"min": 0.01})
    """Travel speed."""
    friction: float = field(default=1.0, metadata={"min": 0.0})
    """Finger pad friction coefficient."""


PALM_HALF = (0.015, 0.075, 0.01)


def yaw_quaternion(yaw: float) -> list[float]:
    """Quaternion (x, y, z, w) of a rotation by ``yaw`` rad about world z."""
    return [0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))]


class Gripper:
    """The gripper in pybullet client ``client``, parked at ``home`` (tool point, metres).

    Every motion steps the simulation (``time_step`` s a step) through ``step``, a callable
    that advances the world one step (so the world's step counter stays right).
    """

    def __init__(self, client: int, step, time_step: float, config: GripperConfig | None = None,
                 home: Sequence[float] = (0.0, 0.0, 0.45)):
        self.config = cfg = config or GripperConfig()
        self.client, self._step, self.dt = client, step, time_step
        c = client
        palm = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=PALM_HALF,
                                             physicsClientId=c)
        half = [cfg.finger_width / 2, cfg.finger_thickness / 2, cfg.finger_length / 2]
        finger = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half,
                                               physicsClientId=c)
        below = -PALM_HALF[2] - cfg.finger_length / 2
        t = cfg.finger_thickness / 2
        self._drop = PALM_HALF[2] + cfg.finger_length - cfg.tip_offset  # palm centre over tool
        self.body = pybullet.createMultiBody(
            baseMass=0.5, baseCollisionShapeIndex=palm, basePosition=self._palm(home, 0.0),
            linkMasses=[0.05, 0.05], linkCollisionShapeIndices=[finger, finger],
            linkVisualShapeIndices=[-1, -1], linkPositions=[[0, t, below], [0, -t, below]],
            linkOrientations=[[0, 0, 0, 1]] * 2, linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2, linkParentIndices=[0, 0],
            linkJointTypes=[pybullet.JOINT_PRISMATIC] * 2, linkJointAxis=[[0, 1, 0], [0, -1, 0]],
            physicsClientId=c)
        for link in (-1, 0, 1):
            pybullet.changeDynamics(self.body, link, lateralFriction=cfg.friction,
                                    spinningFriction=0.002, physicsClientId=c)
        for j in (0, 1):
            pybullet.changeDynamics(self.body, j, jointLowerLimit=0.0,
                                    jointUpperLimit=cfg.max_opening / 2, physicsClientId=c)
        self.position = np.asarray(home, float)
        self.yaw = 0.0
        self.constraint = pybullet.createConstraint(
            self.body, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
            self._palm(home, 0.0), physicsClientId=c)
        pybullet.changeConstraint(self.constraint, maxForce=cfg.max_force, physicsClientId=c)
        self._finger_target = 0.0
        self.set_opening(cfg.max_opening, wait=0)

    def _palm(self, tool: Sequence[float], yaw: float) -> list[float]:
        return [float(tool[0]), float(tool[1]), float(tool[2]) + self._drop]

    # ------------------------------------------------------------------ motion
    def _hold(self) -> None:
        pybullet.changeConstraint(self.constraint, self._palm(self.position, self.yaw),
                                  yaw_quaternion(self.yaw), maxForce=self.config.max_force,
                                  physicsClientId=self.client)

    def wait(self, steps: int) -> None:
        """Hold still for ``steps`` steps."""
        for _ in range(steps):
            self._hold()
            self._step()

    def move(self, target: Sequence[float], yaw: float | None = None,
             speed: float | None = None) -> None:
        """Move the tool point in a straight line to ``target`` (3,) at ``speed`` m/s
        (default the config's), turning to ``yaw`` on the way; then settle 10 steps."""
        goal = np.asarray(target, float)
        start, yaw0 = self.position.copy(), self.yaw
        yaw1 = yaw0 if yaw is None else float(yaw)
        speed = self.config.speed if speed is None else speed
        steps = max(1, int(np.ceil(np.linalg.norm(goal - start) / (speed * self.dt))))
        for i in range(1, steps + 1):
            f = i / steps
            self.position = start + f * (goal - start)
            self.yaw = yaw0 + f * (yaw1 - yaw0)
            self._hold()
            self._step()
        self.wait(10)

    def free_height(self, xy: Sequence[float], yaw: float, clearance: float) -> float:
        """Lowest tool height (m) at world ``xy`` (2,) and ``yaw`` (rad) at which the palm's
        and open fingers' footprint clears everything under it by ``clearance``: the
        highest hit of rays cast straight down over that footprint (5 × 3 points across the
        palm's length and width, from just under the fingertips' current height, so the
        gripper sees what lies below it), plus ``clearance`` and the tool point's
        ``tip_offset``; the table's own height when nothing is hit."""
        along = np.array([-np.sin(yaw), np.cos(yaw)])  # the closing axis = the palm's length
        across = np.array([along[1], -along[0]])
        half = max(PALM_HALF[1], self.config.max_opening / 2 + self.config.finger_thickness)
        points = [np.asarray(xy, float)[:2] + a * along + b * across
                  for a in np.linspace(-half, half, 5) for b in (-PALM_HALF[0], 0.0, PALM_HALF[0])]
        start = self.position[2] - self.config.tip_offset - 1e-3  # just under the fingertips
        starts = [[p[0], p[1], start] for p in points]
        ends = [[p[0], p[1], -0.05] for p in points]
        top = 0.0
        for hit in pybullet.rayTestBatch(starts, ends, physicsClientId=self.client):
            if hit[0] >= 0 and hit[0] != self.body:
                top = max(top, float(hit[3][2]))
        return top + clearance + self.config.tip_offset

    def descend(self, target: Sequence[float], yaw: float, clearance: float,
                speed: float = 0.15) -> None:
        """Come down onto ``target`` (3,): at travel speed to :meth:`free_height` over it
        (nothing to meet on the way), then at ``speed`` the rest."""
        goal = np.asarray(target, float)
        free = max(self.free_height(goal[:2], yaw, clearance), goal[2])
        if free < self.position[2]:
            self.move([goal[0], goal[1], free], yaw=yaw)
        self.move(goal, yaw=yaw, speed=speed)

    def teleport(self, target: Sequence[float], yaw: float = 0.0) -> None:
        """Put the tool point at ``target`` with ``yaw`` at once (nothing in between)."""
        self.position, self.yaw = np.asarray(target, float), float(yaw)
        pybullet.resetBasePositionAndOrientation(self.body, self._palm(target, yaw),
                                                 yaw_quaternion(yaw), physicsClientId=self.client)
        self._hold()

    def set_opening(self, opening: float, wait: int = 60) -> None:
        """Drive the fingers to ``opening`` metres apart (with at most ``grip_force``) and
        hold still ``wait`` steps."""
        q = float(np.clip(opening, 0.0, self.config.max_opening)) / 2
        self._finger_target = q
        for j in (0, 1):
            pybullet.setJointMotorControl2(self.body, j, pybullet.POSITION_CONTROL,
                                           targetPosition=q, force=self.config.grip_force,
                                           maxVelocity=0.2, physicsClientId=self.client)
        self.wait(wait)

    def close(self, steps: int = 90) -> None:
        """Close the fingers (until they stop on something) over ``steps`` steps."""
        self.set_opening(0.0, wait=steps)

    def open(self, steps: int = 60) -> None:
        """Open the fingers fully."""
        self.set_opening(self.config.max_opening, wait=steps)

    # ------------------------------------------------------------------ sensing
    def opening(self) -> float:
        """Current distance between the finger faces, metres."""
        q = [pybullet.getJointState(self.body, j, physicsClientId=self.client)[0] for j in (0, 1)]
        return float(sum(q))

    def holds(self, body: int) -> bool:
        """Both fingers touch ``body``."""
        c = self.client
        return all(pybullet.getContactPoints(self.body, body, linkIndexA=j, physicsClientId=c)
                   for j in (0, 1))

    def held(self, bodies: Sequence[int]) -> list[int]:
        """Which of ``bodies`` both fingers touch."""
        return [b for b in bodies if self.holds(b)]
