"""A torch ``Dataset`` over a clutterkit dataset directory, yielding torchvision-style samples.

A sample is a plain dict (DESIGN.md, "Training contract")::

    {"image": float32 tensor (C, H, W), values in [0, 1] (H, W: the stored size, the crop
               with ``crop_size``, or input_size²),
     "target": {"boxes": float32 (N, 4) xyxy pixels of "image",
                "labels": int64 (N,), contiguous 1..K (0 is background, never a label),
                "masks": uint8 (N, H, W) visible masks,
                "image_id": int64 scalar (the dataset's image id),
                "area": float32 (N,) mask pixel counts, "iscrowd": int64 (N,) zeros,
                "orig_size": int64 (2,) (H0, W0) of the stored image,
                "occluded_by": bool (N, N), datasets of the plant seed's four roles only:
                               [i, j] True when instance j lies on top of instance i and their
                               masks touch in the stored pixels of this image or crop, before
                               any ``input_size`` resize (:func:`touching_occlusions`)}}

Labels are contiguous indices of the dataset's *thing* categories in id order; the mapping
back to the dataset's category ids is :attr:`SegmentationDataset.label_to_category`.

Inputs (``--input``), channel order as listed:

- ``rgb``   3 channels, ``images/`` / 255;
- ``fused`` 3 channels, the F-RGBD image ``fused/`` / 255 (seed 000, Eq. 1);
- ``depth`` 1 channel, ``depth/`` (uint16 mm) normalised per image to [0, 1] over the valid
  (non-zero) readings, invalid pixels 0;
- ``rgbd``  4 channels, ``rgb`` then ``depth``.

Each input kind has an :class:`InputSpec` (:data:`INPUT_SPECS`): its channels with the mean
and standard deviation the model normalises them with. The dataset hands it to the model
builder (``BUILDERS[name](num_classes, dataset.input_spec, model_cfg)``) and the engine stores
``spec.to_dict()`` in every checkpoint's ``meta["input_spec"]``, so a model is rebuilt with the
statistics it was trained with.

Resizing: with ``input_size`` S > 0 every image becomes S×S (aspect not kept, like YOLACT's
550² and the thesis's 448² square mode); masks use nearest-neighbour; boxes are recomputed
from the resized masks and instances that vanish are dropped. ``input_size`` 0 keeps sizes.

Native-scale crops (``crop_size`` C, training only; the plant presets): after augmentation
and :func:`to_input` (so depth keeps its whole-image normalisation), a C×C window of the
stored pixels is cut out at native scale, no resampling (a side shorter than C stays whole:
no padding). With probability ``crop_on_instance`` (0.9) the window is placed around a random
pixel of a random instance's mask (albumentations' ``CropNonEmptyMaskIfExists``: every such
crop holds part of an instance), otherwise uniformly (``RandomCrop``: background-only crops
teach the model to stay silent on empty table). Instances cut by the border keep their pixels
inside the window (masks clipped), boxes and areas are recomputed from the clipped masks, and
an instance left with fewer than ``crop_min_area`` (24) pixels, or with less than
``crop_min_fraction`` of its own pixels (default 0), is dropped; its remnant pixels become
background of the crop. ``crop_around`` ``instance`` places an instance crop so that a random
instance's whole box lies inside the window (albumentations' ``AtLeastOneBBoxRandomCrop``)
instead of around one of its pixels, which leaves the instance a sliver at the window's edge
as often as not: at the default 384 px on the plant set, 53 % of the training instances
touched the window's border and 12 % kept under a quarter of their pixels, where whole test
images have almost none. The window comes from ``numpy.random.default_rng([seed, epoch,
image index, 1])``, a stream of its own, so a crop never changes the augmentation's draws.
Occlusion roles in a crop (``crop_roles``, datasets named by the plant seed's four classes
with ``occluded_by``): the roles are relations (seed 002 §3.1), so a window that cuts a
cutting's occluder away changes what it is. With ``recompute`` (the default) they are
re-derived inside the window (:func:`touching_occlusions`, :func:`roles_of`): a kept instance
is Occluded when one of its ``occluded_by`` partners is kept and touches it inside the
window, Target when it is not
occluded and occludes a kept one there, Singularized otherwise; Remains (a property of the
piece, not a relation) stay Remains, as the generator labels them. ``keep`` keeps the stored
roles (the earlier behaviour: a lone cutting may be labelled Target). Other datasets are not
touched.
``input_size`` S > 0 still resizes the crop to S×S afterwards; the native presets use
``input_size`` 0, so training sees C×C crops and validation and ``predict`` see whole images at
their stored size (fully convolutional models; boxes and masks come back in stored pixels).

Augmentation (training only, on the stored arrays before resizing): ``none``; ``flip``
(horizontal, p 0.5); ``thesis`` — Table 3.1 of seed 001 (``001_3a30fc69cbf3b219.txt``, §3.1
"Data Augmentation") through :func:`clutterkit.synth.augment.augment_arrays` (the YCB
issue's pipeline): flip, rotation by 90/180/270°, scale x/y ±20 %, crop 0–20 %, brightness,
contrast, noise, blur, in random order with probability 2/3. Masks and depth follow every
geometric step; pixel-level steps touch only the colour image. Random parameters come from
``numpy.random.default_rng([seed, epoch, image index])``, so a run is reproducible for any
number of workers and after a resume.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from clutterkit.dataset import Dataset, DatasetError
from clutterkit.errors import UserError
from clutterkit.inputs import check_kind, dataset_channels, uses_colour, uses_depth
from clutterkit.masks import decode_rle
from clutterkit.synth.fusion import FusionConfig, fuse_rgbd
from clutterkit.synth.sources import SEED_CLASS_NAMES


@dataclass(frozen=True)
class InputSpec:
    """What a model's input tensor holds: float32 (C, H, W), values in [0, 1] as
    :func:`to_input` makes them, normalised inside the model as ``(x − mean) / std``.

    ``kind``: the ``--input`` name; ``channels``: one name per channel, in tensor order;
    ``mean`` / ``std``: per channel, in the [0, 1] units of the tensor; ``colour_channels``:
    how many leading channels are RGB-like (pretrained first-conv filters are copied to these;
    every later channel starts as the mean of the colour filters, see
    :func:`clutterkit.train.models.backbone.adapt_first_conv`).
    """

    kind: str
    channels: tuple[str, ...]
    mean: tuple[float, ...]
    std: tuple[float, ...]
    colour_channels: int

    @property
    def num_channels(self) -> int:
        """C, the number of input channels."""
        return len(self.channels)

    def to_dict(self) -> dict:
        """JSON-able form (the checkpoint's ``meta["input_spec"]``)."""
        return {"kind": self.kind, "channels": list(self.channels), "mean": list(self.mean),
                "std": list(self.std), "colour_channels": self.colour_channels}

    @classmethod
    def from_dict(cls, data: dict) -> InputSpec:
        """Inverse of :meth:`to_dict`; UserError naming the field when one is missing or the
        lengths disagree."""
        try:
            spec = cls(str(data["kind"]), tuple(str(c) for c in data["channels"]),
                       tuple(float(v) for v in data["mean"]),
                       tuple(float(v) for v in data["std"]), int(data["colour_channels"]))
        except (KeyError, TypeError, ValueError) as err:
            raise UserError(f"input spec {data!r}: missing or bad field ({err})") from None
        if not len(spec.channels) == len(spec.mean) == len(spec.std) or \
                not 0 <= spec.colour_channels <= len(spec.channels) or min(spec.std) <= 0:
            raise UserError(f"input spec {data!r}: channels, mean and std must have one entry "
                            "per channel, std > 0, colour_channels ≤ channels")
        return spec


IMAGENET_MEAN = (0.485, 0.456, 0.406)
"""ImageNet RGB mean (torchvision's weights' transforms), inputs in [0, 1]."""
IMAGENET_STD = (0.229, 0.224, 0.225)
"""ImageNet RGB standard deviation."""
FUSED_MEAN = (0.587, 0.584, 0.538)
"""F-RGBD channel means, measured over every pixel of the default cucumber set
``clutterkit synth cucumbers --num 80 --set pile.max=12`` (seed 0; α 0.75, seed 000 §2.4).
Eq. 1 adds the depth grey level to each colour channel and the per-image min–max rescale
stretches the result, so the image is brighter and flatter than RGB (that set's RGB:
mean 0.538/0.534/0.455, std 0.239/0.224/0.206): ImageNet statistics do not fit it."""
FUSED_STD = (0.190, 0.183, 0.175)
"""F-RGBD channel standard deviations, same measurement as :data:`FUSED_MEAN`."""
DEPTH_MEAN, DEPTH_STD = 0.134, 0.092
"""Mean and standard deviation of :func:`normalise_depth`'s output (per-image min–max of the
valid readings, 0 = nearest, 1 = farthest), measured on the same cucumber set: piles fill the
view near the nearest reading, so values crowd towards 0."""

INPUT_SPECS: dict[str, InputSpec] = {
    "rgb": InputSpec("rgb", ("red", "green", "blue"), IMAGENET_MEAN, IMAGENET_STD, 3),
    "fused": InputSpec("fused", ("fused_red", "fused_green", "fused_blue"), FUSED_MEAN,
                       FUSED_STD, 3),
    "depth": InputSpec("depth", ("depth",), (DEPTH_MEAN,), (DEPTH_STD,), 0),
    "rgbd": InputSpec("rgbd", ("red", "green", "blue", "depth"), IMAGENET_MEAN + (DEPTH_MEAN,),
                      IMAGENET_STD + (DEPTH_STD,), 3),
}
"""The input spec of each ``--input`` choice."""

INPUT_CHANNELS = {kind: spec.num_channels for kind, spec in INPUT_SPECS.items()}
"""Number of model input channels for each ``--input`` choice."""

AUGMENTS = ("none", "flip", "thesis")


def input_spec(input_kind: str) -> InputSpec:
    """The :class:`InputSpec` of ``input_kind`` (rgb|fused|depth|rgbd); UserError otherwise."""
    return INPUT_SPECS[check_kind(input_kind)]


LEGACY_KINDS = {1: "depth", 3: "rgb", 4: "rgbd"}
"""The input kind a bare channel count stands for in :func:`as_input_spec` (callers written
before input specs passed ``in_channels``)."""


def as_input_spec(spec: InputSpec | str | int) -> InputSpec:
    """An :class:`InputSpec` from itself, an input kind name (``"fused"``) or a bare channel
    count (1 depth, 3 rgb, 4 rgbd: :data:`LEGACY_KINDS`). ValueError for other counts (pass a
    spec: a channel count cannot tell rgb from fused statistics)."""
    if isinstance(spec, InputSpec):
        return spec
    if isinstance(spec, str):
        return input_spec(spec)
    if isinstance(spec, int) and spec in LEGACY_KINDS:
        return INPUT_SPECS[LEGACY_KINDS[spec]]
    raise ValueError(f"input spec {spec!r}: expected an InputSpec, an input kind "
                     f"({', '.join(INPUT_SPECS)}) or a channel count in {sorted(LEGACY_KINDS)}")


def checkpoint_input_spec(meta: dict) -> InputSpec:
    """The input spec a checkpoint's model was trained with: ``meta["input_spec"]`` (written by
    the engine), else the spec of ``meta["input"]`` (checkpoints from before input specs)."""
    if meta.get("input_spec"):
        return InputSpec.from_dict(meta["input_spec"])
    return input_spec(meta.get("input", "rgb"))


def input_channels(input_kind: str) -> int:
    """Channel count of ``input_kind`` (rgb|fused|depth|rgbd); UserError for anything else."""
    return input_spec(input_kind).num_channels


def check_input_available(ds: Dataset, images: list[dict], input_kind: str, split: str) -> None:
    """Raise UserError when an image of ``split`` lacks a channel ``input_kind`` needs."""
    input_channels(input_kind)
    for channel in dataset_channels(input_kind):
        missing = [img["id"] for img in images if f"{channel}_file" not in img]
        if missing:
            generator = ds.manifest.get("generator")
            raise UserError(
                f"--input {input_kind}: dataset {ds.root} (generator {generator!r}) has no "
                f"{channel!r} channel for {len(missing)} of {len(images)} {split} images "
                f"(first: image {missing[0]}, no '{channel}_file' field); use --input rgb or a "
                f"dataset with {channel}/ images"
                + (" (make one with `clutterkit fuse`)" if channel == "fused" else ""))


def normalise_depth(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 depth (H, W) in mm → float32 (H, W) in [0, 1] over valid readings; 0 = no reading."""
    depth = depth_mm.astype(np.float32)
    valid = depth > 0
    if not valid.any():
        return np.zeros_like(depth)
    lo, hi = float(depth[valid].min()), float(depth[valid].max())
    out = np.zeros_like(depth)
    out[valid] = (depth[valid] - lo) / max(hi - lo, 1.0)
    return out


def load_raw(ds: Dataset, image: dict, input_kind: str) -> tuple[np.ndarray | None,
                                                                  np.ndarray | None]:
    """The stored arrays an input needs: (colour RGB uint8 (H, W, 3) or None, depth uint16 mm
    (H, W) or None); colour is ``images/`` (rgb, rgbd) or ``fused/`` (fused)."""
    colour = None
    if uses_colour(input_kind):
        colour = ds.read_image(image)
    elif input_kind == "fused":
        colour = ds.read_channel(image, "fused")
    depth = ds.read_channel(image, "depth") if uses_depth(input_kind) else None
    return colour, depth


def frame_input(input_kind: str, colour: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """A camera frame as model input float32 (H, W, C) in [0, 1], as the datasets store it:
    ``colour`` (H, W, 3) uint8 RGB and ``depth_m`` (H, W) float metres along the optical axis
    (0 = no reading) become uint16 millimetres, ``fused`` the F-RGBD image of both
    (:func:`clutterkit.synth.fusion.fuse_rgbd`, default settings), then :func:`to_input`."""
    depth_m = np.asarray(depth_m, np.float64)
    if input_kind == "fused":
        return to_input(fuse_rgbd(colour, depth_m.astype(np.float32), FusionConfig())[0], None)
    depth_mm = np.clip(np.round(depth_m * 1000.0), 0, 65535).astype(np.uint16)
    return to_input(colour if uses_colour(input_kind) else None,
                    depth_mm if uses_depth(input_kind) else None)


def to_input(colour: np.ndarray | None, depth: np.ndarray | None) -> np.ndarray:
    """Model input float32 (H, W, C) in [0, 1]: colour / 255, then normalised depth."""
    parts = []
    if colour is not None:
        parts.append(colour.astype(np.float32) / 255.0)
    if depth is not None:
        parts.append(normalise_depth(depth)[..., None])
    return np.concatenate(parts, axis=-1)


def resize_input(array: np.ndarray, size: int) -> np.ndarray:
    """Resize a float (H, W, C) input to (size, size, C) bilinearly; ``size`` 0 = unchanged."""
    if size <= 0 or array.shape[:2] == (size, size):
        return array
    out = cv2.resize(array, (size, size), interpolation=cv2.INTER_LINEAR)
    return out[..., None] if out.ndim == 2 else out


def to_tensor(array: np.ndarray) -> torch.Tensor:
    """float32 (H, W, C) numpy → contiguous float32 (C, H, W) tensor."""
    return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1), dtype=np.float32))


def masks_to_boxes_xyxy(masks: np.ndarray) -> np.ndarray:
    """Tight xyxy boxes (N, 4) float32 of bool masks (N, H, W); x1 = last column + 1."""
    boxes = np.zeros((len(masks), 4), np.float32)
    for k, mask in enumerate(masks):
        ys, xs = np.nonzero(mask)
        boxes[k] = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    return boxes


CROP_ON_INSTANCE = 0.9
"""Share of native-scale crops placed around an instance pixel (the rest are uniform)."""
CROP_MIN_AREA = 24
"""Fewest pixels an instance cut by a crop's border keeps to stay a training instance (a
5-px stem 5 px into the window; a smaller stub is no shape a model could learn)."""
CROP_AROUND = ("pixel", "instance")
"""Where an instance crop goes: around a random mask pixel (the instance may be a sliver at
the window's edge) or around the whole box of a random instance (``instance``)."""
CROP_ROLES = ("recompute", "keep")
"""How a crop labels occlusion roles (module docstring, "Occlusion roles in a crop")."""


@functools.lru_cache(maxsize=16)
def _crop_pipeline(height: int, width: int, placement: str):
    """An albumentations crop of ``height``×``width`` px: ``uniform``, around a mask ``pixel``
    or holding a random ``instance``'s whole box (``AtLeastOneBBoxRandomCrop`` with no erosion;
    a box larger than the window gets a window inside it). The last takes ``bboxes`` (xyxy
    pixels) and ``box_index``."""
    import albumentations as A  # start-up: defers numpy, scipy, albumentations

    if placement == "instance":
        return A.Compose([A.AtLeastOneBBoxRandomCrop(height, width, erosion_factor=0.0)],
                         bbox_params=A.BboxParams(format="pascal_voc", clip=True,
                                                  label_fields=["box_index"]))
    crop = A.CropNonEmptyMaskIfExists(height, width) if placement == "pixel" else \
        A.RandomCrop(height, width)
    return A.Compose([crop])


def random_crop(array: np.ndarray, masks: np.ndarray, crop_size: int,
                rng: np.random.Generator, *, on_instance: float = CROP_ON_INSTANCE,
                min_area: int = CROP_MIN_AREA, around: str = "pixel",
                min_fraction: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A native-scale training crop (module docstring, "Native-scale crops").

    ``array``: float32 (H, W, C) model input; ``masks``: bool/uint8 (N, H, W) instance masks in
    the same pixels; ``crop_size``: side C of the window in pixels (a shorter image side stays
    whole, nothing is padded or resampled); ``rng``: draws the window (same state, same crop).
    ``around``: where an instance crop (probability ``on_instance``) goes,
    :data:`CROP_AROUND`. Returns ``(array (h, w, C), masks bool (M, h, w), keep bool (N,))``
    with h = min(C, H), w = min(C, W): ``keep`` marks the instances with at least
    ``min_area`` pixels and at least ``min_fraction`` of their own pixels inside the window
    (their masks clipped to it, in input order); the others are dropped.
    """
    height, width = array.shape[:2]
    size = (min(int(crop_size), height), min(int(crop_size), width))
    if around not in CROP_AROUND:
        raise UserError(f"crop_around {around!r}: expected one of {', '.join(CROP_AROUND)}")
    on = len(masks) > 0 and bool(rng.random() < on_instance)
    pipeline = _crop_pipeline(*size, around if on else "uniform")
    pipeline.set_random_seed(int(rng.integers(2**31)))
    data = {"image": array}
    if len(masks):
        data["masks"] = np.ascontiguousarray(masks, dtype=np.uint8)
    if on and around == "instance":
        present = [k for k, m in enumerate(data["masks"]) if m.any()]  # augmented away: none
        data["bboxes"] = masks_to_boxes_xyxy(data["masks"][present]).reshape(-1, 4)
        data["box_index"] = present
    out = pipeline(**data)
    if not len(masks):
        return out["image"], np.zeros((0, *size), bool), np.zeros(0, bool)
    cut = np.asarray(out["masks"]).astype(bool).reshape(len(masks), *size)
    inside = cut.sum(axis=(1, 2))
    whole = np.asarray(masks, bool).sum(axis=(1, 2))
    keep = (inside >= min_area) & (inside >= min_fraction * whole)
    return out["image"], cut[keep], keep


ROLE_CONTACT_PX = 2
"""Two instances touch inside a window when one's mask, dilated by this many pixels, meets
the other's (the occluder's visible pixels border the occluded one's where it covers it)."""


def touching_occlusions(masks: np.ndarray, occluded_by: list[list[int]]) -> np.ndarray:
    """Which stored occlusions hold in the pixels at hand: bool (N, N), ``[i, j]`` True when
    instance j lies on top of instance i (j in ``occluded_by[i]``, indices into these N) and
    their visible masks touch (:data:`ROLE_CONTACT_PX`). ``masks``: bool (N, h, w) visible
    masks of the image or crop."""
    kernel = np.ones((2 * ROLE_CONTACT_PX + 1,) * 2, np.uint8)
    holds = np.zeros((len(masks), len(masks)), bool)
    for i, above in enumerate(occluded_by):
        if not above:
            continue
        grown = cv2.dilate(masks[i].astype(np.uint8), kernel).astype(bool)
        for j in above:
            holds[i, j] = bool(np.any(grown & masks[j]))
    return holds


def roles_of(holds: np.ndarray, remains: np.ndarray) -> list[str]:
    """The seed's occlusion roles (002 §3.1, :data:`SEED_CLASS_NAMES`) from occlusions:
    ``holds`` bool (N, N), ``[i, j]`` = j lies on top of i; ``remains`` bool (N,), the pieces
    that are Remains whatever lies on them. Returns the N role names: Remains; Occluded when
    something lies on it; Target when it lies on another; Singularized otherwise."""
    target, occluded, singularized, remains_name = SEED_CLASS_NAMES
    holds = np.asarray(holds, bool).reshape(len(remains), len(remains))
    return [remains_name if remains[i] else occluded if holds[i].any()
            else target if holds[:, i].any() else singularized for i in range(len(remains))]


class SegmentationDataset(torch.utils.data.Dataset):
    """Samples of one split of a dataset directory (see the module docstring for the format).

    ``root``: the dataset folder; ``split``: train|val|test; ``input_kind``: rgb|fused|depth|
    rgbd; ``input_size``: square side in pixels (0 = keep); ``augment``: none|flip|thesis;
    ``crop_size``: side of the native-scale training crop in pixels (None = whole images;
    ``crop_on_instance``, ``crop_min_area``, ``crop_around`` and ``crop_min_fraction`` as
    ``on_instance``, ``min_area``, ``around`` and ``min_fraction`` of :func:`random_crop`;
    ``crop_roles``:
    recompute|keep, module docstring "Occlusion roles in a crop"); ``seed``: the run
    seed for augmentation and crops. Call :meth:`set_epoch` before each epoch.
    ``input_spec``: the :class:`InputSpec` of ``input_kind`` (for the model builder);
    ``channels``: its channel count.
    """

    def __init__(self, root: str | Path, split: str, *, input_kind: str = "rgb",
                 input_size: int = 0, augment: str = "none", seed: int = 0,
                 crop_size: int | None = None, crop_on_instance: float = CROP_ON_INSTANCE,
                 crop_min_area: int = CROP_MIN_AREA, crop_roles: str = "recompute",
                 crop_around: str = "pixel", crop_min_fraction: float = 0.0):
        if augment not in AUGMENTS:
            raise UserError(f"augment {augment!r}: expected one of {', '.join(AUGMENTS)}")
        if crop_size is not None and int(crop_size) < 16:
            raise UserError(f"crop_size {crop_size}: a crop must be at least 16 px (or null "
                            "for whole images)")
        if crop_roles not in CROP_ROLES:
            raise UserError(f"crop_roles {crop_roles!r}: expected one of {', '.join(CROP_ROLES)}")
        if not 0.0 <= crop_on_instance <= 1.0 or crop_min_area < 1:
            raise UserError(f"crop_on_instance {crop_on_instance} must lie in [0, 1] and "
                            f"crop_min_area {crop_min_area} be ≥ 1")
        if crop_around not in CROP_AROUND or not 0.0 <= crop_min_fraction <= 1.0:
            raise UserError(f"crop_around {crop_around!r} must be one of "
                            f"{', '.join(CROP_AROUND)} and crop_min_fraction "
                            f"{crop_min_fraction} lie in [0, 1]")
        self.ds = Dataset(root)
        self.split = split
        try:
            data = self.ds.load(split)
        except DatasetError as err:
            raise UserError(f"--data {root}: split {split!r} cannot be read ({err})") from None
        self.images = sorted(data["images"], key=lambda im: im["id"])
        if not self.images:
            raise UserError(f"--data {root}: split {split!r} has no images")
        self.gt = data
        things = sorted((c for c in self.ds.categories if c.get("isthing", 1)),
                        key=lambda c: c["id"])
        if not things:
            raise UserError(f"--data {root}: no thing categories (isthing 1) to train on")
        self.categories = things
        self.label_to_category = {k + 1: c["id"] for k, c in enumerate(things)}
        self.category_to_label = {c: k for k, c in self.label_to_category.items()}
        self.anns: dict[int, list[dict]] = {im["id"]: [] for im in self.images}
        for ann in data["annotations"]:
            if ann.get("iscrowd", 0) or ann["category_id"] not in self.category_to_label:
                continue
            self.anns.setdefault(ann["image_id"], []).append(ann)
        for anns in self.anns.values():
            anns.sort(key=lambda a: a["id"])
        check_input_available(self.ds, self.images, input_kind, split)
        self.input_kind = input_kind
        self.input_spec = input_spec(input_kind)
        self.channels = self.input_spec.num_channels
        self.input_size = int(input_size)
        self.augment = augment
        self.crop_size = None if crop_size is None else int(crop_size)
        self.crop_on_instance, self.crop_min_area = float(crop_on_instance), int(crop_min_area)
        self.crop_around, self.crop_min_fraction = crop_around, float(crop_min_fraction)
        names = {c["id"]: c["name"] for c in things}
        seed_roles = set(SEED_CLASS_NAMES) <= set(names.values())
        self.role_names = names if (crop_roles == "recompute" and seed_roles) else None
        self.occlusions = seed_roles  # targets carry "occluded_by" (module docstring)
        self.seed = int(seed)
        self.epoch = 0

    @property
    def num_classes(self) -> int:
        """Thing classes + 1 (background), torchvision's convention."""
        return len(self.categories) + 1

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation stream of ``epoch`` (call before iterating)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, index: int) -> dict:
        image = self.images[index]
        colour, depth = load_raw(self.ds, image, self.input_kind)
        anns = self.anns.get(image["id"], [])
        height, width = image["height"], image["width"]
        masks = np.stack([decode_rle(a["segmentation"]) for a in anns]) if anns else \
            np.zeros((0, height, width), bool)
        labels = np.array([self.category_to_label[a["category_id"]] for a in anns], np.int64)
        if self.augment != "none":
            rng = np.random.default_rng([self.seed, self.epoch, index])
            colour, depth, masks = self._augment(colour, depth, masks, rng)
        array = to_input(colour, depth)
        if self.crop_size is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index, 1])
            array, masks, keep = random_crop(array, masks, self.crop_size, rng,
                                             on_instance=self.crop_on_instance,
                                             min_area=self.crop_min_area,
                                             around=self.crop_around,
                                             min_fraction=self.crop_min_fraction)
            labels, anns = labels[keep], [a for a, k in zip(anns, keep, strict=True) if k]
        holds = touching_occlusions(masks, _above(anns)) if self.occlusions else None
        if self.crop_size is not None and self.role_names is not None and len(masks):
            labels = self._window_labels(holds, anns)
        if self.input_size > 0:
            array = resize_input(array, self.input_size)
            masks = np.stack([cv2.resize(m.astype(np.uint8), (self.input_size,) * 2,
                                         interpolation=cv2.INTER_NEAREST) for m in masks]) \
                if len(masks) else np.zeros((0, self.input_size, self.input_size), np.uint8)
        masks = masks.astype(np.uint8)
        areas = masks.sum(axis=(1, 2)).astype(np.float32)
        keep = areas > 0
        masks, labels, areas = masks[keep], labels[keep], areas[keep]
        target = {
            "boxes": torch.from_numpy(masks_to_boxes_xyxy(masks)),
            "labels": torch.from_numpy(labels),
            "masks": torch.from_numpy(np.ascontiguousarray(masks)),
            "image_id": torch.tensor(image["id"], dtype=torch.int64),
            "area": torch.from_numpy(areas),
            "iscrowd": torch.zeros(len(masks), dtype=torch.int64),
            "orig_size": torch.tensor([image["height"], image["width"]], dtype=torch.int64),
        }
        if holds is not None:
            target["occluded_by"] = torch.from_numpy(holds[keep][:, keep])
        return {"image": to_tensor(array), "target": target}

    def _window_labels(self, holds: np.ndarray, anns: list[dict]) -> np.ndarray:
        """Labels (int64 (N,)) of the instances ``anns`` kept in a crop, their roles re-derived
        by :func:`roles_of` from the occlusions ``holds`` (N, N) that hold in the window."""
        remains = np.array([self.role_names[a["category_id"]] == SEED_CLASS_NAMES[3]
                            for a in anns], bool)
        roles = roles_of(holds, remains)
        by_name = {name: cat for cat, name in self.role_names.items()}
        return np.array([self.category_to_label[by_name[r]] for r in roles], np.int64)

    def _augment(self, colour: np.ndarray | None, depth: np.ndarray | None, masks: np.ndarray,
                 rng: np.random.Generator):
        """Flip or Table 3.1 on the stored arrays; returns (colour, depth, masks) aligned."""
        if self.augment == "flip":
            if rng.random() < 0.5:
                return _flip(colour), _flip(depth), np.ascontiguousarray(masks[:, :, ::-1])
            return colour, depth, masks
        # start-up: defers numpy, scipy, albumentations
        from clutterkit.synth.augment import augment_arrays

        shape = masks.shape[1:]
        image = colour if colour is not None else np.zeros((*shape, 3), np.uint8)
        out = augment_arrays(image, masks, None, {"depth": depth} if depth is not None else {},
                             seed=int(rng.integers(2**31)))
        return (out.image if colour is not None else None, out.channels.get("depth"),
                out.visible.astype(bool))


def _above(anns: list[dict]) -> list[list[int]]:
    """Per annotation of ``anns``, the indices (into ``anns``) of its ``occluded_by`` ids that
    are among them."""
    index = {a["id"]: k for k, a in enumerate(anns)}
    return [[index[j] for j in a.get("occluded_by", ()) if j in index] for a in anns]


def _flip(array: np.ndarray | None) -> np.ndarray | None:
    """Horizontal flip of an (H, W[, C]) array (None stays None)."""
    return None if array is None else np.ascontiguousarray(array[:, ::-1])


def collate(samples: list[dict]) -> tuple[list[torch.Tensor], list[dict]]:
    """Batch samples as torchvision detection models take them: (images list, targets list)."""
    return [s["image"] for s in samples], [s["target"] for s in samples]
