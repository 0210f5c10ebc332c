"""Grasp rectangle geometry (clutterkit.grasp.rects): simulated grasps as image rectangles and
back, GR-ConvNet's pixel maps, stored rectangles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clutterkit.camera import look_at
from clutterkit.grasp.rects import (
    MAX_WIDTH_PX,
    GraspCandidate,
    grasp_maps,
    grasp_rect,
    rect_corners,
    rect_grasp,
    rect_record,
)

K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
CAM = look_at((0.0, 0.0, 0.75), (0.0, 0.0, 0.0))


def test_rect_follows_the_project_convention_and_round_trips():
    # jaws closing along world +x (yaw −90°): image u grows with x, so θ = 0
    grasp = GraspCandidate(np.array([0.05, 0.0, 0.03]), -math.pi / 2, 0.06, 1.0)
    rect = grasp_rect(grasp, K, CAM, jaw_size=0.02)
    depth = 0.72
    assert rect[0] == pytest.approx(159.5 + 300 * 0.05 / depth)
    assert rect[1] == pytest.approx(119.5)
    assert rect[2] == pytest.approx(300 * 0.06 / depth) and rect[3] == pytest.approx(300 * 0.02 / depth)
    assert rect[4] == pytest.approx(0.0, abs=1e-6) or rect[4] == pytest.approx(180.0)
    # jaws along world y: image v grows along −y, the axis is vertical in the image
    turned = grasp_rect(GraspCandidate(grasp.centre, 0.0, 0.06, 1.0), K, CAM, 0.02)
    assert turned[4] == pytest.approx(90.0)
    back = rect_grasp(rect, np.full((240, 320), depth, np.float32), K, CAM, grasp_depth=0.0,
                      min_height=0.0)
    assert back.centre == pytest.approx(grasp.centre, abs=1e-6)
    assert back.width == pytest.approx(0.06, rel=1e-6)
    assert abs(math.sin(back.yaw - grasp.yaw)) < 1e-6  # the same closing axis


def test_maps_fill_the_middle_third_with_angle_and_width():
    rect = [40.0, 30.0, 30.0, 9.0, 45.0]
    maps = grasp_maps([rect], (60, 80))
    q = maps["quality"]
    assert q[30, 40] == 1.0 and q[0, 0] == 0.0
    area = float(q.sum())
    assert area == pytest.approx(30 / 3 * 9, rel=0.35)
    inside = q > 0
    assert np.allclose(maps["cos"][inside], math.cos(math.radians(90)), atol=1e-6)
    assert np.allclose(maps["sin"][inside], 1.0) and np.allclose(maps["width"][inside], 30 / MAX_WIDTH_PX)
    # the ends of the full rectangle lie outside the middle third
    end = rect_corners(rect)[[0, 3]].mean(0)  # the middle of the w = 0 end
    assert q[int(round(end[1])), int(round(end[0]))] == 0.0


def test_stored_rectangles_keep_the_angle_in_range():
    assert rect_record([1.23456, 2.0, 3.0, 4.0, 179.99996]) == [1.235, 2.0, 3.0, 4.0, 0.0]
    assert rect_record([0, 0, 1, 1, -30.0])[4] == 150.0
