"""The pinhole camera: the one home of its convention, projection and back-projection.

Convention (OpenCV's): the camera frame has x right, y down and z forward (along the optical
axis), in metres; a pose ``cam_to_world`` is the 4×4 float64 matrix taking camera-frame
points to the world. Pixel ``(u, v)`` is column ``u``, row ``v``, and integer coordinates
are pixel *centres*: pixel (0, 0) is centred at (0, 0), so the principal point of a centred
camera is ``((W − 1) / 2, (H − 1) / 2)``. The intrinsics matrix is
``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (pixels). A camera-frame point ``(x, y, z)``
projects to ``(x / z · fx + cx, y / z · fy + cy)``; pixel ``(u, v)`` at depth ``d`` (metres
along the optical axis, not along the ray) back-projects to ``((u − cx) / fx · d,
(v − cy) / fy · d, d)``. Every generator, the grasp geometry and the grasping world use these
functions, so the formula is written here alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass
class PinholeCamera:
    """A pinhole camera's image size and intrinsics (pixels, OpenCV pixel centres).

    ``cx``/``cy`` None: the image centre ``(width − 1) / 2``, ``(height − 1) / 2`` (pixel
    (0, 0) is the centre of the top-left pixel). Generators' camera configs extend this
    class with where the camera goes.
    """

    width: int = field(default=640, metadata={"min": 8, "max": 8192})
    """Image width in pixels (at most 8192)."""
    height: int = field(default=480, metadata={"min": 8, "max": 8192})
    """Image height in pixels (at most 8192)."""
    fx: float = field(default=615.0, metadata={"min": 1e-3})
    """Focal length along x in pixels (RealSense D435 colour at 640×480 ≈ 615)."""
    fy: float = field(default=615.0, metadata={"min": 1e-3})
    """Focal length along y in pixels."""
    cx: float | None = None
    """Principal point x in pixels; None: (width − 1) / 2."""
    cy: float | None = None
    """Principal point y in pixels; None: (height − 1) / 2."""

    def intrinsics(self) -> np.ndarray:
        """The 3×3 pinhole matrix K (float64, pixels)."""
        cx = (self.width - 1) / 2 if self.cx is None else self.cx
        cy = (self.height - 1) / 2 if self.cy is None else self.cy
        return np.array([[self.fx, 0.0, cx], [0.0, self.fy, cy], [0.0, 0.0, 1.0]])


def world_to_camera(points: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """World points (N, 3) metres → the camera frame (N, 3) of 4×4 pose ``cam_to_world``."""
    world_to_cam = np.linalg.inv(cam_to_world)
    return np.asarray(points, np.float64) @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]


def camera_to_world(points: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) metres → the world (N, 3)."""
    return np.asarray(points, np.float64) @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) metres → pixels (N, 2) float64 ``[u, v]`` through 3×3
    ``K``. A point within 1e-9 m of the camera plane is taken at z = 1e-9 (no division by
    zero; its pixel lies far outside the image)."""
    points = np.asarray(points, np.float64)
    z = points[:, 2:3]
    z = np.where(np.abs(z) < 1e-9, 1e-9, z)
    return points[:, :2] / z * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def back_project(u: np.ndarray, v: np.ndarray, depth: np.ndarray | float,
                 K: np.ndarray) -> np.ndarray:
    """Pixels (``u``, ``v``) (N,) with ``depth`` (N,) or one value, metres along the optical
    axis → camera-frame points (N, 3) metres. ``depth`` 1 gives each pixel's ray direction
    (z = 1)."""
    u, v = np.atleast_1d(np.asarray(u, np.float64)), np.atleast_1d(np.asarray(v, np.float64))
    d = np.broadcast_to(np.asarray(depth, np.float64), u.shape)
    return np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], 1)


def intrinsic_values(K: np.ndarray) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` of 3×3 ``K``, pixels."""
    return K[0, 0], K[1, 1], K[0, 2], K[1, 2]


def pixels_at_depth(length_m: float, depth_m: float, K: np.ndarray | float) -> float:
    """How many pixels a length of ``length_m`` metres spans along x, square to the optical
    axis at depth ``depth_m`` metres. ``K``: the 3×3 intrinsics, or ``fx`` (pixels) alone."""
    fx = K if np.ndim(K) == 0 else K[0, 0]
    return length_m * fx / depth_m


def look_at(eye: Sequence[float], target: Sequence[float],
            up: Sequence[float] = (0.0, 1.0, 0.0)) -> np.ndarray:
    """4×4 camera-to-world pose (OpenCV frame: z towards ``target``, y down ≈ −``up``)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(-up, z)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose
