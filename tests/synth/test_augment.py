"""Table 3.1 augmentation: masks, amodal masks, depth and boxes follow the image."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.dataset import MANIFEST, Dataset, Instance, Sample
from clutterkit.masks import decode_rle, mask_bbox
from clutterkit.synth.augment import AugmentConfig, augment_arrays
from clutterkit.validate import validate

H, W = 72, 96
COLOURS = [(255, 40, 40), (40, 255, 40)]
DEPTHS = [500, 700]


def scene():
    """Two rectangles, the second partly behind the first; background 900 mm."""
    image = np.full((H, W, 3), 30, np.uint8)
    amodal = np.zeros((2, H, W), bool)
    amodal[0, 10:40, 10:50] = True
    amodal[1, 25:60, 40:85] = True
    visible = amodal.copy()
    visible[1] &= ~amodal[0]
    for k in (1, 0):
        image[visible[k]] = COLOURS[k]
    depth = np.full((H, W), 900, np.uint16)
    for k in (1, 0):
        depth[visible[k]] = DEPTHS[k]
    return image, visible, amodal, depth


@pytest.mark.parametrize("seed", range(12))
def test_targets_stay_aligned_with_the_image(seed):
    image, visible, amodal, depth = scene()
    out = augment_arrays(image, visible, amodal, {"depth": depth}, seed=seed)
    assert out.image.shape == image.shape and out.channels["depth"].dtype == np.uint16
    assert out.visible.shape == visible.shape
    assert not (out.visible[0] & out.visible[1]).any()
    assert (out.visible <= out.amodal).all()
    for k in range(2):
        mask = out.visible[k]
        if not mask.any():
            continue
        # depth is moved, never blended: an object's pixels keep exactly its depth
        assert set(np.unique(out.channels["depth"][mask])) == {DEPTHS[k]}
        # the image under the mask shows that object's colour (its dominant channel)
        pixels = out.image[mask].astype(int)
        dominant = int(np.argmax(COLOURS[k]))
        share = float((pixels.argmax(axis=1) == dominant).mean())
        assert share > 0.9, f"seed {seed}: object {k} colour under its mask {share:.2f}"
        assert list(out.boxes[k]) == mask_bbox(mask)
        # albumentations' own box transform agrees with the mask's box
        assert np.abs(out.transformed_boxes[k] - out.boxes[k]).max() <= 3.0


def test_same_seed_same_output_and_the_sequence_probability():
    image, visible, amodal, depth = scene()
    a = augment_arrays(image, visible, amodal, {"depth": depth}, seed=5)
    b = augment_arrays(image, visible, amodal, {"depth": depth}, seed=5)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.visible, b.visible)
    untouched = sum(np.array_equal(augment_arrays(image, visible, amodal, {"depth": depth},
                                                  seed=s).image, image) for s in range(90))
    assert 15 <= untouched <= 45  # the sequence runs with probability 2/3 (§3.1.2)
    never = AugmentConfig(sequence_p=0.0)
    c = augment_arrays(image, visible, amodal, {"depth": depth}, seed=1, config=never)
    assert np.array_equal(c.image, image) and np.array_equal(c.channels["depth"], depth)


def make_dataset(write_dataset, root):
    """A three-image dataset with depth, amodal masks and occluded_by, like synth ycb writes."""
    image, visible, amodal, depth = scene()
    cats = [{"id": 1, "name": "red", "supercategory": "x", "isthing": 1},
            {"id": 2, "name": "green", "supercategory": "x", "isthing": 1},
            {"id": 3, "name": "background", "supercategory": "x", "isthing": 0}]
    samples = []
    for index in range(3):
        instances = [Instance(1, visible[0], amodal[0], {"occluded_by": []}),
                     Instance(2, visible[1], amodal[1], {"occluded_by": [0], "pose": np.eye(4).tolist()})]
        sample = Sample(np.roll(image, index, axis=1), [
            Instance(i.category_id, np.roll(i.visible, index, axis=1),
                     np.roll(i.amodal, index, axis=1), i.fields) for i in instances],
            channels={"depth": np.roll(depth, index, axis=1)}, fields={"scenario": "test"},
            stuff_category_id=3)
        samples.append(sample)
    validate(write_dataset(root, samples, cats, ["train", "train", "val"], generator="ycb",
                           config={"k": 1}))


def test_augment_command_writes_a_valid_dataset_with_a_card(tmp_path, write_dataset):
    source, out = tmp_path / "D", tmp_path / "D2"
    make_dataset(write_dataset, source)
    result = CliRunner().invoke(app, ["augment", str(source), "--out", str(out), "--copies", "2",
                                      "--seed", "3"])
    assert result.exit_code == 0, result.output
    validate(out)
    assert (out / "card.md").is_file()
    ds = Dataset(out)
    train, val = ds.load("train"), ds.load("val")
    assert len(train["images"]) == 2 * 3 and len(val["images"]) == 1  # originals + 2 copies
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["augmented"]["copies"] == 2 and manifest["generator"] == "ycb"
    copies = [im for im in train["images"] if im["augment_copy"] > 0]
    assert {im["augmented_from"] for im in copies} == {1, 2}
    by_image = {}
    for ann in train["annotations"]:
        by_image.setdefault(ann["image_id"], []).append(ann)
    for im in copies:
        depth = ds.read_channel(im, "depth")
        for ann in by_image.get(im["id"], []):
            mask = decode_rle(ann["segmentation"])
            assert set(np.unique(depth[mask])) == {DEPTHS[ann["category_id"] - 1]}
            assert "pose" not in ann  # camera geometry no longer holds after the transform
    # same seed, same bytes
    again = tmp_path / "D3"
    CliRunner().invoke(app, ["augment", str(source), "--out", str(again), "--copies", "2",
                             "--seed", "3"])
    assert (again / "annotations" / "instances_train.json").read_bytes() == \
        (out / "annotations" / "instances_train.json").read_bytes()


def test_augment_command_refuses_bad_input(tmp_path, write_dataset):
    runner = CliRunner()
    result = runner.invoke(app, ["augment", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "not a clutterkit dataset" in result.output
    make_dataset(write_dataset, tmp_path / "D")
    result = runner.invoke(app, ["augment", str(tmp_path / "D"), "--out", str(tmp_path / "o"),
                                 "--splits", "training"])
    assert result.exit_code == 2 and "--splits" in result.output
