"""``clutterkit synth sim``: the grasping world's frames as a clutterkit dataset (stand-in
meshes, 3 scenes, one grasp test per object: seconds)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.dataset import Dataset
from clutterkit.errors import UserError
from clutterkit.synth.grasp_world import SCENARIOS, TARGETS
from clutterkit.synth.sim_frames import build_generator
from clutterkit.validate import validate

FAST = ["grasps.tests=1", "grasps.samples=8", "grasps.yaws=4"]


def _app():
    from clutterkit.cli import app

    return app


def test_plan_shares_scenarios_exactly_and_cycles_their_targets():
    gen = build_generator(sets=["scenarios=[isolated,piled]"])
    plan = gen.plan(10, seed=3)
    assert plan == gen.plan(10, seed=3)
    scenarios = [p["scenario"] for p in plan]
    assert scenarios.count("isolated") == 5 and scenarios.count("piled") == 5
    piled = [p["target"] for p in plan if p["scenario"] == "piled"]
    assert piled == list(TARGETS["piled"][:5])


@pytest.mark.parametrize("value", ["[]", "[isolated,heap]", "[piled,piled]"])
def test_bad_scenarios_are_refused_in_one_line(value):
    with pytest.raises(UserError, match="scenarios"):
        build_generator(sets=[f"scenarios={value}"])


def test_the_same_index_gives_the_same_frame_and_grasps():
    gen = build_generator(sets=FAST)
    plan = {"scenario": "packed", "target": "FoamBrick"}
    a = gen.generate(2, np.random.default_rng([0, 2]), plan)
    b = gen.generate(2, np.random.default_rng([0, 2]), plan)
    assert np.array_equal(a.image, b.image)
    assert [i.fields.get("grasps") for i in a.instances] == [i.fields.get("grasps") for i in b.instances]
    assert a.fields["scenario"] == "packed" and a.instances[0].fields["target"]


def test_synth_sim_writes_a_valid_dataset_with_masks_and_grasp_labels(tmp_path: Path):
    out = tmp_path / "sim"
    result = CliRunner().invoke(_app(), ["synth", "sim", "--out", str(out), "--num", "4",
                                         "--workers", "1", "-q",
                                         *[a for s in FAST for a in ("--set", s)]])
    assert result.exit_code == 0, result.output
    validate(out)  # raises on any breach of the format contract
    ds = Dataset(out)
    assert ds.manifest["generator"] == "sim"
    names = {c["name"] for c in ds.manifest["categories"]}
    assert {"FoamBrick", "PowerDrill", "background"} <= names
    images, annotations = [], []
    for split in ("train", "val", "test"):
        coco = json.loads((out / "annotations" / f"instances_{split}.json").read_text())
        images += coco["images"]
        annotations += coco["annotations"]
    assert len(images) == 4
    assert {im["scenario"] for im in images} == set(SCENARIOS)
    assert all(im["width"] == 320 and im["height"] == 240 for im in images)
    assert annotations and all(isinstance(a["grasps"], list) for a in annotations)
    rects = [r for a in annotations for r in a["grasps"]]
    assert rects, "no object got a grasp label"
    assert all(len(r) == 5 and 0 <= r[0] <= 319 and 0 <= r[1] <= 239 and 0 <= r[4] < 180
               for r in rects)
    card = (out / "card.md").read_text()
    assert "grasping simulation" in card and "Simulated grasp labels" in card


def test_synth_sim_refuses_an_incomplete_objects_folder(tmp_path: Path):
    (tmp_path / "meshes").mkdir()
    result = CliRunner().invoke(_app(), ["synth", "sim", "--out", str(tmp_path / "d"),
                                         "--num", "2", "--set",
                                         f"objects_root={tmp_path / 'meshes'}"])
    assert result.exit_code == 2
    assert "Traceback" not in result.output and not (tmp_path / "d").exists()
