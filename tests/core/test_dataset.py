import json

import numpy as np
import pytest
from pycocotools.coco import COCO

from clutterkit.dataset import (
    Dataset,
    DatasetError,
    Instance,
    Sample,
    check,
    encode_panoptic_png,
    encode_png,
    ids_to_rgb,
    make_manifest,
    read_png,
    rgb_to_ids,
    validate,
    write_annotations,
    write_sample,
)
from clutterkit.masks import decode_rle, encode_rle

CATS = [{"id": 1, "name": "thing", "supercategory": "x", "isthing": 1},
        {"id": 2, "name": "background", "supercategory": "x", "isthing": 0}]


def rect(shape, y0, x0, y1, x1):
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


def make_dataset(root, n=3):
    """Images with two overlapping rectangles (the second on top) and a depth channel."""
    shape = (32, 40)
    parts = []
    splits = ["train", "val", "test"]
    for i in range(n):
        bottom, top = rect(shape, 2, 2, 20, 20), rect(shape, 10 + i, 10, 28, 30)
        sample = Sample(
            image=np.full(shape + (3,), 40 * i, np.uint8),
            instances=[Instance(1, bottom & ~top, bottom, {"occluded_by": [1], "depth_rank": 1}),
                       Instance(1, top, top, {"occluded_by": [], "depth_rank": 0})],
            channels={"depth": np.full(shape, 500 + i, np.uint16)},
            fields={"occlusion": "normal"}, stuff_category_id=2)
        parts.append(write_sample(root, i, splits[i % 3], sample))
    counts = {s: sum(p["split"] == s for p in parts) for s in splits}
    manifest = make_manifest("test", {"a": 1}, 0, CATS, counts)
    write_annotations(root, manifest, parts)
    return root


def test_round_trip_through_pycocotools(tmp_path):
    root = make_dataset(tmp_path / "d")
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


def test_validate_catches_id_zero(tmp_path):
    root = make_dataset(tmp_path / "d")
    _edit(root, "train", lambda d: d["annotations"][0].update(id=0))
    assert any("annotation id 0 < 1" in p for p in check(root))
    with pytest.raises(DatasetError):
        validate(root)


def test_validate_catches_overlapping_visible_masks(tmp_path):
    root = make_dataset(tmp_path / "d")

    def overlap(d):
        first = d["annotations"][0]
        full = rect((32, 40), 2, 2, 20, 20)  # the bottom one's full shape overlaps the top
        first["segmentation"] = encode_rle(full)
        first["area"] = int(full.sum())
    _edit(root, "train", overlap)
    assert any("visible masks of annotations 1 and 2 overlap" in p for p in check(root))


def test_validate_catches_visible_outside_amodal(tmp_path):
    root = make_dataset(tmp_path / "d")

    def shrink(d):
        ann = d["annotations"][1]
        amodal = decode_rle(ann["amodal_segmentation"])
        amodal[:, :15] = False
        ann["amodal_segmentation"] = encode_rle(amodal)
    _edit(root, "train", shrink)
    assert any("not inside its amodal mask" in p for p in check(root))


def test_validate_catches_panoptic_id_mismatch(tmp_path):
    root = make_dataset(tmp_path / "d")
    png = root / "panoptic" / "000000.png"
    ids = rgb_to_ids(read_png(png))
    ids[0, 0] = 9
    png.write_bytes(encode_png(ids_to_rgb(ids)))
    assert any("panoptic PNG ids" in p for p in check(root))


def test_validate_catches_missing_isthing(tmp_path):
    root = make_dataset(tmp_path / "d")
    _edit(root, "train", lambda d: d["categories"][0].pop("isthing"))
    assert any("no 'isthing'" in p for p in check(root))


def test_not_a_dataset_is_a_clear_error(tmp_path):
    assert check(tmp_path) == [f"{tmp_path}: not a clutterkit dataset (no dataset.json)"]
