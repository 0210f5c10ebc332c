"""Grasp rectangle geometry: corners, simulated top-down grasps as image rectangles and back,
and GR-ConvNet's pixel maps. Below ``evaluate`` (its rectangle metric), ``synth`` (the grasp
labels) and ``train`` (GR-ConvNet's samples and scoring), which all use it.

Rectangle convention, the project's one: ``[cx, cy, w, h, theta_deg]`` in image pixels (x right, y down, OpenCV pixel centres): ``w`` the opening
(contact to contact, projected at the grasp height), ``h`` the jaw size (finger width,
projected), ``theta_deg`` the angle of the finger-to-finger axis from the image x axis in
[0, 180), positive turning x towards +y.

Pixel maps (Kumra et al. 2020, GG-CNN's targets; ``../shared/notes/models.md`` §4), each
(H, W) float32: ``quality`` 1 in the middle third (along ``w``) of every rectangle, else 0;
``cos`` / ``sin`` of 2θ there (θ in radians, image convention above); ``width`` the
rectangle's ``w`` clipped to [0, ``max_width_px``] and divided by it. Later rectangles
overwrite earlier ones where they overlap.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from clutterkit.camera import (
    back_project,
    camera_to_world,
    pixels_at_depth,
    project,
    world_to_camera,
)


@dataclass
class GraspCandidate:
    """A top-down parallel-jaw grasp: tool point ``centre`` (3,) world metres, ``yaw`` rad
    about z (the jaws close along (−sin yaw, cos yaw)), ``width`` m (contact to contact),
    ``score`` (antipodal quality minus off-centre penalty, higher is better; 1 for a grasp
    read back from a rectangle), ``collides`` (a jaw or finger path meets another body first).
    Plain geometry, here rather than in :mod:`clutterkit.synth.grasp_labels` (which imports
    pybullet), so GR-ConvNet's training imports no physics."""

    centre: np.ndarray
    yaw: float
    width: float
    score: float
    collides: bool = False


def rect_corners(rect: Sequence[float]) -> np.ndarray:
    """The 4 corners (4, 2) float64 ``(x, y)`` of ``[cx, cy, w, h, theta_deg]``, in order.

    Corners go around the rectangle: ``c ∓ w/2·u ∓ h/2·v`` with ``u = (cos θ, sin θ)`` and
    ``v = (-sin θ, cos θ)`` (image coordinates, y down).
    """
    cx, cy, w, h, theta = (float(v) for v in rect[:5])
    t = math.radians(theta)
    u = np.array([math.cos(t), math.sin(t)]) * (w / 2.0)
    v = np.array([-math.sin(t), math.cos(t)]) * (h / 2.0)
    c = np.array([cx, cy])
    return np.stack([c - u - v, c + u - v, c + u + v, c - u + v])


MAX_WIDTH_PX = 112.0
"""Width normalisation of the width map at a 224-px input (GR-ConvNet's Cornell setting)."""


def grasp_rect(grasp: GraspCandidate, K: np.ndarray, cam_to_world: np.ndarray,
               jaw_size: float) -> list[float]:
    """The rectangle (module doc) of top-down ``grasp`` seen by a camera with 3×3 intrinsics
    ``K`` at 4×4 ``cam_to_world`` (OpenCV frame); ``jaw_size``: finger width in metres."""
    axis = np.array([-math.sin(grasp.yaw), math.cos(grasp.yaw), 0.0])
    ends = np.stack([grasp.centre - axis * grasp.width / 2, grasp.centre + axis * grasp.width / 2,
                     grasp.centre])
    cam = world_to_camera(ends, cam_to_world)
    uv = project(cam, K)
    d = uv[1] - uv[0]
    theta = math.degrees(math.atan2(d[1], d[0])) % 180.0
    h = pixels_at_depth(jaw_size, cam[2, 2], K)
    return [float(uv[2, 0]), float(uv[2, 1]), float(np.hypot(*d)), float(h), float(theta)]


def rect_record(rect: Sequence[float], digits: int = 3) -> list[float]:
    """``rect`` (module doc) as stored in JSON: each value rounded to ``digits`` decimals,
    the angle wrapped into [0, 180) after rounding (179.9996° is stored as 0.0)."""
    cx, cy, w, h, theta = (round(float(v), digits) for v in rect[:5])
    return [cx, cy, w, h, round(theta % 180.0, digits) % 180.0]


def rect_grasp(rect: Sequence[float], depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray,
               grasp_depth: float, min_height: float) -> GraspCandidate:
    """The top-down grasp of image ``rect`` on depth image ``depth`` (H, W metres along the
    optical axis): centre where the pixel ray meets the surface, lowered ``grasp_depth`` (not
    below ``min_height``); width and yaw from the rectangle's ends on that plane."""
    cx, cy, w, _h, theta = (float(v) for v in rect[:5])
    H, W = depth.shape
    u, v = int(round(min(max(cx, 0), W - 1))), int(round(min(max(cy, 0), H - 1)))
    d = float(depth[v, u]) or float(np.median(depth[depth > 0]))
    t = math.radians(theta)
    pix = np.array([[cx, cy], [cx - w / 2 * math.cos(t), cy - w / 2 * math.sin(t)],
                    [cx + w / 2 * math.cos(t), cy + w / 2 * math.sin(t)]])
    world = camera_to_world(back_project(pix[:, 0], pix[:, 1], d, K), cam_to_world)
    axis = world[2] - world[1]
    centre = world[0].copy()
    centre[2] = max(centre[2] - grasp_depth, min_height)
    yaw = math.atan2(-axis[0], axis[1])
    return GraspCandidate(centre, yaw, float(np.linalg.norm(axis[:2])), 1.0)


def grasp_maps(rects: Sequence[Sequence[float]], shape: tuple[int, int],
               max_width_px: float = MAX_WIDTH_PX) -> dict[str, np.ndarray]:
    """GR-ConvNet's target maps (module doc) of ``rects`` on an image of ``shape`` (H, W):
    ``{"quality", "cos", "sin", "width"}``, each (H, W) float32."""
    maps = {k: np.zeros(shape, np.float32) for k in ("quality", "cos", "sin", "width")}
    for rect in rects:
        cx, cy, w, h, theta = (float(v) for v in rect[:5])
        region = np.zeros(shape, np.uint8)
        corners = rect_corners([cx, cy, w / 3.0, h, theta])
        cv2.fillConvexPoly(region, np.round(corners).astype(np.int32), 1)
        inside = region.astype(bool)
        t = math.radians(theta)
        maps["quality"][inside] = 1.0
        maps["cos"][inside] = math.cos(2 * t)
        maps["sin"][inside] = math.sin(2 * t)
        maps["width"][inside] = min(max(w, 0.0), max_width_px) / max_width_px
    return maps
