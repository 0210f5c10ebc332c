"""Native-resolution training (issue 15, plants): random crops at native scale, whole images at
inference, and the plant presets end to end on a tiny generated plant set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.errors import UserError
from clutterkit.masks import decode_rle
from clutterkit.synth.sources import SEED_CLASS_NAMES
from clutterkit.train.data import (
    SegmentationDataset,
    masks_to_boxes_xyxy,
    random_crop,
    roles_of,
    touching_occlusions,
)

REPO = Path(__file__).resolve().parents[2]
HEIGHT, WIDTH = 96, 128
"""The tiny plant set's image size: not square, so a resize would show."""


@pytest.fixture(scope="module")
def plants(tmp_path_factory) -> Path:
    """8 plant composites of 96×128 px (train/val/test 6/1/1)."""
    root = tmp_path_factory.mktemp("native") / "plants"
    result = CliRunner().invoke(app, ["synth", "plants", "--out", str(root), "--num", "8",
                                      "--seed", "0", "--set", f"size=[{HEIGHT},{WIDTH}]",
                                      "--quiet"])
    assert result.exit_code == 0, result.output
    return root


def _coordinates(height: int, width: int) -> np.ndarray:
    """float32 (H, W, 2) whose channels hold each pixel's row and column (crop locator)."""
    ys, xs = np.mgrid[:height, :width].astype(np.float32)
    return np.stack([ys, xs], axis=-1)


def _bars(height: int, width: int) -> np.ndarray:
    """Five instances: thin vertical and horizontal bars (3 px, stem-like) and small blocks."""
    masks = np.zeros((5, height, width), bool)
    masks[0, 5:90, 20:23] = True      # vertical stem
    masks[1, 40:43, 10:120] = True    # horizontal stem
    masks[2, 0:6, 0:6] = True         # corner block, 36 px: cut to a stub by many windows
    masks[3, 70:80, 100:128] = True
    masks[4, 88:96, 60:64] = True
    return masks


def test_crop_clips_masks_and_drops_small_remnants():
    masks = _bars(HEIGHT, WIDTH)
    array = _coordinates(HEIGHT, WIDTH)
    clipped = dropped = 0
    for seed in range(60):
        out, cut, keep = random_crop(array, masks, 48, np.random.default_rng(seed), min_area=8)
        assert out.shape == (48, 48, 2) and cut.shape == (int(keep.sum()), 48, 48)
        y0, x0 = int(out[0, 0, 0]), int(out[0, 0, 1])  # the window, read from the pixels
        assert np.array_equal(out, array[y0:y0 + 48, x0:x0 + 48])  # native scale, no resampling
        window = masks[:, y0:y0 + 48, x0:x0 + 48]
        inside = window.sum(axis=(1, 2))
        assert np.array_equal(keep, inside >= 8)  # remnants under min_area are dropped
        assert np.array_equal(cut, window[keep])  # kept masks are the originals, clipped
        clipped += int(((inside < masks.sum(axis=(1, 2))) & keep).sum())
        dropped += int(((inside > 0) & ~keep).sum())
    assert clipped > 0 and dropped > 0  # both cases happened in these windows


def test_crop_on_instance_holds_an_instance_and_small_images_stay_whole():
    masks = np.zeros((1, HEIGHT, WIDTH), bool)
    masks[0, 80:83, 120:126] = True  # one 18-px stub in a corner: a uniform crop misses it
    array = _coordinates(HEIGHT, WIDTH)
    for seed in range(20):
        _, cut, keep = random_crop(array, masks, 32, np.random.default_rng(seed),
                                   on_instance=1.0, min_area=1)
        assert keep.all() and cut.any()
    out, cut, keep = random_crop(array, masks, 200, np.random.default_rng(0))
    assert out.shape == (HEIGHT, WIDTH, 2) and np.array_equal(out, array)  # no padding
    empty, none, keep = random_crop(array, masks[:0], 32, np.random.default_rng(0))
    assert empty.shape == (32, 32, 2) and none.shape == (0, 32, 32) and keep.shape == (0,)


def test_instance_crops_hold_a_whole_instance_and_slivers_can_be_dropped():
    masks = _bars(HEIGHT, WIDTH)
    array = _coordinates(HEIGHT, WIDTH)
    whole = masks.sum(axis=(1, 2))
    for seed in range(30):
        out, cut, keep = random_crop(array, masks, 48, np.random.default_rng(seed),
                                     on_instance=1.0, min_area=1, around="instance")
        y0, x0 = int(out[0, 0, 0]), int(out[0, 0, 1])
        inside = masks[:, y0:y0 + 48, x0:x0 + 48].sum(axis=(1, 2))
        # an instance that fits the window (blocks 2, 3, 4) lies in it whole, or a bar fills it
        fits = [k for k in (2, 3, 4) if inside[k] == whole[k]]
        assert fits or any(inside[k] > 0 for k in (0, 1)), seed
        assert np.array_equal(cut, masks[keep, y0:y0 + 48, x0:x0 + 48])
        _, _, half = random_crop(array, masks, 48, np.random.default_rng(seed), on_instance=1.0,
                                 min_area=1, around="instance", min_fraction=0.5)
        assert np.array_equal(half, (inside >= 1) & (inside >= 0.5 * whole))
    with pytest.raises(UserError, match="crop_around"):
        random_crop(array, masks, 48, np.random.default_rng(0), around="box")


def test_dataset_crops_are_consistent_and_deterministic(plants):
    ds = SegmentationDataset(plants, "train", crop_size=64, seed=3, augment="flip")
    whole = SegmentationDataset(plants, "train", seed=3)
    seen = 0
    for index in range(len(ds)):
        sample = ds[index]
        image, target = sample["image"], sample["target"]
        assert image.shape == (3, 64, 64)
        masks = target["masks"].numpy().astype(bool)
        assert masks.shape[1:] == (64, 64) and bool((masks.sum(axis=(1, 2)) >= 24).all())
        assert np.array_equal(target["boxes"].numpy(), masks_to_boxes_xyxy(masks))
        assert np.array_equal(target["area"].numpy(), masks.sum(axis=(1, 2)).astype(np.float32))
        assert len(target["labels"]) == len(masks) <= len(whole[index]["target"]["labels"])
        again = ds[index]
        assert torch.equal(again["image"], image)
        assert all(torch.equal(again["target"][k], target[k]) for k in target)
        seen += len(masks)
    assert seen > 0
    ds.set_epoch(1)
    assert any(not torch.equal(ds[k]["image"], SegmentationDataset(
        plants, "train", crop_size=64, seed=3, augment="flip")[k]["image"])
        for k in range(len(ds)))  # another epoch, other windows


def test_crop_labels_follow_their_masks(plants):
    """With ``crop_roles: keep`` each kept instance's label is the category of the stored
    annotation it was cut from."""
    ds = SegmentationDataset(plants, "train", crop_size=48, seed=0, crop_roles="keep")
    array_ds = SegmentationDataset(plants, "train")
    for index in range(len(ds)):
        record = ds.images[index]
        full = array_ds[index]["image"].numpy().transpose(1, 2, 0)
        crop = ds[index]
        patch = crop["image"].numpy().transpose(1, 2, 0)
        hits = [(y, x) for y in range(HEIGHT - 47) for x in range(WIDTH - 47)
                if np.array_equal(full[y:y + 48, x:x + 48], patch)]
        assert hits, "the crop is a window of the stored image"
        y0, x0 = hits[0]
        anns = ds.anns[record["id"]]
        for mask, label in zip(crop["target"]["masks"].numpy().astype(bool),
                               crop["target"]["labels"].tolist(), strict=True):
            sources = [a for a in anns
                       if np.array_equal(decode_rle(a["segmentation"])[y0:y0 + 48, x0:x0 + 48],
                                         mask)]
            assert sources and ds.category_to_label[sources[0]["category_id"]] == label


TARGET, OCCLUDED, SINGULARIZED, REMAINS = SEED_CLASS_NAMES


def window_roles(masks: np.ndarray, roles: list[str], above: list[list[int]]) -> list[str]:
    """The roles a crop's instances get: the dataset's rule for a window."""
    return roles_of(touching_occlusions(masks, above), np.array([r == REMAINS for r in roles]))


def test_window_roles_follow_the_relations_left_in_the_window():
    masks = np.zeros((4, 40, 40), bool)
    masks[0, 10:30, 5:15] = True      # under 1: its right edge meets 1's pixels
    masks[1, 15:20, 15:35] = True     # on top of 0
    masks[2, 0:5, 30:40] = True       # on top of 3, but 3 is far away in this window
    masks[3, 35:40, 0:5] = True
    stored = [OCCLUDED, TARGET, TARGET, OCCLUDED]
    above = [[1], [], [], [2]]
    assert window_roles(masks, stored, above) == [OCCLUDED, TARGET, SINGULARIZED, SINGULARIZED]
    # Remains stay Remains, occluded or not; an occluder cut out of the window frees it
    assert window_roles(masks, [REMAINS, TARGET, TARGET, REMAINS], above) == [
        REMAINS, TARGET, SINGULARIZED, REMAINS]
    assert window_roles(masks[:1], [OCCLUDED], [[]]) == [SINGULARIZED]
    assert window_roles(np.zeros((0, 8, 8), bool), [], []) == []


def test_recomputed_crop_roles_are_relations_inside_the_window(plants):
    """Recomputed (the default): a cutting alone in its window is never Target or Occluded, and
    some stored roles do change (windows cut partners away), which ``keep`` trains on."""
    ds = SegmentationDataset(plants, "train", crop_size=48, seed=0)
    kept = SegmentationDataset(plants, "train", crop_size=48, seed=0, crop_roles="keep")
    name = {ds.category_to_label[c]: n for c, n in ds.role_names.items()}
    changed = 0
    for index in range(len(ds)):
        target, stale = ds[index]["target"], kept[index]["target"]
        assert torch.equal(target["masks"], stale["masks"])
        roles = [name[int(v)] for v in target["labels"]]
        changed += sum(a != b for a, b in zip(target["labels"].tolist(), stale["labels"].tolist(),
                                              strict=True))
        if len(roles) == 1:  # a lone cutting in its window is Singularized (or Remains)
            assert roles[0] in (SINGULARIZED, REMAINS)
    assert changed > 0


def test_crop_size_errors_are_one_line(plants):
    with pytest.raises(UserError, match="crop_size 8: a crop must be at least 16 px"):
        SegmentationDataset(plants, "train", crop_size=8)


def _preset(name: str, sets: list[str]):
    from clutterkit.config import load_config
    from clutterkit.train.engine import train_config_class

    return load_config(train_config_class(name), REPO / "configs" / "train" / f"{name}_plants.yaml",
                       sets)


@pytest.mark.parametrize("name", ["maskrcnn", "adaptis"])
def test_preset_trains_on_crops_and_predicts_whole_images(plants, tmp_path, name):
    """3 steps of each plant preset (crops shrunk to the tiny set), then predict at full size."""
    from clutterkit.train.engine import run_training
    from clutterkit.train.predict import iter_predictions, model_from_checkpoint, predict_run

    sets = ["max_steps=3", "crop_size=64", "batch_size=2", "workers=0", "device=cpu",
            "val_every=3", "ckpt_every=3", "log_every=1", "warmup_steps=1"]
    sets += {"maskrcnn": ["model.box_score_thresh=0.0"],
             "adaptis": ["model.thing_threshold=0.0", "model.max_iterations=3",
                         "model.min_area=1"]}[name]
    cfg = _preset(name, sets)
    assert cfg.input_size == 0 and cfg.crop_size == 64  # whole images, native crops
    run = tmp_path / "run"
    summary = run_training(name, plants, run, cfg, progress=False)
    assert summary["step"] == 3 and np.isfinite(summary["loss"])
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log if r["kind"] == "val"] == [3]
    from clutterkit.train.checkpoint import load_checkpoint

    model = model_from_checkpoint(load_checkpoint(run / "checkpoints" / "last.pt"))
    val = SegmentationDataset(plants, "val", input_size=cfg.input_size)
    assert val[0]["image"].shape == (3, HEIGHT, WIDTH)
    model.eval()
    with torch.no_grad():
        output = model([val[0]["image"]])[0]
    assert output["masks"].shape[-2:] == (HEIGHT, WIDTH)  # masks at the full image size
    for _, dets, _ in iter_predictions(model, val, torch.device("cpu"), score_threshold=0.0):
        assert dets["masks"].shape[1:] == (HEIGHT, WIDTH)
    out = tmp_path / "pred"
    result = predict_run(run, plants, "test", out, checkpoint="last", device="cpu",
                         score_threshold=0.0, ap=True)
    assert result["images"] == 1 and result["metrics"]["segm"]["mAP"] is not None
    results = json.loads((out / "results.json").read_text())
    assert results or name == "adaptis"  # Mask R-CNN at box_score_thresh 0 always detects
    for r in results:
        assert r["segmentation"]["size"] == [HEIGHT, WIDTH]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["input_size"] == 0
