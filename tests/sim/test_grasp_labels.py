"""GR-ConvNet's network, and a GR-ConvNet trained on ``synth ycb`` grasp labels through the
engine proposing grasps and driving a trial (the rectangle geometry: tests/grasp/test_rects.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from clutterkit.errors import UserError
from clutterkit.train.models.grconvnet import Config, GRConvNet, build, grasp_loss

torch.set_num_threads(1)  # tiny tensors: threads cost more than they give on a shared CPU


@pytest.mark.learning
def test_grconvnet_shapes_and_loss_decrease(expect, learning_seed, test_threads):
    torch.set_num_threads(test_threads)
    torch.manual_seed(learning_seed)
    model = GRConvNet(4, Config(channels=4, dropout=0.0))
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
    expect("loss last/first", float(loss.detach()) / first, below=1.0)
    with pytest.raises(UserError, match="chanels"):
        build(1, "rgbd", {"chanels": 4})
    wrapped = build(1, "rgbd", {"channels": 4}).eval()  # any size: padded to multiples of 4
    maps = wrapped([torch.rand(4, 18, 22)])[0]
    assert set(maps) == set(out) and all(v.shape == (18, 22) for v in maps.values())


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory):
    """A GR-ConvNet trained 2 steps on the engine on 2 labelled ``synth ycb`` scenes."""
    from typer.testing import CliRunner

    from clutterkit.cli import app

    root = tmp_path_factory.mktemp("grasps")
    args = ["synth", "ycb", "--out", str(root / "D"), "--num", "2", "--workers", "1",
            "--quiet"]
    for s in ("camera.width=96", "camera.height=72", "camera.fx=92.25", "camera.fy=92.25",
              "scenes=isolated", "scene.isolated_objects=2", "grasps.enabled=true",
              "grasps.tests=1", "grasps.samples=10", "grasps.yaws=6", "splits=[1,0,1]"):
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    args = ["train", "grconvnet", "--data", str(root / "D"), "--out", str(root / "R"),
            "--config", str(Path(__file__).resolve().parents[2] / "configs" / "train" /
                            "grconvnet_tiny.yaml"), "--quiet"]
    for s in ("max_steps=2", "batch_size=1", "input_size=32", "val_every=0",
              "model.channels=4"):
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return root / "R"


def test_a_trained_run_proposes_grasps_inside_the_mask(grasp_run):
    from clutterkit.train.grconv import GRConvGrasper, is_grasp_run

    assert is_grasp_run(grasp_run) and not is_grasp_run(grasp_run.parent / "D")
    grasper = GRConvGrasper(grasp_run)
    rgb = np.full((48, 64, 3), 90, np.uint8)
    depth = np.full((48, 64), 0.75, np.float32)
    mask = np.zeros((48, 64), bool)
    mask[10:30, 20:40] = True
    rgb[mask], depth[mask] = 200, 0.70
    found = grasper.rects(rgb, depth, mask, 60.0, count=2)
    assert len(found) == 2 and all(mask[int(r[1]), int(r[0])] for r, _q in found)
    assert all(r[3] == pytest.approx(grasper.jaw_size * 60.0 / 0.70) for r, _q in found)


def test_a_trained_run_drives_a_trial(grasp_run):
    from clutterkit.sim.trial import FAILURES, TrialConfig, run_trial
    from clutterkit.synth.grasp_world import GraspWorld, make_renderer
    from clutterkit.synth.physics import ShapeCache
    from clutterkit.synth.ycb_meshes import load_models

    config = TrialConfig(grasper=str(grasp_run), max_iterations=3)
    world = GraspWorld(config.world, load_models(["FoamBrick", "TennisBall", "Pear", "Banana"],
                                                 None), ShapeCache(), make_renderer(config.world))
    try:
        result = run_trial(world, "isolated", 0, "FoamBrick", config, np.random.default_rng(0))
    finally:
        world.close()
    assert result.success or result.failure in FAILURES
    # the network's grasps are executed (or, with none in the mask, the target is pushed)
    assert result.grasp_attempts + result.segmentation_moves >= 1
