"""Merge finished datasets into one: images renumbered in input order, ids re-assigned.

Check, then write: :func:`read_inputs` reads and checks every input (manifests, generator
and categories, each record's COCO fields, every file the merge copies) without touching
disk, so the CLI refuses a bad input before it claims ``--out``; :func:`write_merged` then
writes what it read. :func:`merge` does both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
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
from clutterkit.outdir import copy_file


@dataclass
class MergeInputs:
    """The checked inputs of a merge: their folders, manifests and parts (image order)."""

    folders: list[Path]
    manifests: list[dict]
    parts: list[tuple[Path, dict]]  # (input folder, part): parts are small, RLE strings only

    @property
    def num_images(self) -> int:
        """The number of images the merged dataset holds."""
        return len(self.parts)


def read_inputs(inputs: list[Path]) -> MergeInputs:
    """Read and check the datasets to merge; writes nothing.

    Refused with one :class:`~clutterkit.dataset.DatasetError` line: a folder that is not a
    dataset, inputs of another generator or category set than the first, a record without
    its COCO fields, an image or channel file (``images/``, ``panoptic/``, ``depth/`` …) that
    is missing.
    """
    folders = [Path(d) for d in inputs]
    manifests = [read_manifest(d) for d in folders]
    first = manifests[0]
    for d, m in zip(folders, manifests, strict=True):
        if m["generator"] != first["generator"] or m["categories"] != first["categories"]:
            raise DatasetError(f"{d}: generator or categories differ from {folders[0]}; "
                               "only datasets of one generator and category set can be merged")
    parts = []
    for d in folders:
        for part in iter_parts(d):
            for source in _image_files(d, part):
                if not source.is_file():
                    raise DatasetError(f"{source}: missing (image {part['index'] + 1} of the "
                                       f"dataset {d}); restore it or leave {d} out of the "
                                       "merge")
            parts.append((d, part))
    return MergeInputs(folders, manifests, parts)


def write_merged(read: MergeInputs, out: Path,
                 on_image: Callable[[], None] | None = None) -> dict[str, int]:
    """Write the merged dataset of :func:`read_inputs`'s ``read`` into ``out`` (claimed by
    the caller): image files copied atomically, then the COCO files and the manifest.

    Returns the image counts per split; ``on_image()`` is called after each image.
    """
    out = Path(out)
    staged = []
    for position, (d, part) in enumerate(read.parts):
        old_stem, new_stem = image_stem(part["index"]), image_stem(position)
        for source in _image_files(d, part):
            copy_file(source, out / source.parent.name / f"{new_stem}.png")
        part = _rename_part(part, old_stem, new_stem)
        part["index"] = position
        staged.append(part)
        if on_image is not None:
            on_image()
    manifests, first = read.manifests, read.manifests[0]
    same = all(m.get("seed") == first.get("seed") and m.get("config") == first.get("config")
               for m in manifests)
    counts = {s: sum(1 for p in staged if p["split"] == s) for s in SPLITS}
    extra = {} if same else {"merged_from": [
        {"path": str(d), "seed": m.get("seed"), "config": m.get("config")}
        for d, m in zip(read.folders, manifests, strict=True)]}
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


def merge(inputs: list[Path], out: Path,
          on_image: Callable[[], None] | None = None) -> dict[str, int]:
    """Merge datasets into ``out``: images renumbered in input order, ids re-assigned.

    Merging the shards ``1/N … N/N`` of one run, in order, gives the same bytes as the run
    itself. Inputs must share generator and categories. Returns the counts per split.
    ``on_image()`` is called after each image is copied (for a progress bar). Every input
    is checked (:func:`read_inputs`) before anything is written.
    """
    return write_merged(read_inputs(inputs), out, on_image)


def _image_files(src: Path, part: dict) -> list[Path]:
    """The files of one image in the dataset ``src``: its image, panoptic PNG and channels."""
    stem = image_stem(part["index"])
    folders = ["images", "panoptic"]
    for key, value in part["image"].items():
        if not key.endswith("_file"):
            continue
        folder = value.split("/")[0] if isinstance(value, str) else ""
        if folder in ("", ".", "..") or "\\" in folder:
            raise DatasetError(f"{src}: image {part['index'] + 1} {key} {str(value)[:60]!r} is "
                               "not a file in a folder of the dataset (e.g. depth/000000.png)")
        folders.append(folder)
    return [src / folder / f"{stem}.png" for folder in folders]


def _rename_part(part: dict, old: str, new: str) -> dict:
    image = dict(part["image"])
    for key, value in image.items():
        if key == "file_name" or key.endswith("_file"):
            image[key] = value.replace(old, new)
    return {**part, "image": image}
