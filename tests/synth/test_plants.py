import json

import cv2
import numpy as np
import pytest

from clutterkit.dataset import Dataset
from clutterkit.errors import UserError
from clutterkit.masks import decode_rle
from clutterkit.synth.cuttings import procedural_cuttings
from clutterkit.synth.plants import (
    OCCLUDED,
    REMAINS,
    SINGULARIZED,
    TARGET,
    build_generator,
)
from clutterkit.synth.runner import RunOptions, run


def generate(out, sets, num=20, **kw):
    return run(build_generator(None, sets, **kw),
               RunOptions(out=out, num=num, seed=1, workers=1, progress=False))


def all_records(root):
    ds = Dataset(root)
    for split in ds.splits():
        coco = ds.coco(split)
        for image in coco.dataset["images"]:
            yield image, sorted(coco.imgToAnns.get(image["id"], []), key=lambda a: a["id"])


def test_oos_range_is_met(tmp_path):
    generate(tmp_path / "d", ["size=[128,128]", "oos.range=[0.15,0.30]"], num=30)
    values = [image["oos"]["bbox"] for image, _ in all_records(tmp_path / "d")]
    inside = [0.15 <= v <= 0.30 for v in values]
    assert sum(inside) >= 0.95 * len(values)
    flagged = [image for image, _ in all_records(tmp_path / "d") if image.get("flags")]
    assert len(flagged) == len(values) - sum(inside)  # every miss is reported


def test_complex_fraction_is_met_exactly(tmp_path):
    generate(tmp_path / "d", ["size=[128,128]", "complex_fraction=0.3"], num=20)
    levels = [image["occlusion"] for image, _ in all_records(tmp_path / "d")]
    assert abs(levels.count("complex") - 6) <= 1
    assert levels.count("none") == 0


def test_class_rules_and_visible_partition_hold(tmp_path):
    generate(tmp_path / "d", ["size=[128,128]", "remains_rate=0.3"], num=12)
    seen = set()
    for _image, anns in all_records(tmp_path / "d"):
        by_id = {a["id"]: a for a in anns}
        amodal = {a["id"]: decode_rle(a["amodal_segmentation"]) for a in anns}
        for a in anns:
            above = [b for b in anns if b["depth_rank"] < a["depth_rank"]]
            expected_by = sorted(b["id"] for b in above if (amodal[b["id"]] & amodal[a["id"]]).any())
            assert a["occluded_by"] == expected_by
            hidden_by_above = np.zeros_like(amodal[a["id"]])
            for b in above:
                hidden_by_above |= amodal[b["id"]]
            assert np.array_equal(decode_rle(a["segmentation"]), amodal[a["id"]] & ~hidden_by_above)
            occludes = any(a["id"] in b["occluded_by"] for b in anns)
            if a["category_id"] != REMAINS:
                expected = OCCLUDED if a["occluded_by"] else TARGET if occludes else SINGULARIZED
                assert a["category_id"] == expected
            else:
                assert a["leaves"] in (0, 1, 2)  # a bare stem piece, one leaf or 1-2 leaves
            seen.add(a["category_id"])
            assert all(i in by_id for i in a["occluded_by"])
    assert seen == {TARGET, OCCLUDED, SINGULARIZED, REMAINS}


def rect_mask(shape, rect):
    cx, cy, w, h, theta = rect
    pts = cv2.boxPoints(((cx, cy), (w, h), theta))
    out = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(out, np.round(pts).astype(np.int32), 1)
    return out.astype(bool)


def test_ground_truth_grasps_sit_on_the_stem_with_clearance(tmp_path):
    generate(tmp_path / "d", ["size=[320,320]"], num=6)
    cfg = build_generator(None, ["size=[320,320]"]).config.grasp
    scale = 320 / 640
    checked = 0
    for _image, anns in all_records(tmp_path / "d"):
        for a in anns:
            if a["category_id"] not in (TARGET, SINGULARIZED):
                assert "grasp" not in a
                continue
            grasp = a["grasp"]
            if grasp is None:
                continue
            mask = decode_rle(a["amodal_segmentation"])
            cx, cy, w, h, theta = grasp["rect"]
            assert mask[int(round(cy)), int(round(cx))]  # the centre is on the cutting (stem)
            p1, p2 = np.array(grasp["points"])
            assert np.linalg.norm(p1 - p2) == pytest.approx(w, abs=0.05)
            # The fingertip's pixel (half-up rounding, as the generator marches) is off it;
            # the stored point has 2 decimals, so a point on a pixel edge may be either.
            pixels = {(int(np.floor(p1[1] + 0.5 + dy)), int(np.floor(p1[0] + 0.5 + dx)))
                      for dy in (-0.005, 0.005) for dx in (-0.005, 0.005)}
            assert not all(mask[y, x] for y, x in pixels) or w <= 2.5
            # The open gripper rectangle holds only a strip of stem crossing it along h.
            open_rect = [cx, cy, grasp["stem_width_px"] + 2 * cfg.clearance_px * scale,
                         h, theta]
            inside = mask & rect_mask(mask.shape, open_rect)
            ys, xs = np.nonzero(inside)
            t = np.radians(theta)
            across = (xs - cx) * np.cos(t) + (ys - cy) * np.sin(t)
            along = -(xs - cx) * np.sin(t) + (ys - cy) * np.cos(t)
            assert np.ptp(across) <= grasp["stem_width_px"] + 2.5
            assert np.ptp(along) >= 0.6 * h
            checked += 1
    assert checked >= 5


def _blob_image(path, colour):
    image = np.full((120, 160, 3), 200, np.uint8)
    cv2.ellipse(image, (50, 60), (30, 12), 20, 0, 360, colour, -1)
    cv2.ellipse(image, (115, 60), (25, 15), -30, 0, 360, colour, -1)
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    polys = []
    for centre, axes, angle in (((50, 60), (30, 12), 20), ((115, 60), (25, 15), -30)):
        pts = cv2.ellipse2Poly(centre, axes, angle, 0, 360, 10)
        polys.append(pts.astype(float).tolist())
    return polys


def _uses_colour(root, colour):
    ds = Dataset(root)
    coco = ds.coco("train")
    image = ds.read_image(coco.dataset["images"][0])
    return (np.abs(image.astype(int) - np.array(colour)).sum(axis=-1) < 40).sum()


def test_coco_source_is_read_and_used(tmp_path):
    polys = _blob_image(tmp_path / "real.png", (20, 20, 230))
    coco = {"images": [{"id": 1, "file_name": "real.png", "height": 120, "width": 160}],
            "categories": [{"id": 7, "name": "Target Cutting"}],
            "annotations": [{"id": k + 1, "image_id": 1, "category_id": 7, "iscrowd": 0,
                             "segmentation": [sum(p, [])]} for k, p in enumerate(polys)]}
    (tmp_path / "real.json").write_text(json.dumps(coco))
    gen = build_generator(None, ["size=[128,128]", "remains_rate=0"],
                          source=f"coco:{tmp_path / 'real.json'}")
    assert len(gen.sources) == 2
    generate(tmp_path / "d", ["size=[128,128]", "remains_rate=0"], num=3,
             source=f"coco:{tmp_path / 'real.json'}")
    assert _uses_colour(tmp_path / "d", (20, 20, 230)) > 100
    for _image, anns in all_records(tmp_path / "d"):
        assert all(a.get("grasp") is None for a in anns)  # no stem geometry for real instances


def test_labelme_source_is_read_and_used(tmp_path):
    folder = tmp_path / "lm"
    folder.mkdir()
    polys = _blob_image(folder / "a.png", (230, 20, 200))
    shapes = [{"label": "Singularized Cutting", "points": p, "shape_type": "polygon"} for p in polys]
    shapes.append({"label": "Occluded Cutting", "points": polys[0], "shape_type": "polygon"})
    (folder / "a.json").write_text(json.dumps({"imagePath": "a.png", "shapes": shapes,
                                               "imageHeight": 120, "imageWidth": 160}))
    gen = build_generator(None, ["size=[128,128]"], source=f"labelme:{folder}")
    assert len(gen.sources) == 2  # the Occluded Cutting is not a complete instance
    generate(tmp_path / "d", ["size=[128,128]", "remains_rate=0"], num=3, source=f"labelme:{folder}")
    assert _uses_colour(tmp_path / "d", (230, 20, 200)) > 100


def test_bad_sources_name_file_and_field(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        build_generator(None, [], source=f"coco:{tmp_path / 'missing.json'}")
    bad = tmp_path / "bad.json"
    bad.write_text('{"images": [], "annotations": [')
    with pytest.raises(UserError, match="bad.json: not valid JSON"):
        build_generator(None, [], source=f"coco:{bad}")
    bad.write_text('{"images": [], "annotations": []}')
    with pytest.raises(UserError, match="missing field 'categories'"):
        build_generator(None, [], source=f"coco:{bad}")
    with pytest.raises(UserError, match="coco:FILE or labelme:DIR"):
        build_generator(None, [], source="png:x")


def test_config_presets_load_and_generate(tmp_path):
    from pathlib import Path

    presets = sorted(Path(__file__).parents[2].glob("configs/synth/plants*.yaml"))
    assert presets
    for preset in presets:
        gen = build_generator(preset, ["size=[128,128]"])
        plan = gen.plan(4, 0)
        sample = gen.generate(0, np.random.default_rng([0, 0]), plan[0])
        assert sample.instances and sample.fields["oos"]


def test_procedural_cuttings_paint_exactly_their_masks():
    """Every painted pixel is in the mask and every mask pixel is painted: no holes where a
    cutting's own leaves overlap, no colour outside the mask; stems lie inside masks."""
    rng = np.random.default_rng(3)
    count = 40
    remains = rng.random(count) < 0.3
    cuts = procedural_cuttings(rng, 0.5, remains, rng.random(count) < 0.5,
                               rng.uniform(0, 360, count), rng.uniform(0.8, 1.2, count))
    assert len(cuts) == count
    for cut, piece in zip(cuts, remains, strict=True):
        assert cut.rgb.shape[:2] == cut.mask.shape
        assert np.array_equal(cut.rgb.any(axis=2), cut.mask)
        assert cut.remains == piece  # a full cutting has 3-12 leaves, never a Remains
        if cut.stem is not None:
            assert not (cut.stem & ~cut.mask).any() and cut.stem.any()
            inside = (cut.stem_line >= 0).all() and (cut.stem_line[:, ::-1] < cut.mask.shape).all()
            assert inside and len(cut.stem_width) == len(cut.stem_line)
        assert cut.leaves in ((0, 1, 2) if piece else range(3, 13))
