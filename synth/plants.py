"""Occluded plant cuttings: cut-and-paste composites with overlap-of-sum (OoS) control.

Seed ``002_5fee67a01e17e683.txt``, sections 3.1–3.2, Eq. 1 and Table 1. The recipe, top to
bottom, as :meth:`PlantGenerator.generate` runs it:

1. **Plan** (dataset level): exactly ``round(complex_fraction · num)`` images are asked to be
   complex-occlusion images, the rest normal (seed 3.2: "the percentage of complex occlusion
   images can be set in advance"; 30 % in the seed's 5000 synthetic images).
2. **Sources**: procedural *Vaccinium*-like cuttings (:mod:`clutterkit.synth.cuttings`) or the
   complete instances of a user's annotated images (COCO or LabelMe,
   :mod:`clutterkit.synth.sources`); Remains (a single leaf, a stem piece, a cutting with
   ≤ 2 leaves) at ``remains_rate``.
3. **Populate**: instances rotated 0–360°, scaled, mirrored, placed in random order on a
   background (:mod:`clutterkit.synth.backgrounds`) — one paste order = one depth order —
   until the image's occlusion level is the planned one and its OoS lies in ``oos.range``
   (bounded attempts; an image that cannot is kept, flagged in its record and reported in
   the card and summary). With ``truncation.rate`` > 0 some run across the image border.
4. **Render**: distractors on the surface, then each instance with its drop shadow and its
   blending (:mod:`clutterkit.synth.blend`); pixels only, the masks stay exact.
5. **Label**: visible masks are the exact partition of the paste order, amodal masks the
   full shapes (their part inside the image); classes by the seed's rules (3.1) or, with
   ``source_labels: keep``, the sources' own labels; per instance ``visible_fraction``,
   ``occluded_by``, ``depth_rank`` and, for Target and Singularized cuttings, a stem grasp
   from the generator's own geometry meeting the three criteria of seed 3.4.

Sizes in this module are pixels at the 640 px reference resolution of the seed (4.2) and are
scaled by ``min(height, width) / 640``. With every realism option at its default (blending
``none``, truncation 0, no distractors) no extra random numbers are drawn, so the default
dataset of a seed is the one earlier versions made.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from clutterkit.config import load_config
from clutterkit.dataset import Instance, Sample
from clutterkit.errors import UserError
from clutterkit.rng import assign_exact
from clutterkit.synth.backgrounds import (
    background_from_file,
    load_backgrounds,
    procedural_background,
)
from clutterkit.synth.blend import (
    HARD,
    BlendConfig,
    DistractorConfig,
    TruncationConfig,
    blend_kernel,
    draw_blends,
    paste,
    procedural_distractors,
    shadow,
    truncated_position,
)
from clutterkit.synth.card import CardConfig
from clutterkit.synth.composition import Composition, Placed, compose, fits, overlaps
from clutterkit.synth.cuttings import (
    Cutout,
    GraspConfig,
    clip_cutout,
    gain_table,
    procedural_cuttings,
    stem_grasps,
    transform_cutout,
)
from clutterkit.synth.sources import read_sources

CATEGORIES = [
    {"id": 1, "name": "Target Cutting", "supercategory": "cutting", "isthing": 1},
    {"id": 2, "name": "Occluded Cutting", "supercategory": "cutting", "isthing": 1},
    {"id": 3, "name": "Singularized Cutting", "supercategory": "cutting", "isthing": 1},
    {"id": 4, "name": "Remains", "supercategory": "cutting", "isthing": 1},
    {"id": 5, "name": "background", "supercategory": "background", "isthing": 0},
]
TARGET, OCCLUDED, SINGULARIZED, REMAINS, BACKGROUND = 1, 2, 3, 4, 5
COMPLETE_CLASSES = ("Singularized Cutting", "Target Cutting")
REFERENCE_PX = 640.0


@dataclass
class OosConfig:
    """Per-image occlusion target (seed 002 Eq. 1)."""

    metric: Literal["bbox", "convex", "amodal"] = "bbox"
    """Which OoS variant the range applies to: visible boxes, visible hulls, amodal masks."""
    range: tuple[float, float] | None = None
    """Accepted ``[lo, hi]`` per image, e.g. ``[0.15, 0.30]``; None = any."""


@dataclass
class PlantsConfig:
    """Parameters of the plant-cutting compositor (seed 002, sections 3.1–3.2)."""

    size: tuple[int, int] = field(default=(640, 640), metadata={"min": 16, "max": 8192})
    """Image ``[height, width]`` in pixels (the seed's AdaptIS input is 640 px, 4.1); at
    most 8192 a side, so a typo cannot ask for tens of GB per image."""
    instances: tuple[int, int] = (3, 8)
    """Instances per image, ``[min, max]``, Remains included."""
    remains_rate: float = field(default=0.15, metadata={"min": 0.0, "max": 1.0})
    """Probability that a placed instance is a Remains piece (seed 3.1 class 4)."""
    complex_fraction: float = field(default=0.30, metadata={"min": 0.0, "max": 1.0})
    """Share of complex-occlusion images, met exactly over the dataset (seed 3.2: 30 %)."""
    oos: OosConfig = field(default_factory=OosConfig)
    scale: tuple[float, float] = field(default=(0.8, 1.2), metadata={"above": 0.0, "max": 10.0})
    """Random scale range of pasted instances, each factor > 0. At most 10: a cutting ten
    times its seed size already spans the image, and larger ones only slow the compositor
    (seconds per image at 20)."""
    back_side_rate: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Probability of showing a cutting's (lighter, mirrored) back side (seed 3.1)."""
    min_visible_fraction: float = field(default=0.2, metadata={"min": 0.0, "max": 1.0})
    """Reject placements that hide more of an instance than this leaves visible."""
    max_attempts: int = field(default=40, metadata={"min": 1})
    """Compositions tried per image before it is kept and flagged as missing its targets."""
    shadow: float = field(default=0.25, metadata={"min": 0.0, "max": 1.0})
    """Darkening of the background under a cutting's soft drop shadow (0 = none)."""
    source: str | list[str] | None = None
    """``coco:FILE`` or ``labelme:DIR`` (or a list of them) of annotated real images whose
    instances are pasted instead of procedural cuttings; None = procedural."""
    source_labels: Literal["roles", "keep"] = "roles"
    """``roles``: source instances are cuttings, classed by the seed's occlusion rules (the
    four classes; Remains stay procedural). ``keep``: the sources' labels become the
    dataset's categories (every instance from the sources, no Remains, no grasps)."""
    source_categories: list[str] | None = None
    """Labels to cut out; None = every label (``__ignore__`` aside), except that with
    ``roles`` a source using the seed's class names gives only its complete classes
    (Singularized and Target Cutting, seed 3.2)."""
    source_scale: float = field(default=1.0, metadata={"above": 0.0})
    """Scale from the user's images to ours (e.g. 640/1536 for the seed's 1536 px crops);
    above 0."""
    backgrounds: str | None = None
    """Folder of empty flat-surface images; None = procedural belt/table surfaces."""
    blend: BlendConfig = field(default_factory=BlendConfig)
    """Per-instance blending weights and blur sizes (default: hard paste only)."""
    truncation: TruncationConfig = field(default_factory=TruncationConfig)
    """Instances across the image border (default: none)."""
    distractors: DistractorConfig = field(default_factory=DistractorConfig)
    """Unannotated objects under the instances (default: none)."""
    grasp: GraspConfig = field(default_factory=GraspConfig)
    splits: tuple[float, float, float] = (8.0, 1.0, 1.0)
    """train:val:test ratios (the cucumber seed's 8:1:1)."""
    card: CardConfig = field(default_factory=CardConfig)
    """Data-card settings (licence)."""

    @property
    def sources(self) -> list[str]:
        """The instance sources as a list (empty for procedural cuttings)."""
        if self.source is None:
            return []
        return [self.source] if isinstance(self.source, str) else list(self.source)

    def check(self) -> None:
        """:class:`UserError` (naming the key) for values the compositor cannot meet."""
        lo, hi = self.instances
        if not 1 <= lo <= hi:
            raise UserError(f"config key 'instances': need 1 <= min <= max, got {list(self.instances)}")
        if not 0.0 <= self.complex_fraction <= 1.0:
            raise UserError("config key 'complex_fraction': need a value in [0, 1]")
        if self.oos.range is not None and not 0.0 <= self.oos.range[0] <= self.oos.range[1] < 1.0:
            raise UserError(f"config key 'oos.range': need 0 <= lo <= hi < 1, got {list(self.oos.range)}")
        if min(self.size) < 32:
            raise UserError(f"config key 'size': images must be at least 32 px, got {list(self.size)}")
        if self.complex_fraction > 0 and hi < 3:
            raise UserError("config key 'instances': complex occlusion needs at least 3 instances "
                            "per image (max >= 3) when complex_fraction > 0")
        if self.source_labels == "keep" and not self.sources:
            raise UserError("config key 'source_labels': keep needs --source (coco:FILE or "
                            "labelme:DIR); without one use roles")


class PlantGenerator:
    """The plant-cutting compositor (runner :class:`~clutterkit.synth.runner.Generator`).

    ``sources``: the user's cutouts (each with ``label`` and ``source``), or None;
    ``source_records``: one provenance record per source (instance sources first, then the
    distractor source); ``distractor_cutouts``: cutouts of the distractor source, or None.
    """

    name = "plants"

    def __init__(self, config: PlantsConfig, sources: list[Cutout] | None = None,
                 background_files: list[Path] | None = None,
                 source_records: list[dict] | None = None,
                 distractor_cutouts: list[Cutout] | None = None):
        self.config = config
        self.sources = sources
        self.background_files = background_files
        self.source_records = source_records or []
        self.distractor_cutouts = distractor_cutouts
        self.keep_labels = config.source_labels == "keep"
        labels = sorted({c.label for c in sources or [] if c.label is not None})
        self.label_ids = {label: k + 1 for k, label in enumerate(labels)}

    def categories(self) -> list[dict]:
        """COCO categories: the seed's four classes and background, or (``keep``) the
        sources' labels sorted by name, ids from 1, then ``background``."""
        if not self.keep_labels:
            return [dict(c) for c in CATEGORIES]
        cats = [{"id": i, "name": label, "supercategory": "source", "isthing": 1}
                for label, i in self.label_ids.items()]
        return cats + [{"id": len(cats) + 1, "name": "background",
                        "supercategory": "background", "isthing": 0}]

    def manifest_fields(self) -> dict:
        """Extra ``dataset.json`` fields: ``sources``, one provenance record per source
        (:class:`~clutterkit.synth.sources.SourceRead`); empty for procedural data."""
        return {"sources": [dict(r) for r in self.source_records]} if self.source_records else {}

    def plan(self, num: int, seed: int) -> list[dict]:
        """Exactly ``round(complex_fraction · num)`` (±0.5) complex images, the rest normal."""
        frac = self.config.complex_fraction
        labels = assign_exact(num, [1.0 - frac, frac], seed, "plants.occlusion")
        return [{"occlusion": "complex" if k else "normal"} for k in labels]

    # -- sources -------------------------------------------------------------------------

    def _draw_cutouts(self, rng: np.random.Generator, scale_px: float, count: int,
                      gain: float) -> list[Cutout]:
        """``count`` new instances: Remains at ``remains_rate``, the rest procedural cuttings
        or, with ``--source``, the user's instances (all of them with ``keep``); each
        rotated, scaled and maybe mirrored."""
        cfg = self.config
        remains = rng.random(count) < cfg.remains_rate
        angle = rng.uniform(0.0, 360.0, count)
        scale = rng.uniform(*cfg.scale, count)
        back = rng.random(count) < cfg.back_side_rate
        if self.keep_labels:
            from_source = np.ones(count, bool)
        else:
            from_source = ~remains if self.sources else np.zeros(count, bool)
        drawn = iter(procedural_cuttings(rng, scale_px, remains[~from_source], back[~from_source],
                                         angle[~from_source], scale[~from_source], gain))
        picks = rng.integers(len(self.sources), size=count) if self.sources else None
        brightness = gain_table(gain)
        cutouts = []
        for i in range(count):
            if not from_source[i]:
                cutouts.append(next(drawn))
                continue
            cut = transform_cutout(self.sources[int(picks[i])], float(angle[i]),
                                   float(scale[i]) * cfg.source_scale, bool(back[i]))
            cut.rgb = cv2.LUT(cut.rgb, brightness)
            cutouts.append(cut)
        return cutouts

    def _background(self, rng: np.random.Generator, height: int, width: int,
                    gain: float) -> np.ndarray:
        if self.background_files:
            path = self.background_files[int(rng.integers(len(self.background_files)))]
            return cv2.LUT(background_from_file(path, rng, height, width), gain_table(gain))
        return procedural_background(rng, height, width, gain)

    def _distractors(self, rng: np.random.Generator, shape: tuple[int, int],
                     gain: float) -> list[Placed]:
        """This image's distractors, placed anywhere (clipped at the border)."""
        cfg = self.config.distractors
        scale_px = min(shape) / REFERENCE_PX
        count = int(rng.integers(cfg.count[0], cfg.count[1] + 1))
        if self.distractor_cutouts:
            picks = rng.integers(len(self.distractor_cutouts), size=count)
            angle = rng.uniform(0.0, 360.0, count)
            scale = rng.uniform(*self.config.scale, count) * self.config.source_scale
            mirror = rng.random(count) < 0.5
            cuts = [transform_cutout(self.distractor_cutouts[int(k)], float(a), float(s), bool(m))
                    for k, a, s, m in zip(picks, angle, scale, mirror, strict=True)]
            brightness = gain_table(gain)
            for cut in cuts:
                cut.rgb = cv2.LUT(cut.rgb, brightness)
        else:
            cuts = procedural_distractors(rng, count, scale_px, cfg.size_px, gain)
        placed = []
        for cut in cuts:
            if not fits(shape, cut) or cut.area == 0:
                continue
            h, w = cut.mask.shape
            y = int(rng.integers(-(h // 2), shape[0] - h + h // 2 + 1))
            x = int(rng.integers(-(w // 2), shape[1] - w + w // 2 + 1))
            clipped, y, x = clip_cutout(cut, y, x, shape)
            if clipped.area:
                placed.append(Placed(clipped, y, x))
        return placed

    # -- populate ------------------------------------------------------------------------

    def _place(self, rng: np.random.Generator, shape: tuple[int, int], cut: Cutout,
               placed: list[Placed], overlap_bias: float) -> Placed:
        h, w = cut.mask.shape
        truncation = self.config.truncation
        if truncation.rate > 0 and rng.random() < truncation.rate:
            y, x = truncated_position(rng, cut, shape, truncation.max_fraction)
            clipped, y, x = clip_cutout(cut, y, x, shape)
            return Placed(clipped, y, x)
        if placed and rng.random() < overlap_bias:
            # Centre the new instance on a random pixel of a random earlier instance.
            other = placed[int(rng.integers(len(placed)))]
            ys, xs = other.cut.pixels
            j = int(rng.integers(ys.size))
            cy, cx = other.y + ys[j], other.x + xs[j]
            y = min(max(int(cy - h // 2 + rng.integers(-h // 4, h // 4 + 1)), 0), shape[0] - h)
            x = min(max(int(cx - w // 2 + rng.integers(-w // 4, w // 4 + 1)), 0), shape[1] - w)
        else:
            y = int(rng.integers(0, shape[0] - h + 1))
            x = int(rng.integers(0, shape[1] - w + 1))
        return Placed(cut, y, x)

    def _score(self, comp: Composition, want: str) -> float:
        """0 when the composition meets its targets, else a distance to them."""
        cfg = self.config
        miss = 0.0 if comp.level == want else 1.0
        if cfg.oos.range is not None:
            lo, hi = cfg.oos.range
            value = comp.oos(cfg.oos.metric)
            miss += max(lo - value, 0.0, value - hi)
        if min(comp.visible_fractions()) < cfg.min_visible_fraction:
            miss += 0.5
        return miss

    def _populate(self, rng: np.random.Generator, shape: tuple[int, int],
                  want: str, gain: float = 1.0) -> tuple[Composition, int]:
        cfg = self.config
        scale_px = min(shape) / REFERENCE_PX
        lo_n, hi_n = cfg.instances
        if want == "complex":
            lo_n = max(lo_n, 3)
        best, best_score, attempts = None, math.inf, 0
        bias = 0.6 if want == "complex" else 0.45
        # Cutouts are drawn once and re-placed on later attempts (placement is what fails).
        pool: list[Cutout] = []

        def cutout(j: int) -> Cutout | None:
            # Grow the pool in batches (one array pass draws them all): at least up to j,
            # and at once to this attempt's instance count.
            for _ in range(100):
                if len(pool) > j:
                    return pool[j]
                needed = max(j + 1, n_target) - len(pool)
                pool.extend(c for c in self._draw_cutouts(rng, scale_px, needed, gain)
                            if fits(shape, c))
            return pool[j] if len(pool) > j else None

        for attempts in range(1, cfg.max_attempts + 1):
            n_target = int(rng.integers(lo_n, hi_n + 1))
            order = rng.permutation(max(len(pool), n_target)).tolist()
            placed: list[Placed] = []
            while len(placed) < hi_n:
                j = order[len(placed)] if len(placed) < len(order) else len(placed)
                cut = cutout(j)
                if cut is None:
                    break
                placed.append(self._place(rng, shape, cut, placed, bias))
                if len(placed) < n_target:
                    continue
                comp = compose(placed, shape)
                score = self._score(comp, want)
                if score < best_score:
                    best, best_score = comp, score
                if score == 0.0:
                    return comp, attempts
                # More instances can only raise OoS and deepen occlusion: add one while
                # the OoS is below its range or the planned level is not reached yet.
                oos_low = (cfg.oos.range is not None
                           and comp.oos(cfg.oos.metric) < cfg.oos.range[0])
                level_low = (comp.level == "none"
                             or (want == "complex" and comp.level != "complex"))
                if not (oos_low or level_low):
                    break
        if best is None:
            raise UserError("plants: no instance fits the image; raise size or lower scale")
        return best, attempts

    # -- render and label ----------------------------------------------------------------

    def generate(self, index: int, rng: np.random.Generator, plan: dict) -> Sample:
        """Make image ``index``: background, composition, render, labels and grasps
        (module doc)."""
        cfg = self.config
        height, width = cfg.size
        shape = (height, width)
        want = plan["occlusion"]
        # Brightness as a camera would vary it, applied to every colour as it is made.
        gain = float(rng.uniform(0.92, 1.08))
        background = self._background(rng, height, width, gain)
        comp, attempts = self._populate(rng, shape, want, gain)
        # Realism draws come after the composition: they never change a label.
        distractors = self._distractors(rng, shape, gain) if cfg.distractors.count[1] > 0 else []
        scale_px = min(shape) / REFERENCE_PX
        n_paste = len(distractors) + len(comp.placed)
        blends = (draw_blends(rng, cfg.blend, n_paste, scale_px) if cfg.blend.active
                  else [HARD] * n_paste)
        image = self._render(background, distractors + comp.placed, blends, scale_px)
        visible, amodal = comp.full_masks(shape)
        n = len(comp.placed)
        occluded_by = [[j for j in range(k + 1, n) if overlaps(comp.placed[k], comp.placed[j])]
                       for k in range(n)]
        occludes = [any(k in occluded_by[i] for i in range(k)) for k in range(n)]
        instances = []
        for k, p in enumerate(comp.placed):
            category = self._category(p.cut, bool(occluded_by[k]), occludes[k])
            fields = {"occluded_by": occluded_by[k], "depth_rank": n - 1 - k}
            if not self.keep_labels:
                fields["leaves"] = p.cut.leaves
            if self.sources:
                fields.update(source=p.cut.source, source_label=p.cut.label)
            if cfg.blend.active:
                fields["blend"] = blends[len(distractors) + k].mode
            if cfg.truncation.rate > 0:
                fields["truncation"] = round(p.cut.outside_fraction, 6)
            if not self.keep_labels and category in (TARGET, SINGULARIZED):
                fields.update(stem_grasps(p, cfg.grasp, scale_px, shape))
            instances.append(Instance(category, visible[k], amodal[k], fields))
        flags = []
        if comp.level != want:
            flags.append(f"occlusion {comp.level} instead of {want}")
        if cfg.oos.range is not None:
            value = comp.oos(cfg.oos.metric)
            lo, hi = cfg.oos.range
            if not lo <= value <= hi:
                flags.append(f"oos.{cfg.oos.metric} {value:.3f} outside [{lo}, {hi}]")
        fields = {"oos": {k: round(v, 6) for k, v in comp.all_oos().items()},
                  "occlusion": comp.level, "occlusion_planned": want,
                  "attempts": attempts, "scenario": "plants"}
        if cfg.distractors.count[1] > 0:
            fields["distractors"] = len(distractors)
        if flags:
            fields["flags"] = flags
        stuff = len(self.label_ids) + 1 if self.keep_labels else BACKGROUND
        return Sample(image=image, instances=instances, fields=fields, stuff_category_id=stuff)

    def _category(self, cut: Cutout, occluded: bool, occludes: bool) -> int:
        """The seed's class rules (3.1), or the source label's id with ``keep``."""
        if self.keep_labels:
            return self.label_ids[cut.label]
        if cut.remains:
            return REMAINS
        if occluded:
            return OCCLUDED
        return TARGET if occludes else SINGULARIZED

    def _render(self, image: np.ndarray, placed: list[Placed], blends: list,
                scale_px: float) -> np.ndarray:
        """Paste ``placed`` bottom to top on ``image`` (the background, RGB uint8 (H, W, 3),
        painted in place), each with a soft drop shadow on what lies below it and its
        blending; returns it."""
        darkness = round(255 * min(max(self.config.shadow, 0.0), 1.0))
        for p, blend in zip(placed, blends, strict=True):
            if darkness:
                shadow(image, p.cut, p.y, p.x, darkness)
            paste(image, p.cut, p.y, p.x, blend, blend_kernel(blend, self.config.blend, scale_px))
        return image


# ----------------------------------------------------------------------------- entry point


def build_generator(config_file: str | Path | None = None, sets: list[str] | tuple = (),
                    source: str | list[str] | None = None,
                    backgrounds: str | Path | None = None, **_: object) -> PlantGenerator:
    """The plant generator from defaults ← ``config_file`` ← ``sets`` ← ``--source`` (one
    spec or a list) / ``--backgrounds``; user sources and backgrounds are read and checked
    here."""
    extra = list(sets)
    if source is not None and source != []:
        value = [str(s) for s in source] if isinstance(source, (list, tuple)) else str(source)
        extra.append(f"source={json.dumps(value)}")
    if backgrounds is not None:
        extra.append(f"backgrounds={json.dumps(str(backgrounds))}")
    config = load_config(PlantsConfig, config_file, extra)
    sources, records = None, []
    if config.sources:
        complete = () if config.source_labels == "keep" else COMPLETE_CLASSES
        sources, records = read_sources(config.sources, config.source_categories,
                                        complete_seed_classes=complete)
        height, width = config.size
        if not any(fits((height, width), s) for s in sources):
            raise UserError(f"source {config.source}: every instance is larger than the "
                            f"{height}x{width} image; raise size or lower source_scale")
    distractor_cutouts = None
    if config.distractors.source is not None:
        distractor_cutouts, more = read_sources([config.distractors.source], None,
                                                use="distractors", first_index=len(records))
        records += more
    files = load_backgrounds(config.backgrounds) if config.backgrounds else None
    return PlantGenerator(config, sources, files, records, distractor_cutouts)
