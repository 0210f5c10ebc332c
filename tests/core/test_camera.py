"""The pinhole camera (clutterkit.camera): its convention, and that it is written once."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from clutterkit.camera import (
    PinholeCamera,
    back_project,
    camera_to_world,
    look_at,
    pixels_at_depth,
    project,
    world_to_camera,
)

REPO = Path(__file__).resolve().parents[2]


def test_pixel_centres_and_the_principal_point():
    K = PinholeCamera(64, 48, fx=100.0, fy=80.0).intrinsics()
    assert (K[0, 2], K[1, 2]) == (31.5, 23.5)  # pixel (0, 0) is centred at (0, 0)
    assert project(np.array([[0.0, 0.0, 2.0]]), K).tolist() == [[31.5, 23.5]]
    assert project(np.array([[0.2, -0.1, 2.0]]), K).tolist() == [[41.5, 19.5]]
    assert pixels_at_depth(0.2, 2.0, K) == pytest.approx(10.0) == pixels_at_depth(0.2, 2.0, 100.0)


def test_project_and_back_project_round_trip_through_a_pose():
    rng = np.random.default_rng(0)
    K = PinholeCamera(320, 240, fx=300.0, fy=310.0, cx=150.0).intrinsics()
    pose = look_at((0.1, -0.2, 0.8), (0.0, 0.0, 0.0))
    world = rng.uniform(-0.2, 0.2, (50, 3))
    cam = world_to_camera(world, pose)
    uv = project(cam, K)
    back = camera_to_world(back_project(uv[:, 0], uv[:, 1], cam[:, 2], K), pose)
    assert np.allclose(back, world, atol=1e-12)
    rays = back_project(uv[:, 0], uv[:, 1], 1.0, K)
    assert np.allclose(rays * cam[:, 2:3], cam) and np.all(rays[:, 2] == 1.0)


def test_the_pinhole_formula_lives_in_the_camera_module_alone(package_folders):
    """No package file does pinhole arithmetic with the intrinsics' entries itself: the
    principal point (K[0, 2], K[1, 2]) and focal arithmetic (· K[0, 0], / K[1, 1])."""
    pattern = re.compile(r"K\[[01], ?2\]|[*/] ?K\[[01], ?[01]\]|K\[[01], ?[01]\] ?[*/]")
    folders = package_folders.values()
    found = [f"{path}:{n}" for folder in folders
             for path in sorted(folder.glob("*.py")) if path.name != "camera.py"
             for n, line in enumerate(path.read_text().splitlines(), 1) if pattern.search(line)]
    assert found == []
    assert pattern.search("x = (u - K[0, 2]) / K[0, 0]") and pattern.search("h = s * K[0, 0] / z")
