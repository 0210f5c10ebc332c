"""Grasp rectangles from simulated grasps, GR-ConvNet's maps and network, labels → training."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from clutterkit.evaluate.grasps import rect_corners
from clutterkit.sim.labels import GraspCandidate
from clutterkit.sim.rects import MAX_WIDTH_PX, grasp_maps, grasp_rect, rect_grasp
from clutterkit.synth.render import look_at
from clutterkit.train.models.grconvnet import build, grasp_loss

torch.set_num_threads(1)  # tiny tensors: threads cost more than they give on a shared CPU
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


def test_grconvnet_shapes_and_loss_decrease():
    torch.manual_seed(0)
    model = build(4, {"channels": 4, "dropout": 0.0})
    x = torch.randn(2, 4, 16, 20)
    out = model(x)
    assert set(out) == {"quality", "cos", "sin", "width"}
    assert all(v.shape == (2, 1, 16, 20) for v in out.values())
    targets = {k: torch.zeros(2, 1, 16, 20) for k in out}
    targets["quality"][:, :, 4:10, 5:12] = 1.0
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = None
    for _ in range(10):
        loss = sum(grasp_loss(model(x), targets).values())
        first = float(loss.detach()) if first is None else first
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert float(loss.detach()) < first
    with pytest.raises(ValueError, match="unknown"):
        build(4, {"chanels": 4})


def _fake_labels(root, n=5, shape=(32, 40)):
    """A tiny labels folder: one bright square per scene with one horizontal rectangle."""
    (root / "scenes").mkdir(parents=True)
    entries = []
    for i in range(n):
        rgb = np.zeros((*shape, 3), np.uint8)
        ids = np.zeros(shape, np.int32)
        x0 = 8 + 3 * i
        rgb[10:22, x0:x0 + 12] = 200
        ids[10:22, x0:x0 + 12] = 1
        depth = np.where(ids > 0, 0.70, 0.75).astype(np.float32)
        np.savez_compressed(root / "scenes" / f"{i:06d}.npz", rgb=rgb, depth=depth, ids=ids,
                            K=K, cam_to_world=CAM)
        entries.append({"image_id": i, "annotation_id": 1000 * i + 1, "object": "FoamBrick",
                        "category_id": 4, "bbox": [x0, 10, 12, 12], "visible_pixels": 144,
                        "rects": [[x0 + 5.5, 15.5, 14.0, 8.0, 0.0]]})
    (root / "grasps.json").write_text(json.dumps(entries))


def test_training_writes_a_run_scored_by_the_rectangle_metric(tmp_path):
    from clutterkit.sim.grconv import GRConvGrasper, train

    data, run = tmp_path / "L", tmp_path / "R"
    _fake_labels(data)
    run.mkdir()
    metrics = train([data], run, "rgbd", channels=4, epochs=2, minutes=1.0, log=lambda _: None)
    assert metrics["test_scenes"] == 1 and metrics["grid"]["num_instances"] == 1
    assert 0.0 <= metrics["rectangle_accuracy"] <= 1.0 and len(metrics["loss"]) == 2
    grasper = GRConvGrasper(run)
    with np.load(data / "scenes" / "000004.npz") as z:
        mask = z["ids"] == 1
        found = grasper.rects(z["rgb"], z["depth"], mask, 300.0, count=2)
    assert len(found) == 2 and all(mask[int(r[1]), int(r[0])] for r, _q in found)


def test_a_trained_run_drives_a_trial(tmp_path):
    from clutterkit.sim.grconv import train
    from clutterkit.sim.trial import FAILURES, TrialConfig, run_trial
    from clutterkit.sim.world import GraspWorld, make_renderer
    from clutterkit.synth.physics import ShapeCache
    from clutterkit.synth.ycb_meshes import load_models

    data, run = tmp_path / "L", tmp_path / "R"
    _fake_labels(data)
    run.mkdir()
    train([data], run, "rgbd", channels=4, epochs=1, minutes=1.0, log=lambda _: None)
    config = TrialConfig(grasper=str(run), max_iterations=3)
    world = GraspWorld(config.world, load_models(["FoamBrick", "TennisBall", "Pear", "Banana"],
                                                 None), ShapeCache(), make_renderer(config.world))
    try:
        result = run_trial(world, "isolated", 0, "FoamBrick", config, np.random.default_rng(0))
    finally:
        world.close()
    assert result.success or result.failure in FAILURES
    # the network's grasps are executed (or, with none in the mask, the target is pushed)
    assert result.grasp_attempts + result.segmentation_moves >= 1
