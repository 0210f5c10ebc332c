"""The cucumber 4D grab line from an instance mask (000_ab76e0d81fdef510.txt §2.7, Eq. 4–8).

Pixel stage (§2.7.1): minimum-area rectangle of the mask → affine transform (Eq. 4) of the
rectangle into an upright crop whose long symmetric axis runs along the crop's rows →
traverse the short symmetric axis (the crop's middle column) for the first and last mask
pixel → map both back with the inverse transform → midpoint (Eq. 5). This also covers bent
cucumbers, where the short axis meets the mask only over part of the rectangle (Fig. 5b).

Robot stage (§2.7.2): each point to the camera frame with its depth and the intrinsics
(Eq. 6), to the robot base with the hand-eye matrix (Eq. 7), and the rotation θ of the line
about the base z axis (Eq. 8). The gripper opens 10 mm wider than the grab line.

Conventions: pixels (u right, v down, pixel centres at integers, OpenCV); ``(u1, v1)`` is
the endpoint with the larger v (§2.7.2: the line always points to the image bottom);
``angle_deg`` is the image direction from point 2 to point 1 … stated in :class:`GrabLine`.
Depth in metres, 3-D points in metres, widths in pixels and millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from clutterkit.camera import back_project

GRIPPER_EXTRA_MM = 10.0  # §2.7.2: opening = grab-line width + 10 mm


@dataclass
class GrabLine:
    """A grab line in the image.

    ``p1``/``p2``: endpoints (u, v) in pixels, ``p1`` the one with the larger v; ``center``
    (u0, v0) their midpoint (Eq. 5); ``angle_deg``: direction of the line, degrees in
    [0, 180), counter-clockwise from +u as seen on screen (v up), i.e.
    ``atan2(v1 - v2, u2 - u1)`` folded into [0, 180); ``width_px``: |p1 − p2|;
    ``rect``: the mask's minimum-area rectangle ``[cx, cy, long, short, long_axis_deg]``
    (pixels; ``long_axis_deg`` in the same convention as ``angle_deg``); ``components``:
    connected components of the mask (> 1: the line was taken on the largest one).
    """

    p1: tuple[float, float]
    p2: tuple[float, float]
    center: tuple[float, float]
    angle_deg: float
    width_px: float
    rect: list[float]
    components: int = 1

    def to_dict(self) -> dict:
        return {"points": [list(map(float, self.p1)), list(map(float, self.p2))],
                "center": list(map(float, self.center)), "angle_deg": float(self.angle_deg),
                "width_px": float(self.width_px), "rect": [float(x) for x in self.rect],
                "components": int(self.components)}


@dataclass
class GrabLine3D:
    """The 4D grasp in the robot base frame: ``P1``, ``P2``, ``P0`` (metres, Eq. 7),
    ``theta_deg`` (Eq. 8), ``width_mm`` = |P1 − P2|, ``gripper_opening_mm`` = width + 10."""

    P1: np.ndarray
    P2: np.ndarray
    P0: np.ndarray
    theta_deg: float
    width_mm: float
    gripper_opening_mm: float = field(init=False)

    def __post_init__(self) -> None:
        self.gripper_opening_mm = float(self.width_mm + GRIPPER_EXTRA_MM)

    def to_dict(self) -> dict:
        return {"points_base": [self.P1.tolist(), self.P2.tolist()],
                "center_base": self.P0.tolist(), "theta_deg": float(self.theta_deg),
                "width_mm": float(self.width_mm),
                "gripper_opening_mm": float(self.gripper_opening_mm)}


def image_angle_deg(p1, p2) -> float:
    """Direction of the line p2 → p1 … as :attr:`GrabLine.angle_deg` (degrees in [0, 180))."""
    angle = np.degrees(np.arctan2(p1[1] - p2[1], p2[0] - p1[0]))
    return float(angle % 180.0)


def order_endpoints(a, b) -> tuple[tuple[float, float], tuple[float, float]]:
    """(p1, p2) with p1 the point of larger v (ties: smaller u first)."""
    a, b = (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))
    if a[1] > b[1] or (a[1] == b[1] and a[0] < b[0]):
        return a, b
    return b, a


def upright_affine(rect) -> tuple[np.ndarray, tuple[int, int]]:
    """Eq. 4: the 2×3 matrix M taking image pixels into an upright crop of ``rect``.

    ``rect`` is OpenCV's ``((cx, cy), (w, h), angle)``. In the crop the rectangle's long
    symmetric axis is a row (parallel to u') and its centre is the crop centre. Returns M
    and the crop size (width, height) in pixels.
    """
    (cx, cy), (w, h), angle = rect
    if w < h:  # make the first side the long one
        w, h, angle = h, w, angle + 90.0
    gamma = np.radians(-angle)  # rotate the long side onto +u'
    cos, sin = np.cos(gamma), np.sin(gamma)
    crop_w, crop_h = int(np.ceil(w)) + 3, int(np.ceil(h)) + 3
    tu = (crop_w - 1) / 2 - (cos * cx - sin * cy)
    tv = (crop_h - 1) / 2 - (sin * cx + cos * cy)
    M = np.array([[cos, -sin, tu], [sin, cos, tv]])
    return M, (crop_w, crop_h)


def grab_line_from_mask(mask: np.ndarray) -> GrabLine | None:
    """The seed's grab line of a bool/uint8 (H, W) mask, or None when the mask is empty.

    A mask split into several pieces is reported through ``components`` and handled on its
    largest piece (the line of a split mask is a report, not an error).
    """
    mask = np.asarray(mask).astype(np.uint8)
    if not mask.any():
        return None
    num, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    components = num - 1
    if components > 1:
        largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        mask = (labels == largest).astype(np.uint8)
    points = cv2.findNonZero(mask)
    rect = cv2.minAreaRect(points)
    (cx, cy), (w, h), angle = rect
    long_side, short_side = max(w, h), min(w, h)
    M, (crop_w, crop_h) = upright_affine(rect)
    # bilinear warp: the crop holds mask coverage in 0..1, so the traversal finds the
    # first and last mask pixel with sub-pixel edges (the 0.5 crossings)
    crop = cv2.warpAffine(mask.astype(np.float32), M, (crop_w, crop_h), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    middle = (crop_w - 1) / 2
    run = None
    # the short symmetric axis; if it falls into a gap (split or ragged mask), step outward
    for offset in (0, -1, 1, -2, 2, -3, 3):
        col = middle + offset
        if 0 <= col <= crop_w - 1:
            lo = int(np.floor(col))
            hi = min(lo + 1, crop_w - 1)
            f = col - lo
            profile = (1 - f) * crop[:, lo] + f * crop[:, hi]
            rows = np.nonzero(profile >= 0.5)[0]
            if len(rows):
                run = (col, _crossing(profile, rows[0], -1), _crossing(profile, rows[-1], 1))
                break
    if run is None:
        return None
    col, first, last = run
    ends_crop = np.array([[col, first, 1.0], [col, last, 1.0]])
    Minv = cv2.invertAffineTransform(M)
    ends = ends_crop @ Minv.T
    p1, p2 = order_endpoints(ends[0], ends[1])
    center = ((p1[0] + p2[0]) / 2, (p1[1] + p2[1]) / 2)
    long_dir = Minv[:, 0]  # image direction of the crop's +u' (the long axis)
    long_deg = float(np.degrees(np.arctan2(-long_dir[1], long_dir[0])) % 180.0)
    return GrabLine(p1=p1, p2=p2, center=center, angle_deg=image_angle_deg(p1, p2),
                    width_px=float(np.hypot(p1[0] - p2[0], p1[1] - p2[1])),
                    rect=[float(cx), float(cy), float(long_side), float(short_side), long_deg],
                    components=components)


def _crossing(profile: np.ndarray, row: int, step: int) -> float:
    """Sub-pixel position where ``profile`` crosses 0.5 between ``row`` (≥ 0.5) and
    ``row + step`` (< 0.5, or outside); each pixel value is taken at the pixel's centre."""
    nxt = row + step
    inside = float(profile[row])
    outside = float(profile[nxt]) if 0 <= nxt < len(profile) else 0.0
    if inside - outside < 1e-9:
        return row + 0.5 * step
    return row + step * (inside - 0.5) / (inside - outside)


def pixel_to_camera(u: float, v: float, z: float, K: np.ndarray) -> np.ndarray:
    """Eq. 6: pixel (u, v) at depth ``z`` metres → (x_c, y_c, z_c) metres, OpenCV frame."""
    return back_project(u, v, z, np.asarray(K, float))[0]


def camera_to_base(point_c: np.ndarray, cam_to_base: np.ndarray) -> np.ndarray:
    """Eq. 7: a camera-frame point (metres) → robot base frame with M_b = [R T; 0 1]."""
    Mb = np.asarray(cam_to_base, float)
    return Mb[:3, :3] @ np.asarray(point_c, float) + Mb[:3, 3]


def theta_deg(P1: np.ndarray, P2: np.ndarray) -> float:
    """Eq. 8: θ = arctan((y_b2 − y_b1) / (x_b2 − x_b1)) in degrees, in (−90, 90]."""
    dx, dy = float(P2[0] - P1[0]), float(P2[1] - P1[1])
    if abs(dx) < 1e-12:
        return 90.0
    return float(np.degrees(np.arctan(dy / dx)))


def depth_near(depth: np.ndarray, mask: np.ndarray | None, u: float, v: float,
               radius: int = 3) -> float:
    """Median valid depth (metres) within ``radius`` px of (u, v), inside ``mask`` if given;
    0.0 when there is none. Endpoints lie on the silhouette, where a single pixel may miss."""
    h, w = depth.shape
    x0, x1 = max(int(round(u)) - radius, 0), min(int(round(u)) + radius + 1, w)
    y0, y1 = max(int(round(v)) - radius, 0), min(int(round(v)) + radius + 1, h)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    window = depth[y0:y1, x0:x1]
    valid = window > 0
    if mask is not None:
        valid &= np.asarray(mask[y0:y1, x0:x1], bool)
    return float(np.median(window[valid])) if valid.any() else 0.0


def grab_line_3d(line: GrabLine, depth: np.ndarray, K: np.ndarray, cam_to_base: np.ndarray,
                 mask: np.ndarray | None = None) -> GrabLine3D | None:
    """Eq. 6–8 for a grab line: endpoints and centre in the base frame, θ, widths.

    ``depth``: float (H, W) metres (0 = missing). Each point's z is the median valid depth
    near it (inside ``mask`` when given), falling back to the centre's; None when even the
    centre has no depth.
    """
    z0 = depth_near(depth, mask, *line.center)
    if z0 <= 0:
        return None
    z1 = depth_near(depth, mask, *line.p1) or z0
    z2 = depth_near(depth, mask, *line.p2) or z0
    P1 = camera_to_base(pixel_to_camera(*line.p1, z1, K), cam_to_base)
    P2 = camera_to_base(pixel_to_camera(*line.p2, z2, K), cam_to_base)
    P0 = camera_to_base(pixel_to_camera(*line.center, z0, K), cam_to_base)
    return GrabLine3D(P1=P1, P2=P2, P0=P0, theta_deg=theta_deg(P1, P2),
                      width_mm=float(np.linalg.norm(P1 - P2) * 1000.0))
