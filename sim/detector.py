"""``sim grasp --detector RUN``: a clutterkit training run as the trial's target detector.

The run folder is one ``clutterkit train maskrcnn`` (or any model of the shared training
contract) made; its checkpoint (``best.pt`` when present, else ``last.pt``) is read with
:func:`clutterkit.train.predict.resolve_checkpoint`, :func:`clutterkit.train.checkpoint.load_checkpoint`
and :func:`clutterkit.train.predict.model_from_checkpoint`, the functions ``predict`` uses, and
each camera frame goes through the same input chain as training
(:func:`clutterkit.train.data.to_input`, :func:`~clutterkit.train.data.resize_input`,
:func:`~clutterkit.train.data.to_tensor`) and the same output post-processing as ``predict``
(boxes and masks back to the camera image, masks thresholded at 0.5).

The input the model sees is the one its checkpoint's input spec (``meta["input_spec"]``)
names: ``rgb`` (the camera colour image), ``depth`` (the camera depth, metres → uint16 mm,
then per-image normalised as in training), ``rgbd`` (both) or ``fused`` (the F-RGBD image of
the colour and depth frames, :func:`clutterkit.synth.fusion.fuse_rgbd` with the default
:class:`~clutterkit.synth.fusion.FusionConfig`).

Full sizes (the learned push, :meth:`RunDetector.visible_share`): per sim object, the median
full silhouette in pixels, ``area / visible_fraction``, of its nearly whole (visible fraction
≥ :data:`WHOLE`) annotations in the training split of the dataset the run trained on
(``meta["data"]``); a predicted mask's area over it estimates how much of the object is in
view, the learned stand-in for the oracle's visible fraction. An object without such
annotations, or a run whose dataset is gone, has no full size (no push).

Category names: a run category maps to the sim object whose Table 4.1 name (``Banana``) or
YCB id (``011_banana``) it equals, case-insensitively; :func:`check_categories` refuses a
run with a category that maps to no sim object, or that lacks a target the trials need.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clutterkit.errors import UserError
from clutterkit.inputs import INPUT_KINDS

_LOADED: dict = {}  # this process's detector, by run folder
WHOLE = 0.9
"""Annotations at least this visible give an object's full size (module doc)."""


def full_sizes(data: str | Path, names: dict[int, str]) -> dict[str, float]:
    """Sim object name → median full silhouette (pixels) in the train split of dataset
    ``data`` (module doc); ``names``: category id → object name. Empty when the dataset or
    its train split is gone."""
    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.dataset import Dataset, DatasetError

    try:
        instances = Dataset(Path(data)).load("train")
    except (OSError, DatasetError):
        return {}
    sizes: dict[str, list[float]] = {}
    for ann in instances.get("annotations", []):
        share = float(ann.get("visible_fraction") or 0.0)
        name = names.get(int(ann["category_id"]))
        if name is not None and share >= WHOLE:
            sizes.setdefault(name, []).append(float(ann["area"]) / share)
    return {name: float(np.median(v)) for name, v in sizes.items()}


@dataclass
class Detection:
    """One detection in camera pixels: ``name`` (the sim object it says), ``score`` in
    [0, 1], ``mask`` (H, W) bool at the camera's size, ``box`` (4,) float xyxy pixels."""

    name: str
    score: float
    mask: np.ndarray
    box: np.ndarray


def category_names(categories: Sequence[dict]) -> dict[int, str | None]:
    """Run category id → sim object name (module doc), None where no object matches."""
    # start-up: defers numpy, pybullet, trimesh, scipy
    from clutterkit.synth.ycb_objects import OBJECTS

    by_key = {}
    for o in OBJECTS:
        by_key[o.name.lower()] = o.name
        by_key[o.ycb_folder.lower()] = o.name
    return {int(c["id"]): by_key.get(str(c["name"]).lower()) for c in categories}


def read_run(run: str | Path) -> tuple[Path, dict]:
    """The checkpoint path and the verified checkpoint dict of run folder ``run``
    (UserError naming the problem when it is not a readable run)."""
    from clutterkit.train.checkpoint import load_checkpoint  # start-up: defers torch

    # start-up: defers numpy, torch, cv2, pycocotools
    from clutterkit.train.predict import resolve_checkpoint

    run = Path(run)
    if not run.is_dir():
        raise UserError(f"--detector {run}: neither gt nor a run folder (from clutterkit "
                        "train maskrcnn)")
    if not any((run / "checkpoints" / f"{n}.pt").is_file() for n in ("best", "last")):
        raise UserError(f"--detector {run}: no checkpoints/best.pt or checkpoints/last.pt "
                        "(has its training written a checkpoint yet?)")
    path = resolve_checkpoint(run, "auto")
    return path, load_checkpoint(path)


def check_categories(run: str | Path, ckpt: dict, targets: Sequence[str]) -> dict[int, str]:
    """Category id → sim object name of checkpoint ``ckpt`` of ``run``; UserError (one line)
    when a category is no sim object, a name in ``targets`` has no category, or the model's
    input is not one the simulated camera supplies."""
    meta = ckpt.get("meta") or {}
    cats = meta.get("categories") or []
    if not cats:
        raise UserError(f"--detector {run}: its checkpoint records no categories")
    names = category_names(cats)
    foreign = [c["name"] for c in cats if names[int(c["id"])] is None]
    if foreign:
        raise UserError(f"--detector {run}: trained on categories the simulation does not have "
                        f"({', '.join(map(str, foreign[:5]))}{' …' if len(foreign) > 5 else ''});"
                        " use a run trained on the YCB objects (clutterkit synth ycb)")
    missing = sorted(set(targets) - set(names.values()))
    if missing:
        raise UserError(f"--detector {run}: no category for the target(s) {', '.join(missing)};"
                        " use a run trained on every YCB object the scenarios target")
    # start-up: defers numpy, torch, cv2, pycocotools
    from clutterkit.train.data import checkpoint_input_spec

    kind = checkpoint_input_spec(meta).kind
    if kind not in INPUT_KINDS:
        raise UserError(f"--detector {run}: input {kind!r} is not one the simulated camera "
                        f"supplies ({', '.join(INPUT_KINDS)})")
    return {k: v for k, v in names.items() if v is not None}


class RunDetector:
    """The model of a training run folder (module doc), on the CPU, batch 1."""

    def __init__(self, run: str | Path):
        # start-up: defers numpy, torch, cv2, pycocotools
        from clutterkit.train.data import checkpoint_input_spec

        # start-up: defers numpy, torch, cv2, pycocotools
        from clutterkit.train.predict import model_from_checkpoint

        self.run = Path(run)
        self.checkpoint, ckpt = read_run(self.run)
        meta = ckpt["meta"]
        self.names = check_categories(self.run, ckpt, ())
        self.kind = checkpoint_input_spec(meta).kind
        self.input_size = int(meta.get("input_size") or 0)
        self.label_to_category = {int(k): int(v) for k, v in
                                  (meta.get("label_to_category") or {}).items()}
        if not self.label_to_category:  # contiguous labels of the categories in id order
            ids = sorted(int(c["id"]) for c in meta["categories"])
            self.label_to_category = {k + 1: c for k, c in enumerate(ids)}
        self.model = model_from_checkpoint(ckpt).eval()
        self.data = meta.get("data")
        self._full_sizes: dict[str, float] | None = None

    def visible_share(self, name: str, mask: np.ndarray) -> float | None:
        """``mask`` (H, W bool, a detection of object ``name``)'s pixels over that object's
        full size (module doc): about the visible fraction; None when the size is unknown."""
        if self._full_sizes is None:
            self._full_sizes = full_sizes(self.data, self.names) if self.data else {}
        full = self._full_sizes.get(name)
        return None if not full else float(np.count_nonzero(mask)) / full

    def model_input(self, color: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """The model's input float32 (S, S, C) in [0, 1] of a camera frame: ``color`` (H, W, 3)
        uint8 RGB and ``depth`` (H, W) float32 metres (0 = no reading)."""
        # start-up: defers numpy, torch, cv2, pycocotools
        from clutterkit.train.data import frame_input, resize_input

        return resize_input(frame_input(self.kind, color, depth), self.input_size)

    def __call__(self, color: np.ndarray, depth: np.ndarray) -> list[Detection]:
        """Detections in the camera frame (``color`` (H, W, 3) uint8, ``depth`` (H, W) metres),
        highest score first, every score the model keeps (its own ``box_score_thresh``)."""
        import torch  # start-up: defers torch

        # start-up: defers numpy, torch, cv2, pycocotools
        from clutterkit.train.data import to_tensor

        # start-up: defers numpy, torch, cv2, pycocotools
        from clutterkit.train.predict import to_numpy_detections

        array = self.model_input(color, depth)
        with torch.no_grad():
            output = self.model([to_tensor(array)])[0]
        dets = to_numpy_detections(output, color.shape[:2], array.shape[:2],
                                   self.label_to_category)
        return [Detection(self.names[int(c)], float(s), m, b) for b, s, c, m in
                zip(dets["boxes"], dets["scores"], dets["category_ids"], dets["masks"],
                    strict=True)]


def load_detector(run: str | Path) -> RunDetector:
    """This process's :class:`RunDetector` of ``run`` (loaded once). Load it before the first
    render: importing torch after the EGL context exists crashes the process."""
    key = str(Path(run).resolve())
    if _LOADED.get("run") != key:
        _LOADED.update(run=key, model=RunDetector(key))
    return _LOADED["model"]


__all__ = ["Detection", "RunDetector", "category_names", "check_categories",
           "load_detector", "read_run"]
