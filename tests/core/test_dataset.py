import json

import numpy as np
import pytest
from pycocotools.coco import COCO

from clutterkit.dataset import (
    Dataset,
    DatasetError,
    encode_panoptic_png,
    encode_png,
    ids_to_rgb,
    read_png,
    rgb_to_ids,
)
from clutterkit.masks import decode_rle, encode_rle
from clutterkit.validate import check, validate


def test_round_trip_through_pycocotools(toy_dataset):
    root = toy_dataset
    validate(root)
    coco = COCO(str(root / "annotations" / "instances_train.json"))
    ann_ids = coco.getAnnIds(imgIds=[1])
    assert ann_ids == [1, 2]
    anns = coco.loadAnns(ann_ids)
    assert anns[0]["occluded_by"] == [2]  # local index 1 became annotation id 2
    assert anns[0]["visible_fraction"] < 1.0 and anns[1]["visible_fraction"] == 1.0
    mask = coco.annToMask(anns[0]).astype(bool)
    assert mask.sum() == anns[0]["area"]
    assert [c["id"] for c in coco.dataset["categories"]] == [1]  # things only
    ds = Dataset(root)
    image = coco.imgs[1]
    assert ds.read_channel(image, "depth").dtype == np.uint16
    assert int(ds.read_channel(image, "depth")[0, 0]) == 500
    pan = ds.read_panoptic(image)
    assert set(np.unique(pan)) == {1, 2, 3}  # two things and the background segment
    # Annotation ids continue across splits: image 2 (val) has ids 3, 4.
    val = json.loads((root / "annotations" / "instances_val.json").read_text())
    assert [a["id"] for a in val["annotations"]] == [3, 4]
    assert {a["image_id"] for a in val["annotations"]} == {2}


def test_panoptic_png_id_encoding_round_trips(tmp_path):
    ids = np.array([[0, 1, 255], [256, 65536 + 3, 70000]])
    assert np.array_equal(rgb_to_ids(ids_to_rgb(ids)), ids)
    # The fast panoptic encoder writes the very PNG of the RGB route, for int32 and int64 ids.
    for dtype in (np.int32, np.int64):
        png = encode_panoptic_png(ids.astype(dtype))
        assert png == encode_png(ids_to_rgb(ids))
        (tmp_path / "p.png").write_bytes(png)
        assert np.array_equal(rgb_to_ids(read_png(tmp_path / "p.png")), ids)


def _edit(root, split, fn):
    path = root / "annotations" / f"instances_{split}.json"
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def test_validate_catches_id_zero(toy_dataset):
    root = toy_dataset
    _edit(root, "train", lambda d: d["annotations"][0].update(id=0))
    assert "instances_train.json: annotations[0] id 0 is not an integer >= 1" in check(root)
    with pytest.raises(DatasetError):
        validate(root)


def test_validate_catches_overlapping_visible_masks(toy_dataset, box_mask):
    root = toy_dataset

    def overlap(d):
        first = d["annotations"][0]
        full = box_mask(2, 20, 2, 20)  # the bottom one's full shape overlaps the top
        first["segmentation"] = encode_rle(full)
        first["area"] = int(full.sum())
    _edit(root, "train", overlap)
    problems = check(root)
    assert "train image 1: visible masks of annotations 1 and 2 overlap" in problems
    # The panoptic record still holds the old area of segment 1.
    assert problems == ["panoptic_train.json: image 1: segment 1 is not annotation 1 (category "
                        "and area must match)",
                        "train image 1: visible masks of annotations 1 and 2 overlap"]


def test_validate_catches_visible_outside_amodal(toy_dataset):
    root = toy_dataset

    def shrink(d):
        ann = d["annotations"][1]
        amodal = decode_rle(ann["amodal_segmentation"])
        amodal[:, :15] = False
        ann["amodal_segmentation"] = encode_rle(amodal)
    _edit(root, "train", shrink)
    assert check(root) == ["train image 1: visible mask of annotation 2 is not inside its "
                           "amodal mask"]


def test_validate_catches_panoptic_id_mismatch(toy_dataset):
    root = toy_dataset
    png = root / "panoptic" / "000000.png"
    ids = rgb_to_ids(read_png(png))
    ids[0, 0] = 9
    png.write_bytes(encode_png(ids_to_rgb(ids)))
    assert check(root) == ["train image 1: panoptic PNG ids [1, 2, 3, 9] != JSON ids [1, 2, 3]"]


def test_validate_catches_missing_isthing(toy_dataset):
    root = toy_dataset
    _edit(root, "train", lambda d: d["categories"][0].pop("isthing"))
    assert check(root) == ["instances_train.json: category 1 has no 'isthing'"]


def test_not_a_dataset_is_a_clear_error(tmp_path):
    assert check(tmp_path) == [f"{tmp_path}: not a clutterkit dataset (no dataset.json)"]


def test_merge_renumbers_and_the_result_validates(tmp_path, make_toy_dataset):
    from clutterkit.merge import merge

    first, second = make_toy_dataset(tmp_path / "a", n=3), make_toy_dataset(tmp_path / "b", n=2)
    counts = merge([first, second], tmp_path / "m")
    assert counts == {"train": 2, "val": 2, "test": 1}
    validate(tmp_path / "m")
    ds = Dataset(tmp_path / "m")
    val = ds.load("val")
    assert [img["id"] for img in val["images"]] == [2, 5]
    assert val["images"][1]["depth_file"] == "depth/000004.png"
    assert [a["id"] for a in val["annotations"]] == [3, 4, 9, 10]
    assert val["annotations"][2]["occluded_by"] == [10]
