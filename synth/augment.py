"""The thesis's data augmentation (seed ``001_3a30fc69cbf3b219.txt`` §3.1.2, Table 3.1).

Nine augmentations, applied *in random order* as one sequence with probability 2/3 per image
(the thesis used imgaug; this is the same recipe in albumentations):

=====================  =====================================  ===========
augmentation           details                                probability
=====================  =====================================  ===========
horizontal flip        –                                      0.5
rotation               one of 90°, 180°, 270° (canvas kept)   1
scale x                ×0.8 … ×1.2                            1
scale y                ×0.8 … ×1.2                            1
random crop            0 … 20 % per side, resized back        1
brightness             ×0.8 … ×1.5 (−20 … +50 %)              1
contrast               ×0.75 … ×1.5 about the mean grey        1
Gaussian noise         σ 0 … 5 % of 255, per pixel            1
Gaussian blur          σ 0 … 0.25 px                          0.5
=====================  =====================================  ===========

Random parameters are drawn once per image and applied to every target: the image, the
visible and amodal masks (nearest neighbour), depth and other channels (geometric transforms
only, nearest neighbour, so depth values are never blended), and boxes. Boxes of the output
are the tight boxes of the transformed visible masks (the dataset contract); albumentations'
own box transform is returned beside them.

Two ways in: :func:`augment_arrays` (one image, e.g. training's ``augment: thesis``) and the
``clutterkit augment D --out D2 --copies K`` command (:func:`augment_to`; its options are in
``synth/cli.py``), which writes a new valid dataset with its own card. Importing this module
imports albumentations, and with it torch: only augmentation imports it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import astuple, dataclass, field
from pathlib import Path

import albumentations as A
import cv2
import numpy as np

from clutterkit.config import to_dict
from clutterkit.dataset import (
    MANIFEST,
    SPLITS,
    Dataset,
    Instance,
    Sample,
    iter_parts,
    make_manifest,
    read_manifest,
    read_png,
    write_annotations,
    write_sample,
)
from clutterkit.errors import UserError
from clutterkit.masks import decode_rle, mask_bbox, oos_all
from clutterkit.options import MAX_IMAGES
from clutterkit.outdir import claim_dir
from clutterkit.progress import ProgressBar
from clutterkit.synth.card import write_card
from clutterkit.synth.runner import DATASET_KIND, DATASET_OUTPUTS, dataset_legacy
from clutterkit.validate import validate

# Annotation / image fields that describe the original camera geometry and stop being true
# after an image-space transform; the augmented copy drops them.
GEOMETRY_ANN_FIELDS = ("pose", "grasp", "grasp_alternatives", "amodal_area", "amodal_bbox")
GEOMETRY_IMAGE_FIELDS = ("camera", "oos", "occlusion")


@dataclass
class AugmentConfig:
    """Table 3.1 of seed 001 (§3.1.2). Ranges are (low, high), drawn uniformly per image."""

    sequence_p: float = field(default=2 / 3, metadata={"min": 0.0, "max": 1.0})
    """Probability that the whole sequence is applied to an image (§3.1.2: 2/3)."""
    hflip_p: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Probability of a horizontal flip (Table 3.1: 0.5)."""
    rotations_deg: tuple[float, ...] = (90.0, 180.0, 270.0)
    """Rotation, one of these angles in degrees, counter-clockwise (Table 3.1)."""
    scale_x: tuple[float, float] = (0.8, 1.2)
    """Horizontal scale factor range (Table 3.1: −20 … +20 %)."""
    scale_y: tuple[float, float] = (0.8, 1.2)
    """Vertical scale factor range (Table 3.1: −20 … +20 %)."""
    crop_fraction: tuple[float, float] = (0.0, 0.2)
    """Fraction cropped from each side, then resized back (Table 3.1: 0 … 20 %)."""
    brightness: tuple[float, float] = (0.8, 1.5)
    """Brightness multiplier range (Table 3.1: −20 … +50 %)."""
    contrast: tuple[float, float] = (0.75, 1.5)
    """Contrast factor range about the mean grey (Table 3.1: −25 … +50 %)."""
    noise_std: tuple[float, float] = (0.0, 0.05)
    """Per-pixel Gaussian noise σ as a fraction of 255 (Table 3.1: 0 … 5 %)."""
    blur_sigma: tuple[float, float] = (0.0, 0.25)
    """Gaussian blur σ range in pixels (Table 3.1: 0 … 0.25)."""
    blur_p: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Probability of the blur (Table 3.1: 0.5)."""


def thesis_transforms(config: AugmentConfig) -> list[A.BasicTransform]:
    """The nine albumentations transforms of Table 3.1 (each with its own probability)."""
    rotations = A.OneOf([A.Affine(rotate=(a, a), fit_output=False, border_mode=cv2.BORDER_CONSTANT,
                                  fill=0, fill_mask=0, p=1.0) for a in config.rotations_deg], p=1.0)
    return [
        A.HorizontalFlip(p=config.hflip_p),
        rotations,
        A.Affine(scale={"x": config.scale_x, "y": (1.0, 1.0)}, keep_ratio=False, p=1.0),
        A.Affine(scale={"x": (1.0, 1.0), "y": config.scale_y}, keep_ratio=False, p=1.0),
        A.CropAndPad(percent=(-config.crop_fraction[1], -config.crop_fraction[0]),
                     keep_size=True, sample_independently=True, p=1.0),
        A.ColorJitter(brightness=config.brightness, contrast=0.0, saturation=0.0, hue=0.0, p=1.0),
        A.ColorJitter(brightness=0.0, contrast=config.contrast, saturation=0.0, hue=0.0, p=1.0),
        A.GaussNoise(std_range=config.noise_std, mean_range=(0.0, 0.0), per_channel=True, p=1.0),
        # sigma 0 would make OpenCV derive σ from the kernel size; a floor of 1e-3 is a no-op blur
        A.GaussianBlur(blur_limit=(3, 3), sigma_limit=(max(config.blur_sigma[0], 1e-3),
                                                       max(config.blur_sigma[1], 1e-3)),
                       p=config.blur_p),
    ]


def thesis_pipeline(config: AugmentConfig, channel_names: tuple[str, ...] = ("depth",)) -> A.Compose:
    """An ``A.Compose`` of Table 3.1 in random order, applied with ``config.sequence_p``.

    Targets: ``image`` (H, W, 3) uint8, ``masks`` list of (H, W) uint8, each name of
    ``channel_names`` as a mask-like target (geometric only, nearest), ``bboxes`` in COCO
    xywh pixels with ``labels``.
    """
    transforms = thesis_transforms(config)
    sequence = A.RandomOrder(transforms, n=len(transforms), replace=False, p=config.sequence_p)
    return A.Compose([sequence],
                     bbox_params=A.BboxParams(format="coco", label_fields=["labels"],
                                              min_area=0.0, min_visibility=0.0, clip=True),
                     additional_targets={name: "mask" for name in channel_names},
                     mask_interpolation=cv2.INTER_NEAREST, strict=False)


@dataclass
class Augmented:
    """One augmented image (all arrays in the output image's pixels).

    ``image`` RGB uint8 (H, W, 3); ``visible`` bool (N, H, W); ``amodal`` bool (N, H, W) or
    None; ``channels`` by name, same dtype as given (depth uint16 mm); ``boxes`` float (N, 4)
    COCO xywh, tight boxes of ``visible`` ([0, 0, 0, 0] for an instance that left the image);
    ``transformed_boxes`` (N, 4) xywh, the input boxes as albumentations moved them.
    """

    image: np.ndarray
    visible: np.ndarray
    amodal: np.ndarray | None
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    transformed_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


@functools.lru_cache(maxsize=16)
def _cached_pipeline(config_fields: tuple, channel_names: tuple[str, ...]) -> A.Compose:
    """:func:`thesis_pipeline` memoised by value (building one takes ~15 ms, a tenth of an
    augmentation): a pure function of its arguments, so the cache changes no result."""
    return thesis_pipeline(AugmentConfig(*config_fields), channel_names)


def augment_arrays(image: np.ndarray, visible: np.ndarray, amodal: np.ndarray | None = None,
                   channels: dict[str, np.ndarray] | None = None, *, seed: int,
                   config: AugmentConfig | None = None) -> Augmented:
    """Apply Table 3.1 to one image and everything aligned with it.

    ``image`` RGB uint8 (H, W, 3); ``visible`` bool/uint8 (N, H, W) instance masks;
    ``amodal`` (N, H, W) or None; ``channels`` e.g. ``{"depth": uint16 (H, W) mm}``.
    ``seed`` fixes every random draw (same seed, same output). Output size equals input size.
    """
    config = config or AugmentConfig()
    channels = dict(channels or {})
    visible = np.asarray(visible).astype(np.uint8)
    n = len(visible)
    pipeline = _cached_pipeline(astuple(config), tuple(sorted(channels)))
    pipeline.set_random_seed(int(seed))
    masks = list(visible)
    if amodal is not None:
        masks += list(np.asarray(amodal).astype(np.uint8))
    boxes = [mask_bbox(m) for m in visible]
    keep = [k for k, b in enumerate(boxes) if b[2] > 0 and b[3] > 0]
    out = pipeline(image=image, masks=masks, bboxes=np.array([boxes[k] for k in keep]).reshape(-1, 4),
                   labels=np.array(keep, dtype=np.int64), **channels)
    out_masks = np.asarray(out["masks"]).astype(bool).reshape(len(masks), *out["image"].shape[:2])
    vis_out = out_masks[:n]
    amo_out = out_masks[n:] | vis_out if amodal is not None else None
    moved = np.zeros((n, 4))
    for box, label in zip(out["bboxes"], out["labels"], strict=True):
        moved[int(label)] = box
    return Augmented(image=out["image"], visible=vis_out, amodal=amo_out,
                     channels={name: out[name] for name in channels},
                     boxes=np.array([mask_bbox(m) for m in vis_out]).reshape(n, 4),
                     transformed_boxes=moved)


# ----------------------------------------------------------------------------- offline command


def copy_seed(seed: int, image_id: int, copy: int) -> int:
    """The albumentations seed of copy ``copy`` of source image ``image_id`` (pure function)."""
    return int(np.random.default_rng([int(seed), int(image_id), int(copy)]).integers(2**31 - 1))


def _sample_from_part(ds: Dataset, part: dict) -> tuple[np.ndarray, list[dict], np.ndarray,
                                                        np.ndarray | None, dict[str, np.ndarray]]:
    image = ds.read_image(part["image"])
    anns = part["annotations"]
    shape = image.shape[:2]
    visible = np.array([decode_rle(a["segmentation"]) for a in anns], bool).reshape(-1, *shape)
    has_amodal = bool(anns) and all("amodal_segmentation" in a for a in anns)
    amodal = (np.array([decode_rle(a["amodal_segmentation"]) for a in anns], bool).reshape(-1, *shape)
              if has_amodal else None)
    channels = {}
    for key, rel in part["image"].items():
        if key.endswith("_file") and key != "file_name":
            name = key[: -len("_file")]
            channels[name] = read_png(ds.root / rel, color=False)
            if channels[name].ndim == 3:  # colour channels (fused) are stored BGR by OpenCV
                channels[name] = cv2.cvtColor(channels[name], cv2.COLOR_BGR2RGB)
    return image, anns, visible, amodal, channels


def _augmented_sample(image, anns, visible, amodal, channels, stuff_id, seed, config,
                      source_fields: dict) -> Sample:
    result = augment_arrays(image, visible, amodal, channels, seed=seed, config=config)
    instances = []
    for k, ann in enumerate(anns):
        extra = {key: value for key, value in ann.items()
                 if key not in ("category_id", "segmentation", "area", "bbox", "iscrowd",
                                "amodal_segmentation", "visible_fraction", *GEOMETRY_ANN_FIELDS)}
        amo = result.amodal[k] if result.amodal is not None else None
        instances.append(Instance(int(ann["category_id"]), result.visible[k], amo, extra))
    fields = {key: value for key, value in source_fields.items()
              if not key.endswith("_file") and key not in ("file_name", "height", "width",
                                                           *GEOMETRY_IMAGE_FIELDS)}
    if "oos" in source_fields and len(instances):
        amodal_list = [i.amodal if i.amodal is not None else i.visible for i in instances]
        fields["oos"] = oos_all([i.visible for i in instances], amodal_list)
    return Sample(image=result.image, instances=instances, channels=result.channels,
                  fields=fields, stuff_category_id=stuff_id)


def augment_dataset(source: Path, out: Path, *, copies: int, seed: int,
                    splits: tuple[str, ...] = ("train",), keep_originals: bool = True,
                    config: AugmentConfig | None = None,
                    on_image: Callable[[], None] | None = None) -> dict[str, int]:
    """Write ``out``: every image of ``source``, plus ``copies`` augmented copies of each image
    of ``splits`` (same split as its source). Returns the image count per split.

    Output order: per source image (by id), the original (when ``keep_originals``) and then its
    copies 1…K. Copy ``c`` of image ``i`` uses :func:`copy_seed` ``(seed, i, c)``. Geometry
    fields that no longer hold (``pose``, ``camera``, ``grasp``) are dropped from copies;
    ``augmented_from`` (source image id) and ``augment_copy`` are added. Instances pushed out of
    the frame are dropped. The manifest keeps the source's generator, config and categories
    and records the augmentation under ``augmented``. ``on_image()`` is called after each
    source image (for a progress bar).
    """
    config = config or AugmentConfig()
    ds = Dataset(source)
    stuff = [c["id"] for c in ds.categories if not c.get("isthing", 1)]
    stuff_id = stuff[0] if stuff else None
    parts = []
    position = 0
    for part in iter_parts(source):
        image, anns, visible, amodal, channels = _sample_from_part(ds, part)
        has_stuff = any(s["category_id"] == stuff_id for s in part["segments_info"])
        source_id = part["index"] + 1
        variants = [0] if keep_originals else []
        if part["split"] in splits:
            variants += list(range(1, copies + 1))
        elif not keep_originals:
            variants = [0]  # splits not augmented are copied as they are
        for c in variants:
            if c == 0:
                sample = Sample(image=image, instances=[
                    Instance(int(a["category_id"]), visible[k],
                             amodal[k] if amodal is not None else None,
                             {key: v for key, v in a.items()
                              if key not in ("category_id", "segmentation", "area", "bbox",
                                             "iscrowd", "amodal_segmentation", "amodal_area",
                                             "amodal_bbox")})
                    for k, a in enumerate(anns)], channels=channels,
                    fields={key: v for key, v in part["image"].items()
                            if not key.endswith("_file") and key not in ("file_name", "height",
                                                                         "width")},
                    stuff_category_id=stuff_id if has_stuff else None)
                sample.fields["augmented_from"] = source_id
                sample.fields["augment_copy"] = 0
            else:
                sample = _augmented_sample(image, anns, visible, amodal, channels,
                                           stuff_id if has_stuff else None,
                                           copy_seed(seed, source_id, c), config, part["image"])
                sample.fields["augmented_from"] = source_id
                sample.fields["augment_copy"] = c
            parts.append(write_sample(out, position, part["split"], sample))
            position += 1
        if on_image is not None:
            on_image()
    counts = {s: sum(1 for p in parts if p["split"] == s) for s in SPLITS}

    manifest = make_manifest(ds.manifest["generator"], ds.manifest.get("config"),
                             ds.manifest.get("seed"), ds.categories, counts,
                             augmented={"source": str(source), "copies": copies, "seed": seed,
                                        "splits": list(splits), "keep_originals": keep_originals,
                                        "recipe": "seed 001 Table 3.1", "config": to_dict(config)})
    for key in ("split_ratios",):
        if key in ds.manifest:
            manifest[key] = ds.manifest[key]
    write_annotations(out, manifest, parts)
    return counts


def augment_to(dataset: Path, out: Path, *, copies: int = 2, seed: int = 0,
               splits: str = "train", keep_originals: bool = True, overwrite: bool = False,
               progress: bool = False) -> str:
    """``clutterkit augment``: write ``out``, the augmented copy of ``dataset`` (see
    :func:`augment_dataset`), with its card, validated. ``splits``: comma list of split names.

    Every check runs first; then ``out`` is claimed as a dataset folder (kind ``dataset``):
    ``overwrite`` replaces only a dataset clutterkit wrote, never ``dataset`` itself or a
    folder holding it. Returns the one-line summary.
    """
    if copies < 1:
        raise UserError(f"--copies {copies}: need at least 1")
    chosen = tuple(s.strip() for s in splits.split(",") if s.strip())
    unknown = [s for s in chosen if s not in SPLITS]
    if unknown or not chosen:
        raise UserError(f"--splits {splits!r}: expected a comma list of {', '.join(SPLITS)}")
    if not (Path(dataset) / MANIFEST).is_file():
        raise UserError(f"{dataset}: not a clutterkit dataset (no {MANIFEST})")
    total = sum(read_manifest(dataset)["splits"].values())
    if total * (1 + copies) > MAX_IMAGES:
        raise UserError(f"--copies {copies}: {total} images with {copies} copies each exceed "
                        f"{MAX_IMAGES} images, the most one dataset holds")
    claim = claim_dir(out, DATASET_KIND, owned=DATASET_OUTPUTS, overwrite=overwrite,
                      inputs=[dataset], legacy=dataset_legacy(out))
    try:
        with ProgressBar("augmenting", total, enabled=progress) as bar:
            counts = augment_dataset(dataset, out, copies=copies, seed=seed, splits=chosen,
                                     keep_originals=keep_originals, on_image=bar.advance)
        write_card(out)
        validate(out)
    except BaseException:  # a bad source image half-way: leave no half dataset behind
        claim.discard()
        raise
    finally:
        claim.release()
    return (f"wrote {sum(counts.values())} images (train/val/test {counts['train']}/"
            f"{counts['val']}/{counts['test']}) to {out}; card: {Path(out) / 'card.md'}")
