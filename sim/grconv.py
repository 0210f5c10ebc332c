"""Train GR-ConvNet on simulated grasp labels, score it with the rectangle metric, and use it
as ``sim grasp``'s grasper.

The shared training engine (:mod:`clutterkit.train.engine`) trains detection models on COCO
datasets (targets: boxes, labels, masks); GR-ConvNet's targets are four pixel maps from
``sim labels`` folders, so it has its own small loop here (same loss-dict contract: a dict
of scalar losses, summed).

Inputs (``--input``): ``rgb`` (3 ch, /255 − 0.5), ``depth`` (1 ch, depth minus the image's
median hit depth, ×10, clipped to [−1, 1]) or ``rgbd`` (depth then RGB, as the paper).
Whole 320×240 camera images (multiples of 4; GR-ConvNet is fully convolutional).
Training samples: per labelled object, a ``crop``-px square (96: cheap on a CPU) around
one of its rectangles, shifted at random, mirrored at random (the angle maps mirrored too);
prediction runs on the whole image. Held-out scenes: those with ``image_id % 5 == 4``.

Prediction for object k (the thesis's gating): the quality map, Gaussian-smoothed (σ 2 px),
kept only inside k's visible mask; its highest peaks (at least 6 px apart) give rectangles:
centre at the peak, θ = atan2(sin, cos)/2, w = width × 112 px, h = the jaw size projected
at the peak's depth. The rectangle metric (IoU > 0.25, angle < 30°, and the full grid) is
:func:`clutterkit.evaluate.grasps.rectangle_metric_grid` on the top-1 rectangle.

A run folder (``sim train-grasp --out R``, kind ``sim-grconv``) holds ``model.pt``
(``state_dict``, ``config``, ``input``, ``jaw_size``) and ``metrics.json``.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import cv2
import numpy as np

from clutterkit.sim.rects import MAX_WIDTH_PX, grasp_maps

INPUTS = ("rgb", "depth", "rgbd")
KIND = "sim-grconv"
OWNED = ("model.pt", "metrics.json")


def input_tensor(rgb: np.ndarray, depth: np.ndarray, kind: str) -> np.ndarray:
    """Network input (C, H, W) float32 of an image (module doc, ``--input``)."""
    hits = depth[depth > 0]
    ref = float(np.median(hits)) if len(hits) else 0.0
    d = np.where(depth > 0, depth - ref, 0.0) * 10.0
    d = np.clip(d, -1.0, 1.0)[None].astype(np.float32)
    c = (rgb.astype(np.float32) / 255.0 - 0.5).transpose(2, 0, 1)
    return {"rgb": c, "depth": d, "rgbd": np.concatenate([d, c])}[kind]


def load_samples(roots: list[Path], kind: str) -> list[dict]:
    """Per scene: input (C, H, W), ids (H, W), depth, K, cam_to_world, its labelled
    entries, and whether it is held out."""
    from clutterkit.sim.dataset import read_labels

    samples = []
    for root in roots:
        scenes, entries = read_labels(root)
        by_image: dict[int, list[dict]] = {}
        for e in entries:
            by_image.setdefault(int(e["image_id"]), []).append(e)
        for path in scenes:
            i = int(path.stem)
            with np.load(path) as z:
                arrays = {k: z[k] for k in z.files}
            samples.append({"x": input_tensor(arrays["rgb"], arrays["depth"], kind),
                            "ids": arrays["ids"], "depth": arrays["depth"], "K": arrays["K"],
                            "cam_to_world": arrays["cam_to_world"],
                            "entries": by_image.get(i, []), "test": i % 5 == 4,
                            "key": f"{root.name}/{i}"})
    return samples


MAPS = ("quality", "cos", "sin", "width")


def _targets(sample: dict) -> np.ndarray:
    """The (4, H, W) target maps of a scene (:data:`MAPS` order)."""
    rects = [r for e in sample["entries"] for r in e["rects"]]
    maps = grasp_maps(rects, sample["ids"].shape)
    return np.stack([maps[k] for k in MAPS])


def _crop(sample: dict, rect: list[float], size: int, flip: bool,
          rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A ``size``-px square (the whole image when smaller) of input and targets around
    ``rect``'s centre, shifted by up to a quarter of ``size``; mirrored when ``flip`` (the
    angle maps follow: θ → 180° − θ flips the sign of sin 2θ)."""
    x, y = sample["x"], sample["y"]
    h, w = x.shape[1:]
    if size and size < min(h, w):
        jitter = rng.integers(-size // 4, size // 4 + 1, 2)
        u0 = int(np.clip(round(rect[0]) - size // 2 + jitter[0], 0, w - size))
        v0 = int(np.clip(round(rect[1]) - size // 2 + jitter[1], 0, h - size))
        x, y = x[:, v0:v0 + size, u0:u0 + size], y[:, v0:v0 + size, u0:u0 + size]
    if flip:
        x, y = x[:, :, ::-1], y[:, :, ::-1] * np.array([1, 1, -1, 1], np.float32)[:, None, None]
    return np.ascontiguousarray(x), np.ascontiguousarray(y)


def predict_rects(outputs: dict[str, np.ndarray], mask: np.ndarray, depth: np.ndarray,
                  fx: float, jaw_size: float, count: int = 1) -> list[tuple[list[float], float]]:
    """Up to ``count`` (rect, quality) of one object from the four (H, W) output maps,
    inside ``mask`` (H, W bool), best first (module doc)."""
    q = cv2.GaussianBlur(outputs["quality"].astype(np.float32), (0, 0), 2.0)
    q = np.where(mask, q, -np.inf)
    out = []
    for _ in range(count):
        v, u = np.unravel_index(int(np.argmax(q)), q.shape)
        if not np.isfinite(q[v, u]):
            break
        theta = math.degrees(0.5 * math.atan2(outputs["sin"][v, u], outputs["cos"][v, u])) % 180
        width = float(np.clip(outputs["width"][v, u], 0.0, 1.0)) * MAX_WIDTH_PX
        d = float(depth[v, u]) or float(np.median(depth[depth > 0]))
        out.append(([float(u), float(v), width, jaw_size * fx / d, theta], float(q[v, u])))
        yy, xx = np.ogrid[: q.shape[0], : q.shape[1]]
        q[(yy - v) ** 2 + (xx - u) ** 2 < 36] = -np.inf
    return out


def _run_model(model, x: np.ndarray) -> dict[str, np.ndarray]:
    import torch

    with torch.no_grad():
        out = model(torch.from_numpy(x)[None])
    return {k: v[0, 0].numpy() for k, v in out.items()}


def evaluate(model, samples: list[dict], jaw_size: float) -> dict:
    """Rectangle metric grid of ``model``'s top-1 rectangle per labelled object of the
    held-out ``samples``."""
    from clutterkit.evaluate.grasps import rectangle_metric_grid

    model.eval()
    predictions, truth = [], {}
    for s in samples:
        out = _run_model(model, s["x"])
        for e in s["entries"]:
            if not e["rects"]:
                continue
            k = e["annotation_id"] % 1000
            found = predict_rects(out, s["ids"] == k, s["depth"], float(s["K"][0, 0]), jaw_size)
            truth[e["annotation_id"]] = e["rects"]
            for rect, score in found:
                predictions.append({"annotation_id": e["annotation_id"], "rect": rect,
                                    "score": score})
    return rectangle_metric_grid(predictions, truth)


def train(roots: list[Path], out: Path, kind: str = "rgbd", channels: int = 16,
          epochs: int = 30, minutes: float = 8.0, lr: float = 1e-3, batch: int = 16,
          seed: int = 0, jaw_size: float = 0.02, crop: int = 96, threads: int = 1,
          log=print) -> dict:
    """Train on the ``sim labels`` folders ``roots`` for ``epochs`` or ``minutes`` (what
    ends first), write ``out/model.pt`` and ``out/metrics.json`` (claimed already) and
    return the metrics. ``threads``: torch CPU threads (1 by default: on a busy shared CPU
    more threads made a step 10–50× slower, measured)."""
    import torch

    torch.set_num_threads(threads)
    from clutterkit.outdir import atomic_write, atomic_write_json
    from clutterkit.train.models.grconvnet import Config, build, grasp_loss

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    samples = load_samples(roots, kind)
    train_set = [s for s in samples if not s["test"] and any(e["rects"] for e in s["entries"])]
    test_set = [s for s in samples if s["test"]]
    if not train_set or not test_set:
        from clutterkit.errors import UserError

        raise UserError(f"--data: {len(train_set)} training and {len(test_set)} held-out scenes "
                        "with grasp labels; label at least 5 scenes (every 5th is held out)")
    for s in train_set:
        s["y"] = _targets(s)
    objects = [(s, e) for s in train_set for e in s["entries"] if e["rects"]]
    config = Config(channels=channels)
    model = build(samples[0]["x"].shape[0], config)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    start, history = time.perf_counter(), []
    for epoch in range(epochs):
        model.train()
        order = rng.permutation(len(objects))
        total = 0.0
        for b in range(0, len(order), batch):
            pairs = [objects[int(i)] for i in order[b:b + batch]]
            crops = [_crop(smp, e["rects"][int(rng.integers(len(e["rects"])))], crop,
                           bool(rng.random() < 0.5), rng) for smp, e in pairs]
            x = torch.from_numpy(np.stack([c[0] for c in crops]))
            y = torch.from_numpy(np.stack([c[1] for c in crops]))
            losses = grasp_loss(model(x), {k: y[:, j:j + 1] for j, k in enumerate(MAPS)})
            loss = sum(losses.values())
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(pairs)
        history.append(round(total / len(objects), 5))
        log(f"epoch {epoch + 1}: loss {history[-1]:.4f} ({time.perf_counter() - start:.0f} s)")
        if time.perf_counter() - start > minutes * 60:
            break
    grid = evaluate(model, test_set, jaw_size)
    i, j = grid["iou_thresholds"].index(0.25), grid["angle_thresholds_deg"].index(30.0)
    metrics = {"input": kind, "channels": channels, "epochs": len(history),
               "train_seconds": round(time.perf_counter() - start, 1),
               "train_scenes": len(train_set), "train_objects": len(objects),
               "test_scenes": len(test_set), "crop": crop,
               "loss": history, "rectangle_accuracy": grid["accuracy"][i][j],
               "grid": {k: v for k, v in grid.items() if k != "instances"},
               "data": [str(r) for r in roots]}
    atomic_write(out / "model.pt", lambda p: torch.save(
        {"state_dict": model.state_dict(), "config": {"channels": channels, "dropout":
                                                      config.dropout},
         "input": kind, "jaw_size": jaw_size}, p))
    atomic_write_json(out / "metrics.json", metrics)
    return metrics


class GRConvGrasper:
    """``sim grasp --grasper RUN``: a trained GR-ConvNet proposing grasps in a mask."""

    def __init__(self, run: Path):
        import torch

        from clutterkit.train.models.grconvnet import build

        torch.set_num_threads(1)  # one image at a time on a shared CPU (see train)
        saved = torch.load(Path(run) / "model.pt", map_location="cpu", weights_only=True)
        self.kind, self.jaw_size = saved["input"], float(saved["jaw_size"])
        channels = {"rgb": 3, "depth": 1, "rgbd": 4}[self.kind]
        self.model = build(channels, saved["config"])
        self.model.load_state_dict(saved["state_dict"])
        self.model.eval()

    def rects(self, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, fx: float,
              count: int = 5) -> list[tuple[list[float], float]]:
        """Up to ``count`` (rect, quality) inside ``mask`` on this camera image."""
        out = _run_model(self.model, input_tensor(rgb, depth, self.kind))
        return predict_rects(out, mask, depth, fx, self.jaw_size, count)


def read_run(run: Path) -> dict:
    """The ``metrics.json`` of a GR-ConvNet run folder."""
    return json.loads((Path(run) / "metrics.json").read_text())
