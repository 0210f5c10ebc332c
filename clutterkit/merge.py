"""Merge finished datasets into one: images renumbered in input order, ids re-assigned."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from clutterkit.dataset import (
    SPLITS,
    DatasetError,
    image_stem,
    iter_parts,
    make_manifest,
    read_manifest,
    write_annotations,
)


def merge(inputs: list[Path], out: Path,
          on_image: Callable[[], None] | None = None) -> dict[str, int]:
    """Merge datasets into ``out``: images renumbered in input order, ids re-assigned.

    Merging the shards ``1/N … N/N`` of one run, in order, gives the same bytes as the run
    itself. Inputs must share generator and categories. Returns the counts per split.
    ``on_image()`` is called after each image is copied (for a progress bar).
    """
    manifests = [read_manifest(Path(d)) for d in inputs]
    first = manifests[0]
    for d, m in zip(inputs, manifests, strict=True):
        if m["generator"] != first["generator"] or m["categories"] != first["categories"]:
            raise DatasetError(f"{d}: generator or categories differ from {inputs[0]}; "
                               "only datasets of one generator and category set can be merged")
    out = Path(out)
    position = 0
    staged = []
    for d in inputs:
        for part in iter_parts(Path(d)):
            old_stem = image_stem(part["index"])
            new_stem = image_stem(position)
            _copy_image_files(Path(d), out, part, old_stem, new_stem)
            part = _rename_part(part, old_stem, new_stem)
            part["index"] = position
            staged.append(part)  # parts are small: no masks, only RLE strings
            position += 1
            if on_image is not None:
                on_image()
    same = all(m.get("seed") == first.get("seed") and m.get("config") == first.get("config")
               for m in manifests)
    counts = {s: sum(1 for p in staged if p["split"] == s) for s in SPLITS}
    extra = {} if same else {"merged_from": [
        {"path": str(d), "seed": m.get("seed"), "config": m.get("config")}
        for d, m in zip(inputs, manifests, strict=True)]}
    # Dataset-level records (split_ratios, a generator's manifest_fields such as the plants'
    # `sources` or the YCB `objects`) survive when every input has the same value; what a
    # shard says about itself does not.
    standard = set(make_manifest("", None, None, [], {})) | {"shard", "num_total", "merged_from"}
    keep = {k: v for k, v in first.items()
            if k not in standard and same and all(m.get(k) == v for m in manifests)}
    manifest = make_manifest(first["generator"], first.get("config") if same else None,
                             first.get("seed") if same else None, first["categories"], counts,
                             created=first["created"], **keep, **extra)
    write_annotations(out, manifest, staged)
    return counts


def _copy_image_files(src: Path, dst: Path, part: dict, old: str, new: str) -> None:
    for folder in ["images", "panoptic"] + [v.split("/")[0] for k, v in part["image"].items()
                                             if k.endswith("_file")]:
        target = dst / folder / f"{new}.png"
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src / folder / f"{old}.png", target)


def _rename_part(part: dict, old: str, new: str) -> dict:
    image = dict(part["image"])
    for key, value in image.items():
        if key == "file_name" or key.endswith("_file"):
            image[key] = value.replace(old, new)
    return {**part, "image": image}
