"""``sim grasp --detector RUN``: Algorithm 2's branches with scripted detectors on the
stand-ins, a real (barely trained) Mask R-CNN run end to end, and the refusal of a run
trained on other categories."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import clutterkit.train.models  # noqa: F401  (torch and torchvision before EGL, or a crash)
from clutterkit.sim import detector as detector_module
from clutterkit.sim.detector import Detection, category_names
from clutterkit.sim.trial import FAILURES, TrialConfig, run_trial
from clutterkit.synth.grasp_world import GraspWorld, make_renderer
from clutterkit.synth.physics import ShapeCache
from clutterkit.synth.ycb_meshes import load_models

TINY = Path(__file__).resolve().parents[2] / "configs" / "train" / "tiny.yaml"
NAMES = ["Banana", "FoamBrick", "TennisBall", "GelatinBox", "Pear", "Strawberry"]


def test_run_categories_map_to_sim_objects_by_name_or_ycb_id():
    cats = [{"id": 1, "name": "Banana"}, {"id": 2, "name": "061_foam_brick"},
            {"id": 3, "name": "box"}]
    assert category_names(cats) == {1: "Banana", 2: "FoamBrick", 3: None}


@pytest.fixture(scope="module")
def worker():
    config = TrialConfig(detector="scripted")
    return config, load_models(NAMES, None), ShapeCache(), make_renderer(config.world)


class Scripted:
    """A detector that reports object ``shown``'s rendered mask as the target with ``score``
    (``world`` is set before the trial builds its scene)."""

    def __init__(self, shown: int, score: float, full: float | None = None):
        self.shown, self.score, self.world, self.full = shown, score, None, full

    def visible_share(self, name, mask):
        return None if self.full is None else float(mask.sum()) / self.full

    def __call__(self, color, depth):
        ids = self.world.render().instance_ids
        mask = ids == self.shown + 1
        if not mask.any():
            return []
        v, u = np.nonzero(mask)
        box = np.array([u.min(), v.min(), u.max() + 1, v.max() + 1], np.float32)
        return [Detection(self.world.names[0], self.score, mask, box)]


def _trial(worker, monkeypatch, scripted, target="FoamBrick", seed=3):
    config, models, shapes, renderer = worker
    world = GraspWorld(config.world, models, shapes, renderer)
    scripted.world = world
    monkeypatch.setattr(detector_module, "load_detector", lambda run: scripted)
    try:
        return run_trial(world, "isolated", 0, target, config, np.random.default_rng(seed))
    finally:
        world.close()


def test_a_confident_target_detection_is_grasped_and_matches(worker, monkeypatch):
    result = _trial(worker, monkeypatch, Scripted(0, 0.95))
    assert result.success, result
    assert result.states[0] == "TargetGrasp" and result.perception == "matched"
    assert result.target_ious[0] > 0.99 and result.threshold == 0.8


def test_a_target_mask_far_below_its_class_size_is_pushed_round_first(worker, monkeypatch):
    # the learned push: the predicted mask covers under push_visibility of the class's full
    # size, so the loop goes round it (at most visibility_pushes times) before grasping
    pushed = _trial(worker, monkeypatch, Scripted(0, 0.95, full=1e9))
    assert pushed.segmentation_moves == TrialConfig().visibility_pushes, pushed
    assert pushed.states[:3] == ["TargetGrasp"] * 3 and pushed.success, pushed
    whole = _trial(worker, monkeypatch, Scripted(0, 0.95, full=1.0))  # share >> 1: no push
    assert whole.segmentation_moves == 0 and whole.success, whole


def test_a_non_target_taken_for_the_target_is_a_perception_failure(worker, monkeypatch):
    # object 1 reported as the target: its predicted mask drives the grasp, so object 1 goes
    # to the target tray
    result = _trial(worker, monkeypatch, Scripted(1, 0.95))
    assert not result.success and result.failure == FAILURES[1], result
    assert result.perception == "wrong" and result.target_ious[0] == 0.0


def test_a_weak_detection_lowers_the_threshold_stepwise(worker, monkeypatch):
    # score 0.62: nothing at 0.8, a free grasp to the recognition area, then 0.7, 0.6: found
    scripted = Scripted(0, 0.62)
    result = _trial(worker, monkeypatch, scripted)
    assert result.states[:3] == ["NothingFound", "MovedToRecogArea", "MovedToRecogArea"]
    assert result.states[3] == "TargetGrasp" and result.threshold == pytest.approx(0.6)
    assert result.success, result


def test_too_weak_a_detection_fails_with_confidence_too_low(worker, monkeypatch):
    result = _trial(worker, monkeypatch, Scripted(0, 0.3))
    assert result.failure == FAILURES[3] and result.perception == "missed", result
    assert result.states.count("MovedToRecogArea") == 4  # 0.7, 0.6, 0.5, then 0.4 < 0.45
    assert result.states[0] == "NothingFound" and result.threshold == pytest.approx(0.4)


# ---------------------------------------------------------------------------- a real run

def _app():
    from clutterkit.cli import app

    return app


@pytest.fixture(scope="module")
def ycb_run(tmp_path_factory):
    """A Mask R-CNN run trained 2 steps on 3 tiny YCB images (untrained, in effect)."""
    root = tmp_path_factory.mktemp("ycb_run")
    runner = CliRunner()
    data = root / "D"
    small = ["camera.width=96", "camera.height=72", "camera.fx=92.25", "camera.fy=92.25",
             "physics.max_settle_steps=400", "physics.steps_per_wave=30", "splits=[1,1,1]"]
    result = runner.invoke(_app(), ["synth", "ycb", "--out", str(data), "--num", "3",
                                    "--workers", "1", "--quiet", "--seed", "0",
                                    *[a for s in small for a in ("--set", s)]])
    assert result.exit_code == 0, result.output
    run = root / "R"
    sets = ["max_steps=2", "input_size=64", "model.anchor_sizes=[8,16,32,64,128]", "workers=0",
            "val_every=0", "warmup_steps=1", "batch_size=1", "ckpt_every=2"]
    result = runner.invoke(_app(), ["train", "maskrcnn", "--data", str(data), "--out", str(run),
                                    "--config", str(TINY), "--quiet",
                                    "--device", "cpu", *[a for s in sets for a in ("--set", s)]])
    assert result.exit_code == 0, result.output
    return run


def test_sim_grasp_with_an_untrained_run_records_its_failures(ycb_run, tmp_path, monkeypatch):
    import clutterkit.synth.grasp_world as w

    monkeypatch.setattr(w, "TARGETS", {**w.TARGETS, "isolated": ("FoamBrick", "TennisBall")})
    out = tmp_path / "X"
    result = CliRunner().invoke(_app(), ["sim", "grasp", "--out", str(out), "--detector",
                                         str(ycb_run), "--trials", "2", "--workers", "1", "-q"])
    assert result.exit_code == 0, result.output
    trials = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert len(trials) == 2
    for t in trials:  # nothing scores 0.45: NothingFound, then the threshold runs out
        assert t["states"][0] == "NothingFound" and "MovedToRecogArea" in t["states"]
        assert t["failure"] == FAILURES[3] and t["perception"] == "missed"
    iso = json.loads((out / "metrics.json").read_text())["scenarios"]["isolated"]
    assert iso["failures"][FAILURES[3]] == 2 and iso["perception_failures"] == 2
    assert iso["grasping_failures"] == 0 and iso["perception"]["missed"] == 2
    html = (out / "report.html").read_text()
    assert "Perception against grasping" in html and "Detector run" in html


def test_a_run_of_other_categories_is_refused_before_anything(ycb_run, tmp_path):
    from clutterkit.train.checkpoint import save_checkpoint
    from clutterkit.train.engine import load_checkpoint

    foreign = tmp_path / "foreign"
    shutil.copytree(ycb_run, foreign)
    for path in (foreign / "checkpoints").glob("*.pt"):
        ckpt = load_checkpoint(path)
        ckpt.pop("checksum")
        ckpt["meta"]["categories"] = [{**c, "name": f"shape{c['id']}"}
                                      for c in ckpt["meta"]["categories"]]
        save_checkpoint(ckpt, path)
    out = tmp_path / "X"
    result = CliRunner().invoke(_app(), ["sim", "grasp", "--out", str(out), "--detector",
                                         str(foreign), "--trials", "2"])
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1
    assert "categories the simulation does not have" in result.output and not out.exists()

