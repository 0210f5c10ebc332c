"""Bad input to the dataset validator and the config loader: one exact line each, nothing
touched. Every case builds the toy dataset (tests/conftest.py), damages one thing, and
asserts the exact problem list of ``check``, the one-line ``validate`` error, and that the
dataset's files are byte-for-byte what they were."""

from __future__ import annotations

import json
import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from clutterkit.config import load_config
from clutterkit.dataset import (
    ANNOTATION_FIELDS,
    IMAGE_FIELDS,
    DatasetError,
    encode_png,
    iter_parts,
)
from clutterkit.errors import UserError
from clutterkit.validate import check, summarize, validate


def _edit(name: str, change):
    """A damage function: load ``D/annotations/{name}``, ``change(data)``, write it back."""
    def damage(root: Path) -> None:
        path = root / "annotations" / name
        data = json.loads(path.read_text())
        change(data)
        path.write_text(json.dumps(data))
    return damage


def _manifest(change):
    def damage(root: Path) -> None:
        path = root / "dataset.json"
        data = json.loads(path.read_text())
        change(data)
        path.write_text(json.dumps(data))
    return damage


def _write(relative: str, data: bytes | np.ndarray):
    def damage(root: Path) -> None:
        (root / relative).write_bytes(encode_png(data) if isinstance(data, np.ndarray) else data)
    return damage


def _truncate(relative: str, keep: int):
    def damage(root: Path) -> None:
        path = root / relative
        path.write_bytes(path.read_bytes()[:keep])
    return damage


def _remove(relative: str):
    return lambda root: (root / relative).unlink()


ANN = "segmentation"
CASES = {
    # files the annotations name: exist, decode, and have the recorded size
    "image removed": (_remove("images/000001.png"), False,
                      ["instances_val.json: image 2 file_name: D/images/000001.png missing"]),
    "depth removed": (_remove("depth/000002.png"), False,
                      ["instances_test.json: image 3 depth_file: D/depth/000002.png missing"]),
    "panoptic removed": (_remove("panoptic/000000.png"), False,
                         ["train image 1: panoptic PNG D/panoptic/000000.png missing"]),
    "image cut off": (_truncate("images/000000.png", 60), True,
                      ["train image 1: D/images/000000.png is cut off (no IEND chunk)"]),
    "image not a PNG": (_write("images/000000.png", b"GIF89a"), True,
                        ["train image 1: D/images/000000.png is not a PNG"]),
    "image of another size": (_write("images/000000.png", np.zeros((10, 12, 3), np.uint8)), True,
                              ["train image 1: D/images/000000.png is 12x10, the record says "
                               "40x32 (width x height)"]),
    "depth of 8 bits": (_write("depth/000000.png", np.zeros((32, 40), np.uint8)), True,
                        ["train image 1: D/depth/000000.png is not a 16-bit single-channel "
                         "depth PNG"]),
    "fused of another size": (_write("fused/000001.png", np.zeros((16, 40, 3), np.uint8)), True,
                              ["val image 2: D/fused/000001.png is 40x16, the record says "
                               "40x32 (width x height)"]),
    "panoptic of another size": (_write("panoptic/000000.png", np.zeros((16, 40, 3), np.uint8)),
                                 False, ["train image 1: panoptic PNG D/panoptic/000000.png is "
                                         "40x16, the record says 40x32"]),
    "file_name leaves images/": (_edit("instances_train.json", lambda d: d["images"][0].update(
        file_name="../dataset.json")), False,
        ["instances_train.json: image 1 file_name '../dataset.json' is not a relative path "
         "inside D/images"]),
    # RLEs: checked before pycocotools sees them
    "RLE counts '!!!!'": (_edit("instances_train.json", lambda d: d["annotations"][0][ANN].update(
        counts="!!!!")), False,
        ["train image 1: annotation 1 segmentation counts are malformed: character b'!' at 0 "
         "is not an RLE character ('0'..'o')"]),
    "amodal RLE counts '!!!!'": (_edit("instances_train.json", lambda d: d["annotations"][1][
        "amodal_segmentation"].update(counts="!!!!")), False,
        ["train image 1: annotation 2 amodal_segmentation counts are malformed: character "
         "b'!' at 0 is not an RLE character ('0'..'o')"]),
    "RLE covering too few pixels": (_edit("instances_train.json", lambda d: d["annotations"][1][
        ANN].update(counts="0")), False,
        ["train image 1: annotation 2 segmentation counts cover 0 pixels, not 32x40 = 1280"]),
    "RLE of another size": (_edit("instances_train.json", lambda d: d["annotations"][1][
        ANN].update(size=[40, 32])), False,
        ["train image 1: annotation 2 segmentation mask size [40, 32] != image [32, 40]"]),
    # ids and references
    "unknown category id": (_edit("instances_val.json", lambda d: d["annotations"][0].update(
        category_id=9)), False,
        ["instances_val.json: annotation 3 category_id 9 is not a thing category of "
         "dataset.json ([1])",
         "panoptic_val.json: image 2: segment 1 is not annotation 3 (category and area must "
         "match)"]),
    "category id 'abc' in an annotation": (_edit("instances_val.json", lambda d: d[
        "annotations"][0].update(category_id="abc")), False,
        ["instances_val.json: annotation 3 category_id 'abc' is not a thing category of "
         "dataset.json ([1])",
         "panoptic_val.json: image 2: segment 1 is not annotation 3 (category and area must "
         "match)"]),
    "occluded_by an unknown id": (_edit("instances_train.json", lambda d: d["annotations"][
        0].update(occluded_by=[99])), False,
        ["instances_train.json: annotation 1 occluded_by [99]: not other annotations of "
         "image 1"]),
    "panoptic segment of an unknown category": (_edit("panoptic_train.json", lambda d: d[
        "annotations"][0]["segments_info"][0].update(category_id=5)), False,
        ["panoptic_train.json: image 1: segment 1 is not annotation 1 (category and area "
         "must match)",
         "panoptic_train.json: image 1: segment 1 category_id 5 is not a category of "
         "dataset.json"]),
    "panoptic record missing": (_edit("panoptic_val.json", lambda d: d.update(annotations=[])),
                                False, ["panoptic_val.json: 1 image(s) have no panoptic record, "
                                        "e.g. image 2"]),
    "split count differs from the manifest": (_manifest(lambda d: d.update(
        splits={"train": 2, "val": 1, "test": 1}, num_images=4)), False,
        ["instances_train.json: 1 images, dataset.json says 2"]),
    "num_images differs from the splits": (_manifest(lambda d: d.update(num_images=4)), False,
                                           ["dataset.json: num_images 4 != 3, the sum of its "
                                            "splits"]),
    # records of the wrong shape: one line each, no knock-on problems
    "bbox with a string": (_edit("instances_train.json", lambda d: d["annotations"][0].update(
        bbox=[1, 2, "x", 4])), False,
        ["instances_train.json: annotation 1 bbox [1, 2, 'x', 4] is not [x, y, w, h]"]),
    "height a string": (_edit("instances_train.json", lambda d: d["images"][0].update(
        height="32")), False,
        ["instances_train.json: image 1 height/width '32'x40 are not integers >= 1"]),
    # files of the wrong shape or encoding
    "manifest 5": (_write("dataset.json", b"5"), False,
                   ["D/dataset.json: expected a JSON object, got int 5"]),
    "manifest category id 'abc'": (_manifest(lambda d: d["categories"][0].update(id="abc")),
                                   False, ["D/dataset.json: categories[0] id 'abc' is not an "
                                           "integer >= 1"]),
    "manifest splits a list": (_manifest(lambda d: d.update(splits=[1, 1, 1])), False,
                               ['D/dataset.json: \'splits\' must map split names to image '
                                'counts >= 0, e.g. {"train": 80, "val": 10, "test": 10}']),
    "manifest not UTF-8": (_write("dataset.json", b"\xff\xfe{}"), False,
                           ["D/dataset.json: not UTF-8 text (byte 0xff at offset 0)"]),
    "instances not UTF-8": (_write("annotations/instances_val.json", b'{"a": "\xe9"}'), False,
                            ["D/annotations/instances_val.json: not UTF-8 text (byte 0xe9 at "
                             "offset 7)"]),
    "instances a list": (_write("annotations/instances_val.json", b"[]"), False,
                         ["D/annotations/instances_val.json: expected a JSON object, got list"]),
}


@pytest.fixture
def _alarm():
    """Fail a test that runs past 20 s (pycocotools used to hang on a bad RLE)."""
    def timeout(*_):
        raise TimeoutError("check() did not return within 20 s")
    old = signal.signal(signal.SIGALRM, timeout)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize("case", list(CASES))
def test_each_bad_dataset_gives_its_exact_problem_and_changes_nothing(
        case, toy_dataset, snapshot_tree, _alarm, capfd):
    damage, decode_only, expected = CASES[case]
    root = toy_dataset
    damage(root)
    before = snapshot_tree(root)
    problems = [p.replace(str(root), "D") for p in check(root)]
    assert problems == expected
    with pytest.raises(DatasetError) as raised:
        validate(root)
    message = str(raised.value)
    assert "\n" not in message and len(message) < 400
    assert message == summarize(root, check(root))
    # quick skips decoding images/ and the channels, nothing else
    quick = [p.replace(str(root), "D") for p in check(root, quick=True)]
    assert quick == ([] if decode_only else expected)
    assert snapshot_tree(root) == before
    assert capfd.readouterr().err == ""  # no libpng or OpenCV lines on stderr


def test_every_problem_is_reported_and_the_line_counts_the_rest(toy_dataset, snapshot_tree):
    root = toy_dataset
    for case in ("image removed", "depth removed", "image of another size", "RLE counts '!!!!'",
                 "occluded_by an unknown id", "split count differs from the manifest",
                 "panoptic record missing"):
        CASES[case][0](root)
    before = snapshot_tree(root)
    problems = check(root)
    assert len(problems) == 7
    with pytest.raises(DatasetError) as raised:
        validate(root)
    message = str(raised.value)
    assert message.startswith(f"{root}: invalid dataset (7 problems): ")
    assert message.endswith("; and 2 more") and "\n" not in message
    assert snapshot_tree(root) == before


def test_a_valid_dataset_passes_both_ways_and_progress_counts_images(toy_dataset):
    seen = []
    assert check(toy_dataset, progress=lambda done, total: seen.append((done, total))) == []
    assert seen == [(1, 3), (2, 3), (3, 3)]
    assert check(toy_dataset, quick=True, workers=2) == []


def test_generators_call_decodes_no_png(toy_dataset):
    # panoptic_pixels=False (the runner's call) checks presence, not pixels.
    _write("panoptic/000000.png", np.zeros((16, 40, 3), np.uint8))(toy_dataset)
    _truncate("images/000001.png", 60)(toy_dataset)
    assert check(toy_dataset, panoptic_pixels=False) == []


JUNK = [None, "x", -1, 0, 1.5, [], {}, [1, 2], {"a": 1}, True, 10**20, float("nan"), "../x"]
JSON_FILES = ["dataset.json"] + [f"annotations/{kind}_{split}.json" for kind in
                                 ("instances", "panoptic") for split in ("train", "val", "test")]


def _leaves(node, path=()):
    if path:
        yield path
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, value in items:
        yield from _leaves(value, path + (key,))


def test_any_field_replaced_by_junk_gives_lines_not_a_traceback(make_toy_dataset, tmp_path):
    import random
    import shutil

    base = make_toy_dataset(tmp_path / "base")
    rng = random.Random(0)
    for trial in range(40):
        root = tmp_path / f"t{trial}"
        shutil.copytree(base, root)
        name = rng.choice(JSON_FILES)
        data = json.loads((root / name).read_text())
        path = rng.choice(list(_leaves(data)))
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = rng.choice(JUNK)
        (root / name).write_text(json.dumps(data))
        problems = check(root)
        assert all(isinstance(p, str) and "\n" not in p and len(p) < 300 for p in problems)
        shutil.rmtree(root)


READER_CASES = {
    **{f"annotation without {f}": ("annotations", f) for f in ANNOTATION_FIELDS if f != "id"},
    **{f"image without {f}": ("images", f) for f in IMAGE_FIELDS if f != "id"},
}


@pytest.mark.parametrize("case", list(READER_CASES))
def test_the_reader_names_the_file_and_record_of_a_missing_coco_field(case, toy_dataset,
                                                                       snapshot_tree):
    key, name = READER_CASES[case]
    _edit("instances_train.json", lambda d: d[key][0].pop(name))(toy_dataset)
    before = snapshot_tree(toy_dataset)
    with pytest.raises(DatasetError) as raised:
        list(iter_parts(toy_dataset))
    kind = "annotation" if key == "annotations" else "image"
    path = toy_dataset / "annotations" / "instances_train.json"
    assert str(raised.value).startswith(f"{path}: {kind} 1 has no {name!r} (a COCO {kind} "
                                        "needs ")
    assert snapshot_tree(toy_dataset) == before


def test_the_reader_names_a_record_without_an_id_by_its_position(toy_dataset):
    _edit("instances_train.json", lambda d: d["annotations"][1].pop("id"))(toy_dataset)
    with pytest.raises(DatasetError, match=r"instances_train.json: annotations\[1\] has no 'id'"):
        list(iter_parts(toy_dataset))


# ----------------------------------------------------------------------------- config


@dataclass
class Augment:
    blend: str = field(default="none", metadata={"choices": ("none", "gaussian")})
    sigma: tuple[float, float] = field(default=(0.5, 1.0), metadata={"min": 0.0, "max": 3.0})


@dataclass
class Paste:
    scale: tuple[float, float] = field(default=(0.8, 1.2), metadata={"above": 0.0, "max": 10.0})


@pytest.mark.parametrize("value, expected", [
    ("[-1, -0.5]", "config key 'scale[0]': -1.0 must be above 0.0"),
    ("[0, 1]", "config key 'scale[0]': 0.0 must be above 0.0"),
    ("[1, 11]", "config key 'scale[1]': 11.0 is above its maximum 10.0"),
])
def test_an_exclusive_minimum_refuses_the_bound_itself(value, expected):
    assert load_config(Paste, None, ["scale=[1e-3, 10]"]).scale == (1e-3, 10.0)
    with pytest.raises(UserError) as raised:
        load_config(Paste, None, [f"scale={value}"])
    assert str(raised.value) == expected


@dataclass
class Train:
    lr: float = field(default=0.01, metadata={"min": 0.0})
    remains_rate: float = field(default=0.15, metadata={"min": 0.0, "max": 1.0})
    steps: int = field(default=100, metadata={"min": 1})
    extra: dict = field(default_factory=dict)
    augment: Augment = field(default_factory=Augment)


def _bomb() -> str:
    """A "billion laughs" YAML value: five levels of 9 aliases, 9^5 'lol's once expanded."""
    levels = ["&a [" + ", ".join(["lol"] * 9) + "]", "&b [" + ", ".join(["*a"] * 9) + "]",
              "&c [" + ", ".join(["*b"] * 9) + "]", "&d [" + ",".join(["*c"] * 9) + "]",
              "[" + ",".join(["*d"] * 9) + "]"]
    return "{" + ", ".join(f"{key}: {level}" for key, level in zip("abcde", levels,
                                                                  strict=True)) + "}"


BOMB = _bomb()

CONFIG_CASES = {
    "remains_rate=.nan": "config key 'remains_rate': nan is not a finite number",
    "lr=.inf": "config key 'lr': inf is not a finite number",
    "extra={a: [1, -.inf]}": "config key 'extra.a[1]': -inf is not a finite number",
    "lr=-1e-4": "config key 'lr': -0.0001 is below its minimum 0.0",
    "remains_rate=1.5": "config key 'remains_rate': 1.5 is above its maximum 1.0",
    "steps=0": "config key 'steps': 0 is below its minimum 1",
    "steps=1.5": "config key 'steps': expected an integer, got 1.5",
    "augment.blend=poisson": "config key 'augment.blend': 'poisson' is not one of 'none', "
                             "'gaussian'",
    "augment.sigma=[1, 4]": "config key 'augment.sigma[1]': 4.0 is above its maximum 3.0",
    "lrr=0.1": "unknown config key 'lrr'; did you mean lr? (valid: lr, remains_rate, steps, "
               "extra, augment)",
    "augment.sigmaa=[1, 2]": "unknown config key 'augment.sigmaa'; did you mean "
                             "augment.sigma? (valid: augment.blend, augment.sigma)",
    f"extra={BOMB}": "--set extra: YAML anchors and aliases (&name, *name) are not supported "
                     "(line 1, column 5); write the value out",
    "lr=[1, 2": "--set lr: not valid YAML (expected ',' or ']', but got '<stream end>' at "
                "line 1, column 6)",
}


@pytest.mark.parametrize("assignment", list(CONFIG_CASES))
def test_each_bad_config_value_gives_one_bounded_line(assignment):
    with pytest.raises(UserError) as raised:
        load_config(Train, None, [assignment])
    assert str(raised.value) == CONFIG_CASES[assignment]
    assert len(str(raised.value)) < 200


def test_the_anchor_bomb_is_216_characters_and_refused_at_once():
    import yaml

    assert len(f"extra={BOMB}") == 216  # the size of the one that made a 28 MB error line
    assert len(yaml.safe_load(BOMB)["e"]) == 9  # plain YAML expands it (9^5 leaves)
    with pytest.raises(UserError, match="anchors and aliases"):
        load_config(Train, None, [f"extra={BOMB}"])


def test_yaml_12_numbers_are_numbers():
    cfg = load_config(Train, None, ["lr=1e-4", "remains_rate=5e-3", "steps=1E5",
                                    "augment.sigma=[1e-1, 2.5E0]"])
    assert (cfg.lr, cfg.remains_rate, cfg.steps, cfg.augment.sigma) == (1e-4, 5e-3, 100000,
                                                                       (0.1, 2.5))
    assert isinstance(cfg.steps, int)


def test_config_file_errors_are_one_line_and_the_file_is_untouched(tmp_path):
    cases = {
        b"\xff\xfelr: 1\n": "not UTF-8 text (byte at offset 0)",
        b"base: &b {lr: 1}\nother: *b\n": "YAML anchors and aliases (&name, *name) are not "
                                           "supported (line 1, column 7); write the value out",
        b"- 1\n- 2\n": "expected a mapping of config keys at the top level",
        b"lr: .nan\n": None,
    }
    for k, (text, expected) in enumerate(cases.items()):
        path = tmp_path / f"c{k}.yaml"
        path.write_bytes(text)
        with pytest.raises(UserError) as raised:
            load_config(Train, path)
        message = str(raised.value)
        if expected is None:
            assert message == "config key 'lr': nan is not a finite number"
        else:
            assert message == f"--config {path}: {expected}"
        assert path.read_bytes() == text


def test_the_plant_generator_refuses_a_nan_remains_rate():
    from clutterkit.synth.plants import PlantsConfig

    with pytest.raises(UserError, match=r"^config key 'remains_rate': nan is not a finite "
                                        r"number$"):
        load_config(PlantsConfig, None, ["remains_rate=.nan"])
