"""``clutterkit export yolo`` and ``export labelme`` (issue 29): polygons from masks, the two
layouts, the awkward masks (several parts, a hole, crowd, empty), the inputs (fused, depth),
bad input (exit 2, one line, nothing written) and the LabelMe round trip through the
plant generator's reader.

The crafted dataset (48×40 px, written through the real writer, then two annotations added
by hand): categories ``background`` (id 1, stuff), ``a`` (id 3), ``b`` (id 7), so the YOLO
classes are a → 0, b → 1. Image 1 (train): ``a`` in two parts, ``b`` a square with a 2×2
hole. Image 2 (train): ``a`` a disc, plus a crowd and an empty annotation. Image 3 (val):
``b`` a rectangle. Image 4 (test): no instance.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import typer
import yaml
from typer.testing import CliRunner

from clutterkit.dataset import Dataset, Instance, Sample, read_png
from clutterkit.masks import decode_rle, encode_rle
from clutterkit.synth.export import (
    EXPORT_INPUTS,
    depth_to_uint8,
    join_parts,
    mask_iou,
    polygons_mask,
    trace_mask,
    yolo_line,
    yolo_line_mask,
)
from clutterkit.synth.export_cli import ExportInput, register_export
from clutterkit.synth.sources import read_source

SHAPE = (40, 48)
CATEGORIES = [{"id": 1, "name": "background", "supercategory": "x", "isthing": 0},
              {"id": 3, "name": "a", "supercategory": "x", "isthing": 1},
              {"id": 7, "name": "b", "supercategory": "x", "isthing": 1}]
ROUND_TRIP_IOU = 0.95
"""Least IoU of a LabelMe round trip's mask with the dataset's (only the square with the
2×2 hole, 192/196 = 0.980, is below 1: holes are filled)."""

runner = CliRunner()
export_app = typer.Typer()
register_export(export_app)


@export_app.callback()
def _group() -> None:
    """A stand-in for ``clutterkit export`` (the root CLI mounts the same commands)."""


def export(*args):
    return runner.invoke(export_app, [str(a) for a in args])


def refused(result, *words: str) -> str:
    """Assert exit code 2 and one output line, ``error: …`` holding ``words``."""
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def box(y0, y1, x0, x1):
    mask = np.zeros(SHAPE, bool)
    mask[y0:y1, x0:x1] = True
    return mask


def disc(cx, cy, r):
    mask = np.zeros(SHAPE, np.uint8)
    cv2.circle(mask, (cx, cy), r, 1, -1)
    return mask.astype(bool)


def two_parts():
    return box(2, 10, 2, 10) | box(2, 10, 20, 28)


def holed():
    return box(20, 34, 4, 18) & ~box(26, 28, 10, 12)


def sample(instances, k):
    image = np.full(SHAPE + (3,), 30 * k, np.uint8)
    depth = np.where(box(0, 40, 0, 24), 600 + k, 900).astype(np.uint16)
    depth[0, 0] = 0  # no reading
    return Sample(image=image, instances=[Instance(c, m, m) for c, m in instances],
                  channels={"depth": depth, "fused": np.full(SHAPE + (3,), 5 * k, np.uint8)},
                  stuff_category_id=1)


@pytest.fixture
def crafted(tmp_path, write_dataset):
    """The crafted dataset of the module doc."""
    root = write_dataset(tmp_path / "D", [
        sample([(3, two_parts()), (7, holed())], 0),
        sample([(3, disc(34, 12, 7))], 1),
        sample([(7, box(5, 30, 30, 44))], 2),
        sample([], 3),
    ], CATEGORIES, ["train", "train", "val", "test"])
    path = root / "annotations" / "instances_train.json"
    data = json.loads(path.read_text())
    crowd = {"id": 100, "image_id": 2, "category_id": 3, "area": 16, "bbox": [0, 0, 4, 4],
             "iscrowd": 1, "segmentation": {"size": list(SHAPE), "counts": [0, 4, 1916]}}
    empty = {"id": 101, "image_id": 2, "category_id": 7, "area": 0, "bbox": [0, 0, 0, 0],
             "iscrowd": 0, "segmentation": encode_rle(np.zeros(SHAPE, bool))}
    data["annotations"] += [crowd, empty]
    path.write_text(json.dumps(data))
    return root


def labels(folder: Path) -> dict[str, list[list[float]]]:
    return {p.stem: [[float(v) for v in line.split()] for line in p.read_text().splitlines()]
            for p in sorted(folder.glob("*.txt"))}


# ----------------------------------------------------------------------------- polygons


def test_parts_are_joined_by_a_bridge_there_and_back():
    mask = two_parts()
    traced = trace_mask(mask)
    assert len(traced.parts) == 2 and not traced.holes
    joined = join_parts(traced.parts)
    assert len(joined) == sum(len(p) for p in traced.parts) + 2  # both bridge ends twice
    drawn = polygons_mask([joined], SHAPE)
    assert (drawn & mask).sum() == mask.sum()
    bridge = drawn & ~mask  # one row of the 10-pixel gap between the squares, nothing else
    assert bridge.sum() == 10 and len(np.unique(np.nonzero(bridge)[0])) == 1
    three = mask | box(30, 33, 5, 8)
    assert (polygons_mask([join_parts(trace_mask(three).parts)], SHAPE) >= three).all()


def test_holes_are_filled_and_tiny_parts_padded():
    traced = trace_mask(holed())
    assert traced.holes and len(traced.parts) == 1
    assert polygons_mask(traced.parts, SHAPE).sum() == holed().sum() + 4
    dot = np.zeros(SHAPE, bool)
    dot[7, 9] = True
    (part,) = trace_mask(dot).parts
    assert part.shape == (3, 2) and polygons_mask([part], SHAPE).sum() == 1
    assert trace_mask(np.zeros(SHAPE, bool)) is None


def test_yolo_lines_are_normalised_and_rasterise_back_as_ultralytics_does():
    mask = disc(20, 15, 9)
    (part,) = trace_mask(mask).parts
    line = yolo_line(4, part, SHAPE[1], SHAPE[0])
    values = np.array(line.split()[1:], float)
    assert line.split()[0] == "4" and len(values) >= 6 and len(values) % 2 == 0
    assert 0 <= values.min() and values.max() <= 1
    assert mask_iou(yolo_line_mask(line, SHAPE[1], SHAPE[0]), mask) == 1.0
    edge = box(0, 40, 47, 48)  # the last column: x = (47 + 0.5) / 48 < 1
    (part,) = trace_mask(edge).parts
    assert (yolo_line_mask(yolo_line(0, part, 48, 40), 48, 40) == edge).all()


def test_depth_becomes_8_bit_by_its_own_range():
    depth = np.array([[0, 500], [750, 1000]], np.uint16)
    assert depth_to_uint8(depth).tolist() == [[0, 1], [128, 255]]
    assert depth_to_uint8(np.zeros((2, 2), np.uint16)).max() == 0
    assert depth_to_uint8(np.full((2, 2), 700, np.uint16)).tolist() == [[1, 1], [1, 1]]


# ----------------------------------------------------------------------------- YOLO


def test_yolo_layout_labels_and_summary(crafted, tmp_path):
    out = tmp_path / "Y"
    result = export("yolo", crafted, "--out", out, "--quiet")
    assert result.exit_code == 0, result.output
    line = result.output.strip()
    assert "\n" not in line and line.startswith("wrote 4 instances of 4 images")
    for part in ("1 multi-part", "1 with holes", "skipped 1 crowd, 1 empty", "IoU median",
                 "worst 1 %"):
        assert part in line, line
    images = sorted(p.relative_to(out).as_posix() for p in (out / "images").rglob("*.png"))
    assert images == ["images/test/000003.png", "images/train/000000.png",
                      "images/train/000001.png", "images/val/000002.png"]
    link = out / "images" / "train" / "000000.png"
    assert link.is_symlink() and Path(os.readlink(link)) == (crafted / "images/000000.png").resolve()
    train = labels(out / "labels" / "train")
    assert [row[0] for row in train["000000"]] == [0, 1] and [r[0] for r in train["000001"]] == [0]
    assert labels(out / "labels" / "val")["000002"][0][0] == 1
    assert (out / "labels" / "test" / "000003.txt").read_text() == ""  # a background image
    for rows in train.values():
        for row in rows:
            assert len(row) >= 7 and len(row) % 2 == 1 and 0 <= min(row[1:]) <= max(row[1:]) <= 1
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert data == {"path": str(out.resolve()), "train": "images/train", "val": "images/val",
                    "test": "images/test", "names": {0: "a", 1: "b"}}
    disc_line = " ".join(str(v) for v in train["000001"][0])
    assert mask_iou(yolo_line_mask(disc_line, 48, 40), disc(34, 12, 7)) == 1.0


def test_yolo_copy_and_the_other_inputs(crafted, tmp_path):
    assert export("yolo", crafted, "--out", tmp_path / "C", "--copy", "-q").exit_code == 0
    copied = tmp_path / "C" / "images" / "val" / "000002.png"
    assert not copied.is_symlink() and copied.read_bytes() == (crafted / "images/000002.png").read_bytes()
    assert export("yolo", crafted, "--out", tmp_path / "F", "--input", "fused", "-q").exit_code == 0
    fused = tmp_path / "F" / "images" / "train" / "000001.png"
    assert Path(os.readlink(fused)) == (crafted / "fused" / "000001.png").resolve()
    result = export("yolo", crafted, "--out", tmp_path / "Z", "--input", "depth", "-q")
    assert result.exit_code == 0 and "depth as 8-bit" in result.output
    depth8 = read_png(tmp_path / "Z" / "images" / "train" / "000000.png", color=False)
    assert depth8.dtype == np.uint8 and depth8.shape == SHAPE
    assert depth8[0, 0] == 0 and depth8[5, 5] == 1 and depth8[5, 40] == 255
    assert labels(tmp_path / "Z" / "labels" / "train") == labels(tmp_path / "F" / "labels" / "train")
    assert set(ExportInput.__args__) == set(EXPORT_INPUTS)


def test_bad_input_exits_2_in_one_line_and_writes_nothing(crafted, tmp_path, make_toy_dataset):
    out = tmp_path / "Y"
    refused(export("yolo", tmp_path, "--out", out), "not a clutterkit dataset")
    plain = make_toy_dataset(tmp_path / "plain", channels=False)
    refused(export("yolo", plain, "--out", out, "--input", "fused"), "--input fused",
            "no fused/ images")
    refused(export("labelme", crafted, "--out", out, "--split", "nope"), "--split")
    one = make_toy_dataset(tmp_path / "one", n=1)
    refused(export("labelme", one, "--out", out, "--split", "val"), "no val images")
    refused(export("yolo", crafted, "--out", crafted), "is or holds the input")
    refused(export("yolo", crafted, "--out", crafted / "yolo"), "inside the clutterkit dataset")
    assert not out.exists() and not (crafted / "yolo").exists()
    bad = crafted / "annotations" / "instances_val.json"
    data = json.loads(bad.read_text())
    data["annotations"][0]["segmentation"]["counts"] = "!!"
    bad.write_text(json.dumps(data))
    refused(export("yolo", crafted, "--out", out), "instances_val.json", "segmentation")
    assert not out.exists()


def test_an_existing_out_needs_overwrite_which_replaces_only_an_export(crafted, tmp_path):
    out = tmp_path / "Y"
    assert export("yolo", crafted, "--out", out, "-q").exit_code == 0
    refused(export("yolo", crafted, "--out", out), "--overwrite")
    refused(export("labelme", crafted, "--out", out, "--overwrite"), "not a labelme-export")
    (out / "labels" / "train.cache").write_text("ultralytics' cache")  # inside an owned folder
    assert export("yolo", crafted, "--out", out, "--copy", "--overwrite", "-q").exit_code == 0
    assert not (out / "images" / "train" / "000000.png").is_symlink()
    (out / "notes.txt").write_text("mine")
    refused(export("yolo", crafted, "--out", out, "--overwrite"), "notes.txt")


def test_a_dataset_without_val_still_trains(make_toy_dataset, tmp_path):
    one = make_toy_dataset(tmp_path / "one", n=1)  # a train split only
    assert export("yolo", one, "--out", tmp_path / "Y", "-q").exit_code == 0
    text = (tmp_path / "Y" / "data.yaml").read_text()
    assert "no val images" in text and yaml.safe_load(text)["val"] == "images/train"
    assert yaml.safe_load(text)["names"] == {0: "thing"}  # the stuff background is no class


def test_the_root_cli_mounts_the_exports():
    from clutterkit.cli import app

    for name in ("yolo", "labelme"):
        result = runner.invoke(app, ["export", name, "--help"])
        assert result.exit_code == 0 and "--out" in result.output


def test_register_stays_cheap():
    code = ("import sys; import clutterkit.synth.export_cli; "
            "print(sorted(m for m in ('numpy', 'cv2', 'pycocotools') if m in sys.modules))")
    found = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout.strip()
    assert found == "[]"


# ----------------------------------------------------------------------------- LabelMe


def test_labelme_files_and_the_round_trip(crafted, tmp_path):
    out = tmp_path / "L"
    result = export("labelme", crafted, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    assert "wrote 4 images" in result.output and "skipped 1 crowd, 1 empty" in result.output
    assert sorted(p.name for p in out.iterdir() if p.name != ".clutterkit.json") == [
        f"00000{k}.{ext}" for k in range(4) for ext in ("json", "png")]
    record = json.loads((out / "000000.json").read_text())
    assert {k: record[k] for k in ("imagePath", "imageData", "imageHeight", "imageWidth",
                                   "flags")} == {"imagePath": "000000.png", "imageData": None,
                                                 "imageHeight": 40, "imageWidth": 48, "flags": {}}
    assert isinstance(record["version"], str)
    shapes = record["shapes"]
    assert [(s["label"], s["shape_type"]) for s in shapes] == [("a", "polygon")] * 2 + [
        ("b", "polygon")]
    assert shapes[0]["group_id"] == shapes[1]["group_id"] != shapes[2]["group_id"]
    assert all(s["flags"] == {} and len(s["points"]) >= 3 for s in shapes)
    assert not (out / "000000.png").is_symlink()
    assert json.loads((out / "000003.json").read_text())["shapes"] == []

    read = read_source(f"labelme:{out}", None)  # what `synth plants --source` reads
    ds = Dataset(crafted)
    originals = [decode_rle(a["segmentation"]) for split in ("train", "val")
                 for a in sorted(ds.load(split)["annotations"], key=lambda a: a["id"])
                 if not a["iscrowd"] and a["area"]]
    assert [c.label for c in read.cutouts] == ["a", "b", "a", "b"]
    ious = []
    for cut, mask in zip(read.cutouts, originals, strict=True):
        ys, xs = np.nonzero(mask)
        crop = mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
        assert cut.mask.shape == crop.shape
        ious.append(mask_iou(cut.mask, crop))
    assert min(ious) >= ROUND_TRIP_IOU and ious.count(1.0) == 3, ious


def test_labelme_split_link_and_the_plant_generator_reads_it(crafted, tmp_path):
    from clutterkit.synth.plants import build_generator

    out = tmp_path / "L"
    result = export("labelme", crafted, "--out", out, "--split", "val", "--link", "-q")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.glob("0*")) == ["000002.json", "000002.png"]
    assert (out / "000002.png").is_symlink()
    generator = build_generator(None, ["size=[64,64]"], source=f"labelme:{out}")
    assert len(generator.sources) == 1
