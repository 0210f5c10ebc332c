"""Cucumber piles end to end at tiny sizes: meshes, physics, labels, GT grab lines, CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import Dataset
from clutterkit.errors import UserError
from clutterkit.grasp.grabline import grab_line_from_mask
from clutterkit.synth.cucumbers import ShapeConfig, build_generator, make_cucumber
from clutterkit.synth.physics import RigidBody, SettleOptions, drop_and_settle, make_box_container
from clutterkit.validate import validate


def tiny_sets(width=96, n=(3, 5), extra=()):
    scale = width / 640
    return [f"camera.width={width}", f"camera.height={int(width * 0.75)}",
            f"camera.fx={615 * scale}", f"camera.fy={615 * scale}", f"pile.min={n[0]}",
            f"pile.max={n[1]}", "physics.max_settle_steps=600", *extra]


def test_procedural_cucumbers_are_closed_tapered_and_varied():
    rng = np.random.default_rng(0)
    cfg = ShapeConfig()
    cucumbers = [make_cucumber(rng, cfg) for _ in range(12)]
    for c in cucumbers:
        assert c.mesh.is_watertight and c.mesh.volume > 0
        assert cfg.length_m[0] * 0.9 < c.mesh.extents.max() < cfg.length_m[1] * 1.05
        assert c.mesh.visual.vertex_colors[:, 1].mean() > c.mesh.visual.vertex_colors[:, 0].mean()
    bends = [c.bend_deg for c in cucumbers]
    assert min(bends) < 8.0 and max(bends) > 20.0


def drop_five(seed):
    rng = np.random.default_rng(seed)
    cucumbers = [make_cucumber(rng, ShapeConfig()) for _ in range(5)]
    box = make_box_container((0.52, 0.38), 0.14)
    bodies = [RigidBody(c.mesh, collision_parts=c.capsules) for c in cucumbers]
    return cucumbers, box, drop_and_settle(bodies, box, rng, SettleOptions(max_settle_steps=800))


def test_dropped_pile_settles_inside_the_box():
    cucumbers, box, result = drop_five(1)
    assert result.settled and all(result.inside)
    for c, pose in zip(cucumbers, result.poses, strict=True):
        verts = c.mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
        assert verts[:, 2].min() > -0.004  # on or above the floor (contact margin)
        assert verts[:, 2].max() < 0.14
        assert box.contains_xy(verts, margin=-0.004).all()
    # deterministic: the same draws give the same pile
    _, _, again = drop_five(1)
    assert all(np.allclose(a, b) for a, b in zip(result.poses, again.poses, strict=True))


@pytest.fixture(scope="module")
def generated():
    gen = build_generator(None, tiny_sets(160, (4, 6)))
    gen.setup()
    samples = [gen.generate(i, np.random.default_rng([0, i]), {}) for i in range(2)]
    return gen, samples


def test_labels_agree_with_the_masks(generated):
    _, samples = generated
    for sample in samples:
        h, w = sample.image.shape[:2]
        assert sample.channels["depth"].dtype == np.uint16 and (sample.channels["depth"] > 0).all()
        assert sample.channels["fused"].shape == (h, w, 3)
        cover = np.zeros((h, w), int)
        for inst in sample.instances:
            cover += inst.visible
            assert not (inst.visible & ~inst.amodal).any()  # visible ⊆ amodal
            vf = inst.visible.sum() / inst.amodal.sum()
            assert inst.fields["visible_fraction"] == pytest.approx(vf, abs=1e-5)
            if inst.fields["priority"]:
                assert inst.fields["occluded_by"] == []
            if inst.fields["occluded_by"]:
                assert not inst.fields["priority"]
        assert cover.max() <= 1  # visible masks never overlap
        ranks = sorted(i.fields["depth_rank"] for i in sample.instances)
        assert ranks == list(range(len(sample.instances)))
        cam = sample.fields["camera"]
        assert np.array(cam["K"]).shape == (3, 3) and np.array(cam["cam_to_base"]).shape == (4, 4)


def test_grab_line_from_gt_masks_agrees_with_the_gt_grab_line(generated):
    _, samples = generated
    dist, ang = [], []
    for sample in samples:
        for inst in sample.instances:
            g = inst.fields["grasp"]
            if g is None or inst.fields["occluded_by"] or inst.fields["visible_fraction"] < 0.9:
                continue
            line = grab_line_from_mask(inst.visible)
            dist.append(np.hypot(line.center[0] - g["center"][0], line.center[1] - g["center"][1]))
            d = abs(line.angle_deg - g["angle_deg"]) % 180
            ang.append(min(d, 180 - d))
    assert len(dist) >= 3
    assert np.median(dist) < 2.0 and np.median(ang) < 2.0


def test_priority_only_labels_and_config_errors():
    gen = build_generator(None, tiny_sets(96, (3, 4), ["labels=priority_only"]))
    gen.setup()
    sample = gen.generate(0, np.random.default_rng([3, 0]), {})
    assert all(inst.fields["priority"] for inst in sample.instances)
    with pytest.raises(UserError, match="pile.min"):
        build_generator(None, ["pile.min=5", "pile.max=2"])
    with pytest.raises(UserError, match="labels"):
        build_generator(None, ["labels=some"])


def test_cli_writes_a_valid_rgb_and_fused_dataset(tmp_path):
    out = tmp_path / "cuc"
    args = ["synth", "cucumbers", "--out", str(out), "--num", "2", "--workers", "1", "--quiet"]
    for s in tiny_sets(96, (3, 4), ["depth.keep_raw=true"]):
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    validate(out)
    ds = Dataset(out)
    images = [img for split in ds.splits() for img in ds.coco(split).dataset["images"]]
    assert len(images) == 2
    for img in images:
        assert (out / img["fused_file"]).is_file() and (out / img["depth_raw_file"]).is_file()
        assert img["camera"]["K"][0][0] == pytest.approx(615 * 96 / 640)
    manifest = json.loads((out / "dataset.json").read_text())
    assert [c["name"] for c in manifest["categories"]] == ["cucumber", "background"]


def test_an_image_is_a_pure_function_of_its_rng(generated):
    gen, samples = generated
    again = gen.generate(1, np.random.default_rng([0, 1]), {})
    assert np.array_equal(again.image, samples[1].image)
    assert np.array_equal(again.channels["depth"], samples[1].channels["depth"])
    assert [i.fields["grasp"] for i in again.instances] == \
        [i.fields["grasp"] for i in samples[1].instances]
