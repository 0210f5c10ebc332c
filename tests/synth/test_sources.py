"""LabelMe and COCO sources read by their formats' rules, source labels, provenance, card.

Fixtures follow the formats' documentation: LabelMe JSON as the labelme tool (5.x) writes it
(``version``, ``flags``, ``shapes`` with ``label``/``points``/``group_id``/``description``/
``shape_type``/``flags``/``mask``, ``imagePath``, ``imageData``, ``imageHeight``,
``imageWidth``), and COCO instances with polygons, uncompressed and compressed RLE.
"""

import base64
import json
import math

import cv2
import numpy as np
import pytest
from pycocotools import mask as mask_utils

from clutterkit.dataset import Dataset, read_manifest
from clutterkit.errors import UserError
from clutterkit.synth.card import CardStats, render_card
from clutterkit.synth.plants import build_generator
from clutterkit.synth.runner import RunOptions, run
from clutterkit.synth.sources import read_source

H, W = 120, 160


def write_png(path, image):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def photo(seed=0):
    """A textured RGB photo stand-in, (H, W, 3) uint8, no pixel pure black."""
    rng = np.random.default_rng(seed)
    return rng.integers(30, 250, (H, W, 3), dtype=np.uint8)


def shape(label, points, shape_type="polygon", group_id=None, mask=None):
    return {"label": label, "points": [[float(x), float(y)] for x, y in points],
            "group_id": group_id, "description": "", "shape_type": shape_type, "flags": {},
            "mask": mask}


def labelme_file(path, shapes, image_path=None, image_data=None):
    record = {"version": "5.4.1", "flags": {}, "shapes": shapes, "imagePath": image_path,
              "imageData": image_data, "imageHeight": H, "imageWidth": W}
    path.write_text(json.dumps(record, indent=2))


def png_b64(array):
    ok, data = cv2.imencode(".png", array)
    assert ok
    return base64.b64encode(data.tobytes()).decode("ascii")


def square(x0, y0, side):
    return [(x0, y0), (x0 + side, y0), (x0 + side, y0 + side), (x0, y0 + side)]


@pytest.fixture
def labelme_folder(tmp_path):
    """Two LabelMe files in ann/, images in a sibling images/ folder or embedded."""
    ann = tmp_path / "ann"
    ann.mkdir()
    write_png(tmp_path / "images" / "a.png", photo(0))
    small = np.zeros((9, 12), np.uint8)
    small[2:7, 3:10] = 1  # 5 x 7 = 35 pixels
    shapes_a = [
        # one sofa drawn as three polygons with one group_id: one instance
        shape("sofa", square(10, 10, 10), group_id=1),
        shape("sofa", square(30, 10, 10), group_id=1),
        shape("sofa", square(50, 10, 10), group_id=1),
        # same label, group_id null: two instances of their own
        shape("sofa", square(10, 60, 8)),
        shape("sofa", square(30, 60, 8)),
        # a rectangle given by 2 points, dragged from bottom-right to top-left
        shape("box", [(99, 49), (80, 40)], "rectangle"),
        # a circle: centre and a point on its rim (radius 10)
        shape("ball", [(130, 90), (140, 90)], "circle"),
        # a mask shape: base64 PNG, placed at the box its two points give
        shape("blob", [(100, 100), (111, 108)], "mask", mask=png_b64(small * 255)),
        # no area: skipped and counted
        shape("edge", [(0, 0), (20, 20)], "line"),
        shape("edge", [(0, 0), (20, 20), (30, 5)], "linestrip"),
        shape("dot", [(5, 5)], "point"),
        shape("__ignore__", square(60, 60, 20)),
    ]
    labelme_file(ann / "a.json", shapes_a, image_path="../images/a.png")
    embedded = photo(1)
    ok, data = cv2.imencode(".png", cv2.cvtColor(embedded, cv2.COLOR_RGB2BGR))
    labelme_file(ann / "b.json", [shape("sofa", square(5, 5, 20))],
                 image_path="gone.png", image_data=base64.b64encode(data.tobytes()).decode())
    return ann, small


def by_label(read):
    out = {}
    for cut in read.cutouts:
        out.setdefault(cut.label, []).append(cut)
    return out


def test_labelme_groups_shape_types_and_skips(labelme_folder):
    folder, small = labelme_folder
    read = read_source(f"labelme:{folder}", None)
    cuts = by_label(read)
    assert sorted(cuts) == ["ball", "blob", "box", "sofa"]
    sofas = sorted(cuts["sofa"], key=lambda c: -c.area)
    assert len(sofas) == 4  # grouped three, two ungrouped, one in b.json
    # PIL fills polygons with their outline: (side + 1)^2 pixels per square
    assert [c.area for c in sofas] == [21 * 21, 3 * 11 * 11, 9 * 9, 9 * 9]
    assert sofas[1].mask.shape == (11, 51)  # the group: three squares in one instance
    box = cuts["box"][0]
    assert box.mask.shape == (10, 20) and box.mask.all()  # inclusive corners, any order
    ball = cuts["ball"][0]
    assert abs(ball.area - math.pi * 10 ** 2) < 0.12 * math.pi * 10 ** 2
    assert ball.mask.shape in ((21, 21), (20, 20), (22, 22))
    blob = cuts["blob"][0]
    assert blob.area == 35 and np.array_equal(blob.mask, small[2:7, 3:10].astype(bool))
    record = read.record
    assert record["images"] == 2 and record["instances"] == 7
    assert record["skipped"] == {"__ignore__": 1, "shape type line": 1,
                                 "shape type linestrip": 1, "shape type point": 1}
    assert record["labels"] == {"ball": 1, "blob": 1, "box": 1, "sofa": 4}


def test_labelme_colours_come_from_the_right_image(labelme_folder, tmp_path):
    folder, _ = labelme_folder
    read = read_source(f"labelme:{folder / 'b.json'}", None)  # imageData, imagePath missing
    (cut,) = read.cutouts
    assert np.array_equal(cut.rgb[cut.mask], photo(1)[5:26, 5:26][cut.mask])
    read = read_source(f"labelme:{folder / 'a.json'}", ["box"])  # imagePath in ../images
    (box,) = read.cutouts
    assert np.array_equal(box.rgb, photo(0)[40:50, 80:100])
    assert read.record["skipped"]["label not selected"] == 5  # 3 sofas, ball, blob


def test_seed_class_names_give_complete_instances_only(tmp_path):
    write_png(tmp_path / "p.png", photo(2))
    labelme_file(tmp_path / "p.json", [shape("Singularized Cutting", square(10, 10, 20)),
                                       shape("Occluded Cutting", square(50, 10, 20)),
                                       shape("Remains", square(90, 10, 10))], image_path="p.png")
    read = read_source(f"labelme:{tmp_path}", None, complete_seed_classes=(
        "Singularized Cutting", "Target Cutting"))
    assert [c.label for c in read.cutouts] == ["Singularized Cutting"]
    assert len(read_source(f"labelme:{tmp_path}", None).cutouts) == 3


def test_bad_labelme_input_names_file_and_field(tmp_path):
    write_png(tmp_path / "p.png", photo(0))
    labelme_file(tmp_path / "p.json", [shape("x", [(1, 1), (5, 5)])], image_path="p.png")
    with pytest.raises(UserError, match=r"p.json: shapes\[0\]: a polygon needs at least 3"):
        read_source(f"labelme:{tmp_path}", None)
    labelme_file(tmp_path / "p.json", [shape("x", [(1, 1), (5, 5)], "cuboid")], image_path="p.png")
    with pytest.raises(UserError, match="shape_type 'cuboid'"):
        read_source(f"labelme:{tmp_path}", None)
    labelme_file(tmp_path / "p.json", [shape("x", square(1, 1, 9))], image_path="q.png")
    with pytest.raises(UserError, match="q.png is missing"):
        read_source(f"labelme:{tmp_path}", None)
    labelme_file(tmp_path / "p.json", [shape("x", square(1, 1, 9))], image_path="p.png")
    with pytest.raises(UserError, match=r"no instances of \['dog'\] \(labels found: 'x'\); set "
                                        r"source_categories"):
        read_source(f"labelme:{tmp_path}", ["dog"])


def uncompressed_counts(mask):
    """COCO uncompressed RLE counts: run lengths of the column-major mask, 0s first."""
    column = mask.ravel(order="F").astype(int)
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(column)) + 1, [column.size]])
    counts = np.diff(bounds).tolist()
    return [0] + counts if column[0] else counts


def coco_file(tmp_path):
    """A COCO file: a two-part polygon, an uncompressed and a compressed RLE, a crowd."""
    write_png(tmp_path / "images" / "c.png", photo(3))
    rle_mask = np.zeros((H, W), np.uint8)
    rle_mask[20:40, 100:130] = 1
    rle_mask[25:30, 110:115] = 0  # a hole polygons could not express
    compressed = mask_utils.encode(np.asfortranarray(rle_mask))
    counts = uncompressed_counts(rle_mask)
    other = np.zeros((H, W), np.uint8)
    other[70:100, 10:25] = 1
    data = {
        "info": {}, "licenses": [{"id": 3, "name": "CC BY-SA 4.0", "url": "https://x"}],
        "images": [{"id": 9, "file_name": "c.png", "height": H, "width": W, "license": 3}],
        "categories": [{"id": 1, "name": "cup"}, {"id": 2, "name": "lid"}],
        "annotations": [
            {"id": 1, "image_id": 9, "category_id": 1, "iscrowd": 0,
             "segmentation": [sum(map(list, square(10, 10, 20)), []),
                              sum(map(list, square(40, 10, 20)), [])]},
            {"id": 2, "image_id": 9, "category_id": 2, "iscrowd": 0,
             "segmentation": {"size": [H, W], "counts": counts}},
            {"id": 3, "image_id": 9, "category_id": 2, "iscrowd": 0,
             "segmentation": {"size": [H, W], "counts": compressed["counts"].decode()}},
            {"id": 5, "image_id": 9, "category_id": 1, "iscrowd": 0, "segmentation": []},
            {"id": 4, "image_id": 9, "category_id": 1, "iscrowd": 1,
             "segmentation": mask_utils.encode(np.asfortranarray(other))["counts"].decode()},
        ]}
    (tmp_path / "c.json").write_text(json.dumps(data))
    return tmp_path / "c.json", rle_mask


def test_coco_polygons_rle_and_crowds(tmp_path):
    path, rle_mask = coco_file(tmp_path)
    read = read_source(f"coco:{path}", None)
    cups = [c for c in read.cutouts if c.label == "cup"]
    lids = [c for c in read.cutouts if c.label == "lid"]
    assert len(cups) == 1 and len(lids) == 2
    assert cups[0].mask.shape[1] > 45  # both polygon parts in one instance
    expected = rle_mask[20:40, 100:130].astype(bool)
    for lid in lids:  # uncompressed and compressed RLE give the same exact mask
        assert np.array_equal(lid.mask, expected)
        assert np.array_equal(lid.rgb[lid.mask], photo(3)[20:40, 100:130][expected])
    assert read.record["skipped"] == {"iscrowd": 1, "no segmentation": 1}
    assert read.record["licenses"] == ["CC BY-SA 4.0"]
    assert read.record["images"] == 1 and read.record["instances"] == 3


def generate(out, sets, **kw):
    gen = build_generator(None, ["size=[128,128]", "instances=[2,4]", "complex_fraction=0"]
                          + sets, **kw)
    run(gen, RunOptions(out=out, num=4, seed=2, workers=1, progress=False))
    return gen


def test_any_labels_work_without_source_categories(labelme_folder, tmp_path):
    folder, _ = labelme_folder
    gen = generate(tmp_path / "d", [], source=f"labelme:{folder}")
    assert len(gen.sources) == 7
    names = [c["name"] for c in read_manifest(tmp_path / "d")["categories"]]
    assert names[:4] == ["Target Cutting", "Occluded Cutting", "Singularized Cutting", "Remains"]


def test_keep_gives_the_users_categories(labelme_folder, tmp_path):
    folder, _ = labelme_folder
    realism = ["blend.poisson=1", "blend.motion=1", "truncation.rate=0.5", "distractors.count=[1,2]"]
    gen = generate(tmp_path / "d", ["source_labels=keep", *realism], source=f"labelme:{folder}")
    cats = read_manifest(tmp_path / "d")["categories"]
    assert [c["name"] for c in cats] == ["ball", "blob", "box", "sofa", "background"]
    assert gen.categories() == cats
    ds = Dataset(tmp_path / "d")
    names = {c["id"]: c["name"] for c in cats}
    seen = 0
    for split in ds.splits():
        for ann in ds.load(split)["annotations"]:
            assert names[ann["category_id"]] == ann["source_label"]
            assert ann["source"] == 0 and "grasp" not in ann
            assert ann["blend"] in ("none", "poisson", "motion") and ann["truncation"] <= 0.25
            seen += 1
    assert seen > 0
    with pytest.raises(UserError, match="keep needs --source"):
        build_generator(None, ["source_labels=keep"])


def test_provenance_and_card_for_sourced_data(tmp_path, labelme_folder):
    folder, _ = labelme_folder
    coco_path, _ = coco_file(tmp_path / "coco")
    gen = build_generator(None, ["size=[128,128]", "instances=[2,4]", "complex_fraction=0"],
                          source=[f"labelme:{folder}", f"coco:{coco_path}"])
    run(gen, RunOptions(out=tmp_path / "d", num=4, seed=2, workers=1, progress=False))
    sources = gen.manifest_fields()["sources"]
    assert [(s["format"], s["instances"], s["images"]) for s in sources] == [
        ("labelme", 7, 2), ("coco", 3, 1)]
    assert sources[1]["skipped"] == {"iscrowd": 1, "no segmentation": 1}
    manifest = read_manifest(tmp_path / "d")
    assert manifest["sources"] == sources  # the runner records the generator's fields
    stats = CardStats(manifest)
    ds = Dataset(tmp_path / "d")
    for split in ds.splits():
        data = ds.load(split)
        anns = {}
        for ann in data["annotations"]:
            anns.setdefault(ann["image_id"], []).append(ann)
        for image in data["images"]:
            stats.add({"split": split, "image": image, "annotations": anns.get(image["id"], [])})
    card = render_card(manifest, stats)
    assert "license: other" in card and "inherits the sources' licence (CC BY-SA 4.0)" in card
    assert "source_datasets:\n- extended|labelme:" in card and "original" not in card.split("---")[1]
    assert "procedural *Vaccinium*" not in card and "Built-in instances" not in card
    assert f"| instances | coco | `{coco_path}` | 1 | 3 | `iscrowd` 1, `no segmentation` 1 |" in card
    chosen = {**manifest, "config": {**manifest["config"], "card": {"license": "cc0-1.0"}}}
    assert "license: cc0-1.0" in render_card(chosen, stats)
    written = (tmp_path / "d" / "card.md").read_text()
    assert written == card


def test_windows_image_path_and_distractor_source(tmp_path, labelme_folder):
    folder, _ = labelme_folder
    win = tmp_path / "win"
    win.mkdir()
    labelme_file(win / "w.json", [shape("cup", square(20, 20, 30))],
                 image_path="..\\images\\a.png")
    (cut,) = read_source(f"labelme:{win}", None).cutouts
    assert np.array_equal(cut.rgb, photo(0)[20:51, 20:51])
    gen = build_generator(None, ["size=[128,128]", "distractors.count=[1,2]",
                                 f"distractors.source=labelme:{win}"])
    (record,) = gen.manifest_fields()["sources"]
    assert record["use"] == "distractors" and record["instances"] == 1
    s = gen.generate(0, np.random.default_rng([0, 0]), gen.plan(1, 0)[0])
    assert 1 <= s.fields["distractors"] <= 2
    assert all(i.fields.get("source") is None for i in s.instances)  # not annotated


def test_cli_source_is_repeatable(tmp_path, labelme_folder):
    from typer.testing import CliRunner

    from clutterkit.cli import app

    folder, _ = labelme_folder
    coco_path, _ = coco_file(tmp_path / "coco")
    result = CliRunner().invoke(app, [
        "synth", "plants", "--out", str(tmp_path / "d"), "--num", "3", "--workers", "1",
        "--quiet", "--set", "size=[128,128]", "--set", "instances=[2,4]",
        "--source", f"labelme:{folder}", "--source", f"coco:{coco_path}"])
    assert result.exit_code == 0, result.output
    sources = read_manifest(tmp_path / "d")["sources"]
    assert [(s["format"], s["instances"]) for s in sources] == [("labelme", 7), ("coco", 3)]
