"""A panel of predictions you can look at: predicted masks and scores beside the ground truth.

One row per chosen test image: on the left the image with its GT masks, on the right the
same image with the predicted masks scoring at least the threshold, each labelled with its
score. A prediction that is some GT's best match with IoU > ``match_iou`` takes that GT's
colour; the others are drawn in red (false positives, duplicates). Images are chosen by
their mean per-GT mask IoU (an unmatched GT counts 0): :func:`pick_images` spreads the
picks evenly over that ranking, so three picks are the best, the median and the worst
image. ``clutterkit evaluate show`` writes the panel alone; the evaluation report embeds
it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from clutterkit.dataset import Dataset
from clutterkit.evaluate.figures import new_figure, png_bytes
from clutterkit.masks import decode_rle

UNMATCHED_RGB = (230, 30, 30)
"""Colour of predictions that match no GT."""
_PALETTE = np.array([(31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189),
                     (140, 86, 75), (227, 119, 194), (188, 189, 34),
                     (23, 190, 207), (174, 199, 232), (255, 187, 120), (152, 223, 138)],
                    np.uint8)
"""Instance colours (RGB; matplotlib's tab20 without its reds)."""


@dataclass(frozen=True)
class PanelPick:
    """One image of the panel: its id, why it was picked (``best``, ``median``, ``worst`` or
    ``rank k/n``) and its mean per-GT mask IoU."""

    image_id: int
    label: str
    mean_iou: float


def image_mean_iou(per_gt: list[dict]) -> dict[int, float]:
    """Mean best-match mask IoU per image id of per-GT match records (``image_id``, ``iou``;
    :func:`clutterkit.evaluate.quality.match_predictions`). Images without GT are absent."""
    sums: dict[int, list[float]] = {}
    for record in per_gt:
        sums.setdefault(int(record["image_id"]), []).append(float(record["iou"]))
    return {image_id: float(np.mean(values)) for image_id, values in sums.items()}


def pick_images(mean_iou: dict[int, float], num: int = 3) -> list[PanelPick]:
    """``num`` images spread evenly over the ranking by mean IoU, best first.

    Ties rank by image id. With ``num`` = 3 (and at least 3 images) the picks are the best,
    the median and the worst image; fewer images than ``num`` gives every image once.
    """
    ranked = sorted(mean_iou.items(), key=lambda item: (-item[1], item[0]))
    if not ranked or num < 1:
        return []
    positions = sorted({int(round(p)) for p in np.linspace(0, len(ranked) - 1, min(num, len(ranked)))})
    picks = []
    for k, pos in enumerate(positions):
        if len(positions) == 3:
            label = ("best", "median", "worst")[k]
        elif pos == 0:
            label = "best"
        elif pos == len(ranked) - 1:
            label = "worst"
        else:
            label = f"rank {pos + 1}/{len(ranked)}"
        picks.append(PanelPick(ranked[pos][0], label, ranked[pos][1]))
    return picks


def overlay(rgb: np.ndarray, masks: list[np.ndarray], colours: list[tuple[int, int, int]],
            alpha: float = 0.55) -> np.ndarray:
    """The RGB uint8 (H, W, 3) image, greyed so the colours stand out, with each bool (H, W)
    mask blended in its RGB colour (weight ``alpha``) and outlined with a 1-px contour; a
    new array."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    out = np.repeat((64 + 0.5 * grey)[..., None], 3, axis=2)
    outlines = []
    for mask, colour in zip(masks, colours, strict=True):
        out[mask] = (1 - alpha) * out[mask] + alpha * np.asarray(colour, np.float32)
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_NONE)
        outlines.append((contours, colour))
    image = np.clip(out, 0, 255).astype(np.uint8)
    for contours, colour in outlines:
        cv2.drawContours(image, contours, -1, tuple(int(c) for c in colour), 1)
    return image


def draw_panel(dataset: Dataset, gt: dict, results: list[dict], per_gt: list[dict],
               picks: list[PanelPick], *, score_threshold: float, dpi: int = 100) -> bytes:
    """PNG bytes of the panel (module docstring) for ``picks`` of the split ``gt``.

    ``results``: checked COCO results with ``segmentation``; ``per_gt``: the per-GT match
    records (``ann_id``, ``image_id``, ``iou``, ``pred_index``, ``matched``) that colour
    matched predictions like their GT. Images are read from ``dataset``'s ``images/``.
    """
    images = {img["id"]: img for img in gt["images"]}
    anns_by_image: dict[int, list[dict]] = {}
    for ann in gt["annotations"]:
        anns_by_image.setdefault(ann["image_id"], []).append(ann)
    preds_by_image: dict[int, list[int]] = {}
    for k, det in enumerate(results):
        if det["score"] >= score_threshold and "segmentation" in det:
            preds_by_image.setdefault(det["image_id"], []).append(k)
    matched_to = {r["pred_index"]: r["ann_id"] for r in per_gt
                  if r.get("matched") and r["pred_index"] is not None}
    first = images[picks[0].image_id] if picks else {"width": 4, "height": 3}
    row_height = 4.2 * first["height"] / max(first["width"], 1)
    fig = new_figure(8.4, max(1.0, row_height + 0.5) * max(len(picks), 1))
    for row, pick in enumerate(picks):
        image = images[pick.image_id]
        rgb = dataset.read_image(image)
        anns = sorted(anns_by_image.get(pick.image_id, []), key=lambda a: a["id"])
        colour_of = {a["id"]: tuple(int(c) for c in _PALETTE[i % len(_PALETTE)])
                     for i, a in enumerate(anns)}
        gt_ax = fig.add_subplot(len(picks), 2, 2 * row + 1)
        gt_ax.imshow(overlay(rgb, [decode_rle(a["segmentation"]) for a in anns],
                             [colour_of[a["id"]] for a in anns]))
        gt_ax.set_title(f"image {pick.image_id} ({pick.label}, mean IoU {pick.mean_iou:.2f}): "
                        f"ground truth, {len(anns)}", fontsize=8)
        pred_ax = fig.add_subplot(len(picks), 2, 2 * row + 2)
        chosen = sorted(preds_by_image.get(pick.image_id, []),
                        key=lambda k: -results[k]["score"])
        colours = [colour_of.get(matched_to.get(k), UNMATCHED_RGB) for k in chosen]
        pred_ax.imshow(overlay(rgb, [decode_rle(results[k]["segmentation"]) for k in chosen],
                               colours))
        for k, colour in zip(chosen, colours, strict=True):
            x, y = results[k]["bbox"][:2]
            pred_ax.text(x, y, f"{results[k]['score']:.2f}", fontsize=6, color="black",
                         va="bottom", bbox={"facecolor": np.asarray(colour) / 255.0,
                                            "alpha": 0.8, "pad": 0.5, "linewidth": 0})
        pred_ax.set_title(f"predictions with score ≥ {score_threshold:g}, {len(chosen)} "
                          "(red: unmatched)", fontsize=8)
        for ax in (gt_ax, pred_ax):
            ax.set_axis_off()
    return png_bytes(fig, dpi)
