"""The grasping simulation: gripper and labels on a plain box, a few real trials, the report,
and the command's bad-input errors. Objects are the built-in stand-ins (no data needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
import typer
from typer.testing import CliRunner

from clutterkit.sim.report import summarise
from clutterkit.sim.trial import FAILURES, TrialConfig, run_trial
from clutterkit.synth.grasp_labels import LabelConfig, grasp_candidates, label_grasps
from clutterkit.synth.grasp_world import GraspWorld, make_renderer
from clutterkit.synth.gripper import Gripper, GripperConfig
from clutterkit.synth.physics import RigidBody, ShapeCache, World, make_box_container
from clutterkit.synth.ycb_meshes import load_models


def _box_world(extents):
    world = World()
    world.add_container(make_box_container((1.0, 1.0), 0.0, floor_thickness=0.02))
    body = RigidBody(trimesh.creation.box(extents=extents), mass=0.2, friction=0.8)
    pose = np.eye(4)
    pose[2, 3] = extents[2] / 2
    return world, body, pose, world.place(body, pose)


def _grid(half):
    xs = np.linspace(-half, half, 5)
    return np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2)


def test_antipodal_candidates_on_a_box_hold_when_lifted_and_shaken():
    world, body, pose, handle = _box_world((0.05, 0.12, 0.06))
    cfg, gcfg = LabelConfig(tests=2), GripperConfig()
    with world:
        candidates = grasp_candidates(world.client, handle, _grid(0.02), np.zeros(3), gcfg, cfg)
    assert candidates and not any(c.collides for c in candidates)
    best = candidates[0]
    # only the 5 cm side fits the 10 cm opening: the jaws close along x (yaw 90°)
    assert best.width == pytest.approx(0.05, abs=2e-3)
    assert abs(abs(np.sin(best.yaw)) - 1.0) < 1e-6
    assert best.centre[2] == pytest.approx(0.06 - cfg.grasp_depth, abs=1e-3)
    labels = label_grasps(body, pose, candidates, ShapeCache(), gcfg, cfg, limit=1)
    assert labels and labels[0] is best


def test_label_testing_stops_at_the_limit():
    world, body, pose, handle = _box_world((0.05, 0.12, 0.06))
    cfg, gcfg = LabelConfig(tests=3), GripperConfig()
    with world:
        candidates = grasp_candidates(world.client, handle, _grid(0.02), np.zeros(3), gcfg, cfg)
    every = label_grasps(body, pose, candidates, ShapeCache(), gcfg, cfg)
    assert len(every) >= 2
    assert label_grasps(body, pose, candidates, ShapeCache(), gcfg, cfg, limit=2) == every[:2]


def test_the_gripper_sees_the_free_height_under_its_footprint():
    world, _body, _pose, _handle = _box_world((0.05, 0.12, 0.06))
    with world:
        g = Gripper(world.client, world.step, world.options.time_step, home=(0.0, 0.0, 0.4))
        tip = g.config.tip_offset
        assert g.free_height((0.0, 0.0), 0.0, 0.02) == pytest.approx(0.06 + 0.02 + tip, abs=2e-3)
        # beside the box the footprint (the palm's 15 cm along the closing axis) still meets it
        assert g.free_height((0.08, 0.0), np.pi / 2, 0.02) == pytest.approx(0.08 + tip, abs=2e-3)
        assert g.free_height((0.3, 0.3), 0.0, 0.02) == pytest.approx(0.02 + tip, abs=2e-3)
        g.descend((0.3, 0.3, 0.03), 0.0, 0.02)  # nothing under it: all the way down
        assert g.position == pytest.approx([0.3, 0.3, 0.03])


def test_an_object_wider_than_the_opening_has_no_candidate():
    world, _body, _pose, handle = _box_world((0.14, 0.14, 0.05))
    with world:
        assert grasp_candidates(world.client, handle, _grid(0.03), np.zeros(3),
                                GripperConfig(), LabelConfig()) == []


@pytest.fixture(scope="module")
def worker():
    config = TrialConfig()
    names = ["Banana", "FoamBrick", "TennisBall", "GelatinBox", "Pear", "Strawberry"]
    models = load_models(names, None)
    return config, models, ShapeCache(), make_renderer(config.world)


def _trial(worker, scenario, target, seed):
    config, models, shapes, renderer = worker
    world = GraspWorld(config.world, models, shapes, renderer)  # six objects: quick
    try:
        return run_trial(world, scenario, 0, target, config, np.random.default_rng(seed))
    finally:
        world.close()


def test_isolated_trial_places_the_target_and_is_deterministic(worker):
    first = _trial(worker, "isolated", "FoamBrick", 3)
    assert first.success and first.failure is None, first
    assert first.visibility == pytest.approx(1.0, abs=0.02) and first.states[0] == "TargetGrasp"
    assert first.perception == "matched" and first.target_ious[0] == 1.0  # gt: the true mask
    assert first.threshold == 0.8  # the gt detector never lowers it
    again = _trial(worker, "isolated", "FoamBrick", 3)
    a, b = first.to_dict(), again.to_dict()
    a.pop("seconds"), b.pop("seconds")
    assert a == b


def test_piled_trial_runs_to_an_end_with_a_table_reason(worker):
    result = _trial(worker, "piled", "TennisBall", 1)
    assert len(result.objects) == 6 and result.objects[0] == "TennisBall"
    assert result.success or result.failure in FAILURES
    assert 0.0 <= result.visibility <= 1.0


def test_summary_counts_and_bins():
    def trial(target, success, failure=None, vis=1.0, moves=0, perception="matched"):
        return {"scenario": "piled", "target": target, "success": success, "failure": failure,
                "visibility": vis, "segmentation_moves": moves, "grasp_attempts": 1,
                "perception": perception}

    results = [trial("Pear", True, vis=0.05, moves=2), trial("Pear", False, FAILURES[4], 0.55),
               trial("Banana", True, vis=1.0, moves=1),
               trial("Banana", False, FAILURES[1], perception="wrong"),
               trial("Pear", False, FAILURES[3], perception="missed")]
    m = summarise(results)["piled"]
    assert m["trials"] == 5 and m["successes"] == 2 and m["success_rate"] == pytest.approx(2 / 5)
    assert m["failures"][FAILURES[4]] == 1 and sum(m["failures"].values()) == 3
    assert m["per_object"]["Pear"] == {"trials": 3, "successes": 1,
                                       "failures": {f: int(f in (FAILURES[3], FAILURES[4]))
                                                    for f in FAILURES}}
    bins = {b["bin"]: (b["trials"], b["successes"]) for b in m["visibility"]}
    assert bins["0-10"] == (1, 1) and bins["50-60"] == (1, 0) and bins["90-100"] == (3, 1)
    assert m["segmentation_moves"] == 3 and m["moves_per_success"] == pytest.approx(1.5)
    # perception against grasping: wrong or missed detections are perception failures
    assert m["perception"] == {"matched": 3, "wrong": 1, "missed": 1}
    assert m["detection_match_rate"] == pytest.approx(3 / 5)
    assert m["perception_failures"] == 2 and m["grasping_failures"] == 1
    assert m["failures_by_cause"]["grasping"][FAILURES[4]] == 1
    assert m["failures_by_cause"]["perception"][FAILURES[1]] == 1
    assert m["failures_by_cause"]["perception"][FAILURES[3]] == 1


def _app():
    from clutterkit.sim.cli import register

    app = typer.Typer()
    register(app)
    app.command("noop")(lambda: None)  # a second command keeps "sim" a sub-command
    return app


@pytest.mark.parametrize("args, words", [
    (["--scenario", "heap"], "--scenario heap"),
    (["--detector", "maskrcnn"], "--detector maskrcnn"),
    (["--grasper", "run"], "--grasper run"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, words):
    out = tmp_path / "X"
    result = CliRunner().invoke(_app(), ["sim", "grasp", "--out", str(out), *args])
    assert result.exit_code == 2 and words in result.output
    assert len(result.output.strip().splitlines()) == 1 and not out.exists()


def test_command_writes_metrics_and_report(tmp_path, monkeypatch):
    import clutterkit.synth.grasp_world as w

    monkeypatch.setattr(w, "TARGETS", {**w.TARGETS, "isolated": ("TennisBall", "FoamBrick")})
    out = tmp_path / "X"
    result = CliRunner().invoke(_app(), ["sim", "grasp", "--out", str(out), "--trials", "2",
                                         "--workers", "1", "-q"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    iso = metrics["scenarios"]["isolated"]
    assert iso["trials"] == 2 and list(iso["failures"]) == list(FAILURES)
    assert iso["success_rate"] == iso["successes"] / 2 and metrics["trials_per_second"] > 0
    html = (out / "report.html").read_text()
    assert "Table 4.3" in html and "isolated" in html and "Perception against grasping" in html
    assert sum(iso["perception"].values()) == 2
    assert iso["perception_failures"] + iso["grasping_failures"] == 2 - iso["successes"]
    assert len((out / "trials.jsonl").read_text().splitlines()) == 2
