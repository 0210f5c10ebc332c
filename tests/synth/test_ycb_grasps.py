"""Simulated grasp labels in YCB datasets: written, deterministic, carded, validated."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.masks import decode_rle
from clutterkit.synth import ycb
from clutterkit.validate import check, validate

SMALL = ["camera.width=96", "camera.height=72", "camera.fx=92.25", "camera.fy=92.25",
         "physics.max_settle_steps=400", "physics.steps_per_wave=30"]
GRASPS = ["grasps.enabled=true", "grasps.samples=12", "grasps.yaws=6", "grasps.tests=2"]


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    out = tmp_path_factory.mktemp("ycb") / "D"
    args = ["synth", "ycb", "--out", str(out), "--num", "2", "--workers", "1", "--quiet",
            "--seed", "3"]
    for s in [*SMALL, *GRASPS, "scenes=isolated"]:
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return out


def annotations(root):
    out = []
    for split in ("train", "val", "test"):
        data = json.loads((root / "annotations" / f"instances_{split}.json").read_text())
        sizes = {im["id"]: (im["width"], im["height"]) for im in data["images"]}
        out += [(a, sizes[a["image_id"]]) for a in data["annotations"]]
    return out


def test_every_annotation_carries_its_successful_grasps(labelled):
    validate(labelled)
    anns = annotations(labelled)
    assert anns and all(isinstance(a.get("grasps"), list) for a, _ in anns)
    rects = [(r, a) for a, _ in anns for r in a["grasps"]]
    assert rects, "no object got a successful grasp"
    for rect, ann in rects:
        cx, cy, w, h, theta = rect
        assert w > 0 and h > 0 and 0 <= theta < 180
        # the grasp centre lies on (or right beside) the object it grasps
        mask = decode_rle(ann["segmentation"])
        v, u = np.nonzero(mask)
        assert np.min(np.hypot(u - cx, v - cy)) < 3.0
    card = (labelled / "card.md").read_text()
    assert f"Simulated grasp labels (`grasps`): {len(rects)} rectangles" in card
    assert "| annotation | `grasps` |" in card


def test_labels_are_deterministic_and_leave_the_scene_unchanged():
    fast = [*SMALL, "scenes=isolated", "scene.isolated_objects=2"]
    g = ycb.build_generator(None, [*fast, *GRASPS, "grasps.tests=1"])
    plain = ycb.build_generator(None, fast)
    runs = [gen.generate(0, np.random.default_rng([5, 0]), {"target": "FoamBrick"})
            for gen in (g, g, plain)]
    first, second, without = ([i.fields.get("grasps") for i in s.instances] for s in runs)
    assert first == second and any(first)
    assert all(f is None for f in without)
    assert np.array_equal(runs[0].image, runs[2].image)  # the grasp draws come last


def test_validate_reports_each_bad_grasp_on_one_line(labelled, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(labelled, bad)
    path = next(p for p in sorted((bad / "annotations").glob("instances_*.json"))
                if json.loads(p.read_text())["annotations"])
    data = json.loads(path.read_text())
    ann = data["annotations"][0]
    width = next(im["width"] for im in data["images"] if im["id"] == ann["image_id"])
    ann["grasps"] = [[10.0, 10.0, 5.0, 3.0, 45.0],  # fine
                     [10.0, 10.0, 0.0, 3.0, 45.0],  # w = 0
                     [10.0, 10.0, 5.0, 3.0, 180.0],  # theta out of [0, 180)
                     [width + 2.0, 10.0, 5.0, 3.0, 0.0],  # centre outside
                     [1.0, 2.0, 3.0],  # not 5 numbers
                     [10.0, 10.0, 5.0, float("nan"), 0.0]]  # not finite
    if len(data["annotations"]) > 1:
        data["annotations"][1]["grasps"] = "none"
    path.write_text(json.dumps(data))
    problems = [p for p in check(bad) if "grasps" in p]
    expected = 5 + (len(data["annotations"]) > 1)
    assert len(problems) == expected, problems
    assert all("\n" not in p and f"annotation {ann['id']}" in p for p in problems[:5])
    for k, words in ((1, "must be > 0"), (2, "not in [0, 180)"), (3, "outside"),
                     (4, "5 finite numbers"), (5, "5 finite numbers")):
        assert any(f"grasps[{k}]" in p and words in p for p in problems), (k, problems)
    result = CliRunner().invoke(app, ["validate", str(bad)])
    assert result.exit_code != 0 and "grasps[1]" in result.output
