"""YCB generator: meshes (stand-ins and the YCB layout), rendering, backgrounds, scenes."""

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from PIL import Image
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import Dataset
from clutterkit.errors import UserError
from clutterkit.masks import oos_from_regions
from clutterkit.synth import ycb, ycb_meshes, ycb_objects
from clutterkit.validate import validate

SMALL = ["camera.width=96", "camera.height=72", "camera.fx=92.25", "camera.fy=92.25"]
FAST = ["physics.max_settle_steps=400", "physics.steps_per_wave=30"]


def generator(*sets):
    g = ycb.build_generator(None, [*SMALL, *FAST, *sets])
    g.setup()
    return g


def sample(g, index, target="MasterChefCan"):
    return g.generate(index, np.random.default_rng([0, index]), {"target": target})


# ----------------------------------------------------------------------------- objects


def test_categories_are_table_4_1_plus_background():
    cats = ycb.categories()
    assert [c["name"] for c in cats[:16]] == list(ycb.OBJECT_NAMES)
    assert [c["id"] for c in cats] == list(range(1, 18))
    assert all(c["isthing"] == 1 for c in cats[:16]) and cats[16]["isthing"] == 0


@pytest.mark.parametrize("spec", ycb.OBJECTS, ids=lambda s: s.name)
def test_stand_in_has_the_documented_dimensions(spec):
    model = ycb.stand_in(spec.name)
    assert np.allclose(model.mesh.extents * 1000.0, spec.size_mm, atol=0.5)
    assert np.allclose(model.mesh.bounds.mean(axis=0), 0.0, atol=1e-6)  # bbox-centred
    assert model.mesh.visual.kind == "vertex"
    assert all(len(p) >= 4 and len(p) <= 64 for p in model.collision_parts)
    # documented in the module's table, row by row
    assert f"{spec.name:<14}  {' × '.join(f'{v:g}' for v in spec.size_mm)}" in ycb_objects.__doc__


def test_all_16_classes_render_with_their_colours():
    from clutterkit.camera import look_at
    from clutterkit.synth.render import Light, RenderObject

    K = np.array([[92.25, 0, 47.5], [0, 92.25, 35.5], [0, 0, 1.0]])
    renderer = ycb.make_renderer(96, 72, K)
    means = {}
    for spec in ycb.OBJECTS:
        model = ycb.stand_in(spec.name)
        distance = 2.2 * max(spec.size_mm) / 1000.0
        cam = look_at([0.0, -0.3 * distance, distance], [0, 0, 0], up=(0, 1, 0))
        result = renderer.render([RenderObject(model.mesh, np.eye(4))], cam,
                                 [Light("directional", direction=(0, 0.3, -1), intensity=2.0)],
                                 background=(0.0, 0.0, 0.0))
        visible = result.visible(0)
        assert visible.sum() > 150, f"{spec.name}: {visible.sum()} px"
        means[spec.name] = result.color[visible].mean(axis=0)
    colourful = [n for n, m in means.items() if m.max() - m.min() > 25]
    assert len(colourful) >= 13, means  # vertex colours survive (not rendered white/grey)
    names = list(means)
    close = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]
             if np.abs(means[a] - means[b]).max() < 4]
    assert len(close) <= 3, close


def write_tiny_ycb(root, folder="011_banana", extents=(0.19, 0.04, 0.036), mesh_dir="google_16k"):
    path = root / folder / mesh_dir
    path.mkdir(parents=True)
    box = trimesh.creation.box(extents=extents)
    uv = (box.vertices[:, :2] - box.vertices[:, :2].min(0)) / np.ptp(box.vertices[:, :2], axis=0)
    texture = Image.fromarray(np.tile(np.array([[[230, 200, 40]]], np.uint8), (8, 8, 1)))
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=texture)
    box.export(path / "textured.obj")
    return path / "textured.obj"


def test_loader_reads_the_ycb_layout_and_renders_it(tmp_path):
    write_tiny_ycb(tmp_path)
    model = ycb.load_ycb_model(tmp_path, "Banana")
    assert np.allclose(model.mesh.extents, (0.19, 0.04, 0.036))
    assert model.mesh.visual.kind == "texture" and model.source.endswith("google_16k/textured.obj")
    g = generator("objects.names=[Banana]", f"objects.root={tmp_path}")
    s = sample(g, 0, target="Banana")
    assert len(s.instances) == 1 and s.instances[0].category_id == 1
    vis = s.instances[0].visible
    assert vis.sum() > 50
    colour = s.image[vis].mean(axis=0)
    assert colour[0] > colour[2] + 40 and colour[1] > colour[2] + 40  # the yellow texture


def test_loader_falls_back_and_reports_clear_errors(tmp_path):
    write_tiny_ycb(tmp_path, folder="012_strawberry", extents=(0.04, 0.04, 0.05), mesh_dir="tsdf")
    assert ycb.load_ycb_model(tmp_path, "Strawberry").source.endswith("tsdf/textured.obj")
    with pytest.raises(UserError, match="no folder for Pear"):
        ycb.load_ycb_model(tmp_path, "Pear")
    (tmp_path / "016_pear" / "google_16k").mkdir(parents=True)
    with pytest.raises(UserError, match="no mesh for Pear"):
        ycb.load_ycb_model(tmp_path, "Pear")
    (tmp_path / "016_pear" / "google_16k" / "textured.obj").write_text("garbage\n")
    with pytest.raises(UserError, match="textured.obj"):
        ycb.load_ycb_model(tmp_path, "Pear")
    write_tiny_ycb(tmp_path, folder="056_tennis_ball", extents=(65.0, 65.0, 65.0))
    with pytest.raises(UserError, match="metres"):
        ycb.load_ycb_model(tmp_path, "TennisBall")
    with pytest.raises(UserError, match="objects.names"):
        ycb.build_generator(None, ["objects.names=[Banana, Bananna]"])


# ----------------------------------------------------------------------------- backgrounds


def test_plain_and_textured_differ_only_in_the_background():
    plain = sample(generator("scenes=isolated", "background=plain"), 3)
    textured = sample(generator("scenes=isolated", "background=textured"), 3)
    assert len(plain.instances) == len(textured.instances) == 4
    union = np.zeros(plain.image.shape[:2], bool)
    for a, b in zip(plain.instances, textured.instances, strict=True):
        assert a.category_id == b.category_id
        assert np.array_equal(a.visible, b.visible) and np.array_equal(a.amodal, b.amodal)
        assert a.fields["pose"] == b.fields["pose"]
        inner = cv2.erode(a.visible.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        assert np.array_equal(plain.image[inner], textured.image[inner])
        # anti-aliased silhouettes blend into the background a pixel or two out
        union |= cv2.dilate(a.amodal.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.array_equal(plain.channels["depth"], textured.channels["depth"])
    background = ~union
    assert (plain.image[background] == (128, 128, 128)).all()
    assert np.abs(textured.image[background].astype(int) - 128).mean() > 10
    assert textured.image[background].std(axis=0).max() > 5  # a texture, not a colour


# ----------------------------------------------------------------------------- scenes


def amodal_oos(s):
    return oos_from_regions([i.amodal for i in s.instances if i.visible.any()])


def test_isolated_scenes_have_no_overlap_and_piles_far_more():
    g = generator("scenes=isolated")
    isolated = [sample(g, i, target=t) for i, t in enumerate(["Hammer", "CrackerBox"])]
    for s in isolated:
        assert s.fields["scenario"] == "isolated"
        assert len([i for i in s.instances if i.visible.any()]) == 4
        for inst in s.instances:
            assert inst.fields["occluded_by"] == [] and inst.fields["visible_fraction"] == 1.0
        assert amodal_oos(s) == 0.0
    piled = [sample(generator("scenes=piled"), i, target=t)
             for i, t in enumerate(["MasterChefCan", "FoamBrick"])]
    g = generator("scenes=cluttered", "scene.cluttered_objects=8")
    cluttered = [sample(g, i, target=t) for i, t in enumerate(["MasterChefCan", "FoamBrick"])]
    for s in piled:
        assert len(s.instances) == 6 and s.instances[0].fields["target"] is True
    # isolated scenes have OoS 0; piles and clutter overlap heavily
    assert np.mean([amodal_oos(s) for s in piled]) > 0.05
    assert np.mean([amodal_oos(s) for s in cluttered]) > 0.05
    assert all(any(i.fields["occluded_by"] for i in s.instances) for s in piled + cluttered)


def test_masks_agree_with_depth_and_pose():
    g = generator("scenes=piled")
    rng = np.random.default_rng([0, 1])
    scene = g.compose(rng, {"target": "PottedMeatCan"})
    result = g.render(scene)
    s = g.to_sample(scene, result)
    depth_mm = s.channels["depth"].astype(float)
    assert (depth_mm > 0).all()  # the table plane is filled in where no object is
    checked = 0
    for k, inst in enumerate(s.instances):
        alone = result.amodal_depth[k] * 1000.0
        vis = inst.visible
        if vis.sum() < 10:
            continue
        checked += 1
        # an object's visible pixels are the nearest surface there: its own depth
        assert np.abs(depth_mm[vis] - alone[vis]).max() <= 0.5  # mm rounding only
        hidden = inst.amodal & ~vis
        if hidden.sum() > 10:
            # where it is hidden, something nearer is seen
            assert np.median(alone[hidden] - depth_mm[hidden]) > 1.0
        # pose: the object's origin projects into its amodal box
        pose = np.array(inst.fields["pose"])
        K = np.array(s.fields["camera"]["K"])
        u, v, w = K @ pose[:3, 3]
        ys, xs = np.nonzero(inst.amodal)
        assert xs.min() - 3 <= u / w <= xs.max() + 3 and ys.min() - 3 <= v / w <= ys.max() + 3
    assert checked >= 3


def test_single_scene_plan_balances_objects_and_checks_per_object():
    g = ycb.build_generator(None, ["per_object=2"])
    plan = g.plan(32, seed=0)
    names = [p["target"] for p in plan]
    assert all(names.count(n) == 2 for n in ycb.OBJECT_NAMES)
    with pytest.raises(UserError, match="--num 32"):
        g.plan(30, seed=0)


def test_synth_ycb_cli_writes_a_valid_rgbd_dataset(tmp_path):
    out = tmp_path / "D"
    args = ["synth", "ycb", "--out", str(out), "--num", "3", "--workers", "1", "--quiet",
            "--seed", "4"]
    for s in [*SMALL, *FAST, "scenes=packed", "background=textured"]:
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    validate(out)
    ds = Dataset(out)
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["generator"] == "ycb" and len(manifest["categories"]) == 17
    images = [im for split in ("train", "val", "test") for im in ds.load(split)["images"]]
    assert len(images) == 3
    for im in images:
        assert ds.read_channel(im, "depth").dtype == np.uint16
        assert im["scenario"] == "packed" and np.array(im["camera"]["K"]).shape == (3, 3)
    anns = [a for split in ("train", "val", "test") for a in ds.load(split)["annotations"]]
    assert anns and all(np.array(a["pose"]).shape == (4, 4) and "amodal_segmentation" in a
                        for a in anns)


def test_distractors_occlude_but_are_not_annotated():
    g = generator("scenes=piled", "scene.distractors=3", "background=textured")
    seen = 0
    for index in range(3):
        scene = g.compose(np.random.default_rng([1, index]), {"target": "Banana"})
        result = g.render(scene)
        s = g.to_sample(scene, result)
        assert len(s.instances) == len(scene.names) == 6  # distractors get no annotation
        assert result.num_objects == 6  # distractors are scenery: no id, no amodal mask
        for distractor in scene.distractors:
            alone = g._renderer.render([distractor], scene.cam_to_world, scene.lights)
            mask, near = alone.amodal[0], alone.amodal_depth[0]
            seen += int(mask.any())
            for j, inst in enumerate(s.instances):
                in_front = mask & result.amodal[j] & (near < result.amodal_depth[j] - 1e-3)
                assert not (inst.visible & in_front).any()  # hidden where the distractor is nearer
            # where the distractor is the nearest surface, no instance claims the pixel
            nearest = mask & (near <= result.depth + 1e-4)
            assert (result.instance_ids[nearest] == 0).all()
    assert seen > 0


def test_table_depth_fill_is_the_plane_under_the_camera():
    K = np.array([[100.0, 0, 20], [0, 100.0, 15], [0, 0, 1]])
    down = np.eye(4)
    down[:3, :3] = np.diag([1.0, -1.0, -1.0])  # OpenCV camera looking straight down (z = −z_world)
    down[2, 3] = 0.8
    depth = np.zeros((30, 40), np.float32)
    depth[5, 5] = 0.3  # an object pixel stays as rendered
    filled = ycb._fill_table_depth(depth, K, down)
    assert filled[5, 5] == np.float32(0.3)
    assert np.allclose(np.delete(filled.ravel(), 5 * 40 + 5), 0.8)
    tilted = down.copy()
    angle = np.radians(20)
    tilted[:3, :3] = down[:3, :3] @ np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)],
                                              [0, np.sin(angle), np.cos(angle)]])
    filled = ycb._fill_table_depth(np.zeros((30, 40), np.float32), K, tilted)
    # at the principal point the optical axis meets the table at 0.8 / cos(20°)
    assert np.isclose(filled[15, 20], 0.8 / np.cos(angle), rtol=1e-5)


# ----------------------------------------------------------------------------- real meshes

REAL_ROOT = Path(os.environ.get("CLUTTERKIT_YCB_ROOT") or
                 Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
                 / "pybullet-object-models-ycb")
real = pytest.mark.skipif(not REAL_ROOT.is_dir(), reason=f"real YCB meshes not found at "
                          f"{REAL_ROOT} (set CLUTTERKIT_YCB_ROOT to the PyBullet-layout folder)")
# That copy's README: which objects kept their visual mesh and a usable texture.
REAL_VISUAL = {"Banana", "CrackerBox", "FoamBrick", "GelatinBox", "MasterChefCan",
               "MustardBottle", "PottedMeatCan", "PowerDrill", "Scissors", "TomatoSoupCan"}
REAL_TEXTURED = {"Banana", "Scissors"}  # texture present *and* a visual mesh to carry it


@real
def test_real_pybullet_layout_falls_back_per_object_and_says_so():
    records = ycb_meshes.describe_models(ycb.OBJECT_NAMES, REAL_ROOT)
    for name, record in records.items():
        assert record["layout"] == "pybullet" and record["collision"] == "collision_vhacd.obj"
        assert ("absent" not in record["visual"]) == (name in REAL_VISUAL), (name, record)
        assert (not record["texture"].startswith("flat colour")) == (name in REAL_TEXTURED)
    urdf = ycb_meshes.read_urdf(REAL_ROOT / "YcbBanana" / "model.urdf")
    assert records["Banana"]["mass_kg"] == urdf.mass == pytest.approx(0.066)
    assert urdf.friction == pytest.approx(0.8)


@real
def test_real_meshes_load_in_metres_z_up_with_urdf_scale_and_origin():
    banana = ycb.load_ycb_model(REAL_ROOT, "Banana")
    assert banana.mesh.visual.kind == "texture" and len(banana.collision_parts) == 6
    clamp = ycb.load_ycb_model(REAL_ROOT, "MediumClamp")  # collision mesh stands in
    assert clamp.mesh.visual.kind == "vertex" and len(clamp.collision_parts) == 33
    mustard = ycb.load_ycb_model(REAL_ROOT, "MustardBottle")  # visual origin rpy 0 0 1.57
    raw = trimesh.load(REAL_ROOT / "YcbMustardBottle" / "textured_simple_reoriented.obj",
                       force="mesh", process=False)
    turned = trimesh.transform_points(raw.vertices, trimesh.transformations.euler_matrix(0, 0, 1.57))
    assert np.allclose(mustard.mesh.vertices, turned, atol=1e-9)
    can = ycb.load_ycb_model(REAL_ROOT, "MasterChefCan")  # URDF scale 0.7
    for model in (banana, clamp, mustard, can):
        spec = model.spec
        # real extents agree with Table 4.1's sizes, tallest axis up for standing objects
        assert np.allclose(sorted(model.mesh.extents * 1000), sorted(spec.size_mm), rtol=0.35), \
            (spec.name, model.mesh.extents)
        assert model.mass_kg == pytest.approx(spec.mass_g / 1000, rel=0.05)
    assert np.argmax(mustard.mesh.extents) == 2 and np.argmax(can.mesh.extents) == 2


@real
def test_real_meshes_render_and_settle_on_the_table():
    names = ["Banana", "MediumClamp", "MustardBottle"]
    g = generator(f"objects.root={REAL_ROOT}", f"objects.names=[{', '.join(names)}]",
                  "scenes=piled", "scene.piled_objects=3")
    s = sample(g, 0, target="Banana")
    assert sorted(i.category_id for i in s.instances) == sorted(ycb.BY_NAME[n].id for n in names)
    assert all(i.visible.sum() > 10 for i in s.instances)
    world_z = []
    scene = g.compose(np.random.default_rng([0, 0]), {"target": "Banana"})
    for name, pose in zip(scene.names, scene.poses, strict=True):
        verts = g.models[name].mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
        world_z.append(verts[:, 2].min())
    assert min(world_z) > -0.004 and max(world_z) < 0.1  # on the table, not sunk or flying
    assert g.manifest_fields()["objects"]["Banana"]["texture"] == "texture_map.png"


@real
def test_real_meshes_through_the_cli_and_the_card_says_what_was_used(tmp_path):
    from clutterkit.dataset import read_manifest
    from clutterkit.synth.card import CardStats, render_card

    out = tmp_path / "D"
    args = ["synth", "ycb", "--out", str(out), "--num", "2", "--workers", "1", "--quiet"]
    for s in [*SMALL, *FAST, f"objects.root={REAL_ROOT}", "objects.names=[Banana, Hammer]",
              "scenes=isolated", "scene.isolated_objects=2"]:
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    validate(out)
    g = ycb.build_generator(None, [f"objects.root={REAL_ROOT}", "objects.names=[Banana, Hammer]"])
    manifest = {**read_manifest(out), **g.manifest_fields()}
    card = render_card(manifest, CardStats(manifest))
    assert "| Banana | pybullet | textured_simple_reoriented.obj | texture_map.png |" in card
    assert "| Hammer | pybullet | collision_vhacd.obj (visual mesh textured_reoriented.obj " \
           "absent) | flat colour" in card
