"""The experiment recipe: a typed YAML schema of datasets, arms, grasps, claims and seed tables.

A recipe (``configs/experiments/<name>.yaml`` or a user's file) is read into :class:`Recipe`
by :func:`load_recipe` through :func:`clutterkit.config.build`, so an unknown key, a wrong
type or an out-of-range value is a one-line :class:`~clutterkit.errors.UserError` naming the
key. ``--set`` overrides address list items by their ``name`` (or index):
``--set arms.YRGB.cpu.steps=500``, ``--set datasets.cucumbers.smoke.num=6``.

Scales: every dataset, arm and grasps entry carries one :class:`DatasetScale` /
:class:`ArmScale` / :class:`GraspScale` per scale (``smoke``, ``cpu``, ``paper``); the
scale's overrides come after the spec's own, so a scale only states what differs (image
size, counts, steps, CIP pixel sizes).

Another recipe's parts: ``uses: {recipe: occlusion, datasets: [...], arms: [...]}`` takes
those datasets and arms from that recipe as they stand there (:class:`UsesSpec`), placed
before this recipe's own; they are one set of settings in one file, and a run with
``--reuse Y`` reads their finished stages from an experiment folder Y of that recipe
(:mod:`clutterkit.experiment.reuse`). ``--set`` addresses them as this recipe's own items.

Metric expressions (claims and seed-table columns) are ``name[:arg[:arg]][*factor]``, e.g.
``mask_mean_050``, ``mask_ap:0.75``, ``pq:complex``, ``pq:normal:Target Cutting*100``,
``grasp:0.5:30*100``, ``detection:performance*100``; :data:`METRIC_ARGS` lists the names
and how many arguments each takes (:mod:`clutterkit.experiment.metrics` computes them).
"""

from __future__ import annotations

import copy
import difflib
from dataclasses import dataclass, field
from pathlib import Path

from clutterkit.config import build, load_yaml, parse_set
from clutterkit.errors import UserError
from clutterkit.inputs import INPUT_KINDS

SCALES = ("smoke", "cpu", "paper")
TRIAL_SCENARIOS = ("isolated", "packed", "piled", "cluttered")
"""The scenarios of seed 001 §4.4 (:data:`clutterkit.synth.grasp_world.SCENARIOS`, named
here so loading a recipe needs no physics)."""
"""``--scale``: seconds per stage (tests), ≤ 30 min per experiment on 2 CPU cores, the seed's."""

METRIC_ARGS: dict[str, tuple[int, int]] = {
    "mask_ap": (1, 1),          # mask AP at one IoU threshold (seed 000 Table 1 columns)
    "mask_mean_050": (0, 0),    # mean mask AP over IoU 0.50:0.95 (000 Table 1 "Mean@0.50")
    "mask_mean_080": (0, 0),    # mean mask AP over IoU 0.80:0.95 ("Mean@0.80")
    "mask_iou_mean": (0, 0),    # mean per-GT mask IoU of matched GT (000 Table 2)
    "mask_iou_std": (0, 0),
    "continuity": (0, 0),       # share of predicted masks in one piece (000 Table 2)
    "fps": (0, 0),              # images per second of `clutterkit predict` (timing)
    "grab_position_mean": (0, 0),  # grab-line position error, px (000 Table 3)
    "grab_position_std": (0, 0),
    "grab_angle_mean": (0, 0),     # grab-line angle error, degrees
    "grab_angle_std": (0, 0),
    "grab_below_10px": (0, 0),     # share of position errors < 10 px (000 §3.3.2)
    "pq": (1, 2), "sq": (1, 2), "rq": (1, 2),  # level normal|complex|all [, class name]
    "oos": (2, 2),              # variant bbox|convex|amodal, level normal|complex|all
    "detection": (1, 1),        # performance|correct|wrong|empty|instances (001 Table 4.4)
    "grasp": (2, 2),            # rectangle metric at IoU, angle° (002 Table 3)
    "grasp_ms_per_image": (0, 0),  # CIP runtime (timing)
    "rectangle": (0, 0),        # GR-ConvNet rectangle metric (IoU > 0.25, angle < 30°)
    "success": (1, 1),          # trials: success rate of a scenario (001 Table 4.3)
    "success_low": (1, 1),      # trials: its binomial 95 % interval (Wilson), low end
    "success_high": (1, 1),     # ... and high end
    "trials": (1, 1),           # trials: how many ran in a scenario
    "target_recall": (1, 1),    # trials: share whose target detections all had IoU >= 0.5
}
"""Metric names of an expression and their (min, max) argument counts."""

TIMING_METRICS = ("fps", "grasp_ms_per_image")
"""Metrics measured with a clock: not reproducible bit for bit between two runs."""


def parse_metric(expr: str, where: str) -> tuple[str, list[str], float]:
    """``"pq:normal:Target Cutting*100"`` → ``("pq", ["normal", "Target Cutting"], 100.0)``."""
    text, factor = expr, 1.0
    if "*" in expr:
        text, raw = expr.rsplit("*", 1)
        try:
            factor = float(raw)
        except ValueError:
            raise UserError(f"{where}: metric {expr!r}: factor {raw!r} is not a number") from None
    name, *args = [p.strip() for p in text.split(":")]
    if name not in METRIC_ARGS:
        close = difflib.get_close_matches(name, list(METRIC_ARGS), n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        raise UserError(f"{where}: unknown metric {name!r}{hint} (valid: "
                        f"{', '.join(METRIC_ARGS)})")
    low, high = METRIC_ARGS[name]
    if not low <= len(args) <= high:
        raise UserError(f"{where}: metric {name!r} takes {low}–{high} ':' arguments, got "
                        f"{len(args)} in {expr!r}")
    return name, args, factor


@dataclass
class DatasetScale:
    """A dataset at one scale."""

    num: int = field(default=4, metadata={"min": 1})
    """Images to generate (over all splits)."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` generator overrides for this scale (after the dataset's own)."""


@dataclass
class DatasetSpec:
    """A dataset the experiment makes with ``clutterkit synth <generator>``."""

    name: str = ""
    """Folder name under ``X/data/`` and how arms refer to it."""
    generator: str = field(default="plants",
                           metadata={"choices": ("plants", "cucumbers", "ycb", "sim")})
    """The generator (``clutterkit synth <generator>``)."""
    seed: int = field(default=0, metadata={"min": 0})
    """Master seed of the dataset."""
    config: str | None = None
    """A generator config YAML (path relative to the recipe's folder or the repository)."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` generator overrides at every scale."""
    smoke: DatasetScale = field(default_factory=DatasetScale)
    cpu: DatasetScale = field(default_factory=lambda: DatasetScale(num=200))
    paper: DatasetScale = field(default_factory=lambda: DatasetScale(num=1000))


@dataclass
class ArmScale:
    """An arm's training at one scale."""

    steps: int = field(default=2, metadata={"min": 1})
    """Training steps (``max_steps``)."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` training overrides for this scale (after the arm's own)."""
    preset: str | None = None
    """This scale's training config YAML in place of the arm's ``preset`` (e.g. the plant
    presets that train at native resolution at the cpu scale only); None = the arm's."""
    weights: str | None = None
    """``model.weights`` at this scale: where the whole model starts (Mask R-CNN's
    ``COCO_V1``, torchvision's MS-COCO model, or a checkpoint FILE); None = the preset's.
    Downloaded into torch's cache before any stage runs; the recipe's ``pretrained: false``
    ignores it."""
    backbone_weights: str | None = None
    """``model.backbone_weights`` at this scale: a torchvision enum name of the backbone's
    weights (``IMAGENET1K_V1``) or a FILE; None = the preset's. As ``weights``."""


@dataclass
class ArmSpec:
    """One trained model: ``clutterkit train <model> --data X/data/<data>``, then predicted
    and evaluated on ``test``'s ``split``."""

    name: str = ""
    """Row name (e.g. YRGBD) and folder name under ``X/runs``, ``X/pred``, ``X/eval``."""
    model: str = field(default="maskrcnn",
                       metadata={"choices": ("maskrcnn", "yolact", "adaptis", "grconvnet")})
    data: str = ""
    """Training dataset (a ``datasets`` name)."""
    input: str = field(default="rgb", metadata={"choices": INPUT_KINDS})
    """Input channels (``--input``)."""
    preset: str | None = None
    """Training config YAML, e.g. ``configs/train/yolact_tiny.yaml``."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` training overrides at every scale."""
    weights_from: str | None = None
    """Start from this other arm's last checkpoint (e.g. AdaptIS stage 2 from stage 1)."""
    test: str | None = None
    """Dataset to predict and evaluate on (default: ``data``)."""
    split: str = field(default="test", metadata={"choices": ("train", "val", "test")})
    """Split of ``test`` to predict and evaluate."""
    evaluate: bool = True
    """Predict and evaluate this arm (off for an intermediate stage such as AdaptIS stage 1);
    a GR-ConvNet arm is scored with the rectangle metric instead (``clutterkit predict`` of a
    grasp run)."""
    smoke: ArmScale = field(default_factory=ArmScale)
    cpu: ArmScale = field(default_factory=lambda: ArmScale(steps=300))
    paper: ArmScale = field(default_factory=lambda: ArmScale(steps=20000))


@dataclass
class GraspScale:
    """A grasps entry at one scale."""

    overrides: list[str] = field(default_factory=list)
    """``key=value`` CIP config overrides for this scale (after the entry's own)."""


@dataclass
class GraspSpec:
    """CIP stem grasps (``clutterkit grasp plants``) on GT or an arm's predicted masks."""

    name: str = ""
    """Folder name under ``X/grasps/`` and the target name of claims."""
    data: str = ""
    """Plant dataset (a ``datasets`` name)."""
    split: str = field(default="test", metadata={"choices": ("train", "val", "test")})
    masks: str = "gt"
    """``gt`` (the dataset's masks) or an arm name (that arm's predicted masks)."""
    match_iou: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Mask IoU a predicted mask needs to be matched to a GT cutting."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` CIP config overrides at every scale
    (:class:`clutterkit.grasp.cip_config.CIPConfig`)."""
    smoke: GraspScale = field(default_factory=GraspScale)
    cpu: GraspScale = field(default_factory=GraspScale)
    paper: GraspScale = field(default_factory=GraspScale)


@dataclass
class TrialsScale:
    """A trials entry at one scale."""

    trials: int = field(default=1, metadata={"min": 1})
    """Trials per scenario."""


@dataclass
class TrialsSpec:
    """Seed 001's target-driven grasping trials in simulation (``clutterkit sim grasp``) with
    oracle or learned parts."""

    name: str = ""
    """Folder name under ``X/trials/`` and the target name of claims and seed tables."""
    detector: str = "gt"
    """``gt`` (the oracle) or the name of a Mask R-CNN arm (its run is the detector)."""
    grasper: str = "gt"
    """``gt`` (the best simulated label) or the name of a GR-ConvNet arm."""
    scenarios: list[str] = field(default_factory=lambda: list(TRIAL_SCENARIOS))
    """Scenarios to run (§4.4), each with the scale's trial count."""
    objects: str | None = None
    """Folder of real YCB models (``sim grasp --objects``); None: the built-in stand-ins.
    Relative paths start at the recipe's folder, then the repository."""
    seed: int = field(default=0, metadata={"min": 0})
    threshold: float = field(default=0.8, metadata={"min": 0.0, "max": 1.0})
    """Starting detection confidence of a learned detector (Algorithm 2)."""
    workers: int = field(default=2, metadata={"min": 1})
    """Trial worker processes."""
    smoke: TrialsScale = field(default_factory=TrialsScale)
    cpu: TrialsScale = field(default_factory=lambda: TrialsScale(trials=50))
    paper: TrialsScale = field(default_factory=lambda: TrialsScale(trials=160))


@dataclass
class Operand:
    """One number of a claim: ``metric`` of ``target`` (an arm or a grasps name)."""

    target: str = ""
    metric: str = ""


@dataclass
class ClaimSpec:
    """A claim of the source work and the rule that decides whether ours reproduces it.

    ``kind``: ``difference`` (a − b has the seed's sign), ``ratio`` (a / b is on the seed's
    side of 1), ``close`` (|a − b| ≤ ``tolerance``), ``at_least`` (a ≥ seed_a − ``tolerance``);
    with ``floor``, a (and b) must also reach it.
    """

    id: str = ""
    statement: str = ""
    """The claim in words, e.g. "F-RGBD beats RGB for YOLACT++"."""
    source: str = ""
    """Where the seed states it, e.g. "000 Table 1"."""
    kind: str = field(default="difference",
                      metadata={"choices": ("difference", "ratio", "close", "at_least")})
    a: Operand = field(default_factory=Operand)
    b: Operand | None = None
    seed_a: float = 0.0
    """The seed's value of ``a`` (in the metric expression's units)."""
    seed_b: float | None = None
    """The seed's value of ``b``."""
    tolerance: float = field(default=0.0, metadata={"min": 0.0})
    floor: float | None = None
    """Reproduced only when a (and b) are at least this: two PQs of a model that segments
    nothing are "close" too."""


@dataclass
class SeedRow:
    """One row of a seed table: the seed's values and, when we have it, our target."""

    label: str = ""
    values: list[float | None] = field(default_factory=list)
    """The seed's numbers as printed (None: a cell the seed leaves empty)."""
    target: str | None = None
    """Our arm or grasps name for this row (None: a row we do not reproduce, e.g. COCO)."""
    metrics: list[str] | None = None
    """Metric expressions of this row's cells (default: the table's ``metrics``)."""


@dataclass
class SeedTable:
    """A table of the source work, transcribed, with the metric of each column."""

    id: str = ""
    caption: str = ""
    source: str = ""
    """Table/section of the seed, e.g. "002_5fee67a01e17e683.txt Table 2"."""
    header: list[str] = field(default_factory=list)
    """Column names (after the row label)."""
    metrics: list[str] = field(default_factory=list)
    """Metric expression per column (rows may override)."""
    digits: int = field(default=4, metadata={"min": 0, "max": 8})
    rows: list[SeedRow] = field(default_factory=list)


@dataclass
class UsesSpec:
    """Datasets and arms this recipe takes from another recipe, as they stand there."""

    recipe: str = ""
    """A built-in experiment name or a recipe file (relative to this recipe's folder)."""
    datasets: list[str] = field(default_factory=list)
    """Names of that recipe's datasets to take (every one a taken arm trains or tests on)."""
    arms: list[str] = field(default_factory=list)
    """Names of that recipe's arms to take (with the arms they start from)."""


@dataclass
class Recipe:
    """An experiment: datasets → arms (train, predict, evaluate) → grasps → claims → report."""

    name: str = ""
    title: str = ""
    seed_work: str = ""
    """The source work's file in ``seeds/``."""
    summary: str = ""
    """What the experiment measures, in a few sentences (goes into the report)."""
    device: str = field(default="auto", metadata={"choices": ("auto", "cpu", "cuda")})
    pretrained: bool = True
    """Start arms from the ``weights`` / ``backbone_weights`` their scale names (the seeds'
    starting points, at the paper scale); ``--set pretrained=false``: every arm from random
    weights (a machine without a network)."""
    detection_confidence: float = field(default=0.8, metadata={"min": 0.0, "max": 1.0})
    """Confidence a detection needs in the ``detection`` metric (001 §4.6: 0.8)."""
    scale_notes: dict = field(default_factory=dict)
    """Per scale, a sentence for the report (e.g. paper: the expected GPU time)."""
    objects: str | None = None
    """Folder of real YCB models for every ``sim`` dataset (its ``objects_root``) and trials
    entry that names none (``--set objects=DIR``); None: the built-in stand-ins. Relative
    paths start at the recipe's folder, then the repository."""
    uses: UsesSpec | None = None
    """Datasets and arms taken from another recipe (placed before this recipe's own)."""
    datasets: list[DatasetSpec] = field(default_factory=list)
    arms: list[ArmSpec] = field(default_factory=list)
    grasps: list[GraspSpec] = field(default_factory=list)
    trials: list[TrialsSpec] = field(default_factory=list)
    claims: list[ClaimSpec] = field(default_factory=list)
    seed_tables: list[SeedTable] = field(default_factory=list)

    def check(self) -> None:
        """Names unique and references resolvable; metric expressions parse."""
        for kind, items in (("datasets", self.datasets), ("arms", self.arms),
                            ("grasps", self.grasps), ("trials", self.trials),
                            ("claims", self.claims)):
            names = [getattr(i, "name", None) or getattr(i, "id", "") for i in items]
            if any(not n or "/" in n or n.startswith(".") for n in names):
                raise UserError(f"recipe {self.name!r}: every item of {kind} needs a plain "
                                "name (no '/', not starting with '.')")
            if len(set(names)) != len(names):
                raise UserError(f"recipe {self.name!r}: {kind} names repeat: {names}")
        data = {d.name for d in self.datasets}
        arms = {a.name: a for a in self.arms}
        targets = set(arms) | {g.name for g in self.grasps} | {t.name for t in self.trials}
        if len(targets) != len(arms) + len(self.grasps) + len(self.trials):
            raise UserError(f"recipe {self.name!r}: arms, grasps and trials entries share a "
                            "name")
        self._check_trials(arms)
        for i, arm in enumerate(self.arms):
            for ref in (arm.data, arm.test or arm.data):
                if ref not in data:
                    raise UserError(f"arms.{arm.name}: dataset {ref!r} is not in datasets "
                                    f"({', '.join(sorted(data))})")
            if arm.weights_from is not None and arm.weights_from not in {a.name for a in
                                                                          self.arms[:i]}:
                raise UserError(f"arms.{arm.name}.weights_from: {arm.weights_from!r} is not an "
                                "arm listed before it")
        for g in self.grasps:
            if g.data not in data:
                raise UserError(f"grasps.{g.name}.data: {g.data!r} is not in datasets")
            if g.masks != "gt" and (g.masks not in arms or not arms[g.masks].evaluate):
                raise UserError(f"grasps.{g.name}.masks: {g.masks!r} is neither gt nor an "
                                "evaluated arm")
        for c in self.claims:
            for side, op in (("a", c.a), ("b", c.b)):
                if op is None:
                    continue
                if op.target not in targets:
                    raise UserError(f"claims.{c.id}.{side}.target: {op.target!r} is not an arm, "
                                    "grasps or trials name")
                parse_metric(op.metric, f"claims.{c.id}.{side}")
            if c.kind != "at_least" and (c.b is None or c.seed_b is None):
                raise UserError(f"claims.{c.id}: kind {c.kind} needs b and seed_b")
            if c.kind == "ratio" and not c.seed_b:
                raise UserError(f"claims.{c.id}: a ratio claim needs a non-zero seed_b")
        for t in self.seed_tables:
            for r in t.rows:
                metrics = r.metrics if r.metrics is not None else t.metrics
                if len(r.values) != len(t.header):
                    raise UserError(f"seed_tables.{t.id}: row {r.label!r} has {len(r.values)} "
                                    f"values for {len(t.header)} columns")
                if r.target is not None:
                    if r.target not in targets:
                        raise UserError(f"seed_tables.{t.id}: row {r.label!r} target "
                                        f"{r.target!r} is not an arm, grasps or trials name")
                    if len(metrics) != len(t.header):
                        raise UserError(f"seed_tables.{t.id}: row {r.label!r} needs one metric "
                                        f"per column ({len(t.header)})")
                    for m in metrics:
                        if m != "-":
                            parse_metric(m, f"seed_tables.{t.id}")
        for scale in self.scale_notes:
            if scale not in SCALES:
                raise UserError(f"scale_notes: {scale!r} is not a scale ({', '.join(SCALES)})")

    def _check_trials(self, arms: dict[str, ArmSpec]) -> None:
        """Each trials entry's detector is gt or a Mask R-CNN arm, its grasper gt or a
        GR-ConvNet arm, its scenarios the four of §4.4."""
        for t in self.trials:
            for role, ref, model in (("detector", t.detector, "maskrcnn"),
                                     ("grasper", t.grasper, "grconvnet")):
                if ref != "gt" and (ref not in arms or arms[ref].model != model):
                    raise UserError(f"trials.{t.name}.{role}: {ref!r} is neither gt nor a "
                                    f"{model} arm")
            unknown = [s for s in t.scenarios if s not in TRIAL_SCENARIOS]
            if unknown or not t.scenarios:
                raise UserError(f"trials.{t.name}.scenarios: {unknown or 'none'}; expected some "
                                f"of {', '.join(TRIAL_SCENARIOS)}")


# ----------------------------------------------------------------------------- loading


def builtin_dir() -> Path:
    """``configs/experiments/`` of this checkout (the built-in recipes)."""
    return Path(__file__).resolve().parent.parent / "configs" / "experiments"


def repo_root() -> Path:
    """The folder holding ``configs/`` (where recipes' relative preset paths start)."""
    return builtin_dir().parent.parent


def builtin_names() -> list[str]:
    """Names of the built-in recipes (``configs/experiments/*.yaml``), sorted."""
    folder = builtin_dir()
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def recipe_path(name_or_file: str) -> Path:
    """The YAML file of a built-in recipe name or a user's recipe file."""
    path = Path(name_or_file)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        if not path.is_file():
            raise UserError(f"recipe {name_or_file}: no such file")
        return path
    builtin = builtin_dir() / f"{name_or_file}.yaml"
    if not builtin.is_file():
        raise UserError(f"experiment {name_or_file!r}: not a built-in experiment "
                        f"({', '.join(builtin_names()) or 'none found'}) nor a recipe file")
    return builtin


def _apply_set(tree: dict, assignment: str) -> None:
    """Apply one ``--set a.b=value`` to the raw recipe ``tree``; list items by name or index."""
    keys, value = parse_set(assignment)
    node: object = tree
    for depth, key in enumerate(keys):
        last = depth == len(keys) - 1
        if isinstance(node, list):
            hits = [i for i, item in enumerate(node) if isinstance(item, dict)
                    and key in (item.get("name"), item.get("id"))]
            if not hits and key.isdigit() and int(key) < len(node):
                hits = [int(key)]
            if not hits:
                raise UserError(f"--set {'.'.join(keys)}: no item named {key!r} in "
                                f"{'.'.join(keys[:depth])}")
            if last:
                node[hits[0]] = value
            else:
                node = node[hits[0]]
        elif isinstance(node, dict):
            if last:
                node[key] = value
            else:
                node = node.setdefault(key, {})
        else:
            raise UserError(f"--set {'.'.join(keys)}: {'.'.join(keys[:depth])} is not a mapping "
                            "or a list")


def _read_tree(path: Path) -> dict:
    """The raw YAML mapping of recipe file ``path`` (a fresh copy)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise UserError(f"recipe {path}: cannot read it ({err})") from None
    tree = load_yaml(text, f"recipe {path}") or {}
    if not isinstance(tree, dict):
        raise UserError(f"recipe {path}: expected a mapping at the top level")
    return copy.deepcopy(tree)


def used_recipe_path(value: str, recipe_file: Path) -> Path:
    """The file of ``uses.recipe`` ``value``: a file beside ``recipe_file``, else a built-in
    name or a path from the working folder."""
    beside = recipe_file.parent / value
    if Path(value).suffix in (".yaml", ".yml") and beside.is_file():
        return beside
    return recipe_path(value)


def _items_by_name(tree: dict, kind: str) -> dict[str, dict]:
    return {item["name"]: item for item in tree.get(kind) or []
            if isinstance(item, dict) and isinstance(item.get("name"), str)}


def _expand_uses(tree: dict, path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """``tree`` with the datasets and arms its ``uses`` names copied in from the used recipe
    (itself expanded first), before its own; ``tree`` unchanged when it has no ``uses``.

    A relative ``config``/``preset`` of a taken item that lies beside the used recipe is made
    absolute, so it names the same file from here.
    """
    if tree.get("uses") is None:
        return tree
    where = f"recipe {path}: uses"
    try:
        uses = build(UsesSpec, tree["uses"]) if isinstance(tree["uses"], dict) else None
    except UserError as err:
        raise UserError(f"{where}: {err}") from None
    if uses is None or not uses.recipe:
        raise UserError(f"{where}: expected a mapping with recipe, datasets and arms, e.g. "
                        "{recipe: occlusion, datasets: [plants], arms: [AdaptIS]}")
    used_file = used_recipe_path(uses.recipe, path)
    if used_file.resolve() in seen or used_file.resolve() == path.resolve():
        raise UserError(f"{where}: {uses.recipe!r} uses this recipe in turn (a cycle)")
    used = _expand_uses(_read_tree(used_file), used_file, (*seen, path.resolve()))
    used_name = used.get("name") or used_file.stem
    pools = {"datasets": _items_by_name(used, "datasets"), "arms": _items_by_name(used, "arms")}
    wanted = {"datasets": list(uses.datasets), "arms": list(uses.arms)}
    for kind, names in wanted.items():
        for name in names:
            if name not in pools[kind]:
                raise UserError(f"{where}.{kind}: {name!r} is not one of recipe {used_name!r}'s "
                                f"{kind} ({', '.join(pools[kind]) or 'none'})")
        own = set(_items_by_name(tree, kind))
        if own & set(names):
            raise UserError(f"{where}.{kind}: {sorted(own & set(names))} also declared in this "
                            f"recipe's {kind}; keep one of the two")
    for name in wanted["arms"]:
        arm = pools["arms"][name]
        needs = [("trains on", arm.get("data"), "datasets"),
                 ("tests on", arm.get("test") or arm.get("data"), "datasets"),
                 ("starts from", arm.get("weights_from"), "arms")]
        for verb, ref, kind in needs:
            if ref is not None and ref not in wanted[kind]:
                raise UserError(f"{where}.arms: {name} {verb} {ref!r}, which uses.{kind} does "
                                "not take; add it")
    taken = {kind: [copy.deepcopy(pools[kind][n]) for n in names]
             for kind, names in wanted.items()}
    for kind, key in (("datasets", "config"), ("arms", "preset")):
        for item in taken[kind]:
            holders = [item] + [item[scale] for scale in ("smoke", "cpu", "paper")
                                if kind == "arms" and isinstance(item.get(scale), dict)]
            for holder in holders:
                value = holder.get(key)
                if isinstance(value, str) and not Path(value).is_absolute() \
                        and (used_file.parent / value).is_file():
                    holder[key] = str((used_file.parent / value).resolve())
    return {**tree, "datasets": taken["datasets"] + list(tree.get("datasets") or []),
            "arms": taken["arms"] + list(tree.get("arms") or [])}


def load_recipe(name_or_file: str, sets: list[str] | tuple[str, ...] = ()) -> tuple[Recipe, Path]:
    """The :class:`Recipe` of a built-in name or file, with ``uses`` expanded and ``sets``
    applied (``uses.*`` ones before the expansion, the rest after); and its path."""
    path = recipe_path(name_or_file)
    tree = _read_tree(path)
    early = [a for a in sets if a.split("=", 1)[0].strip().startswith("uses.")]
    for assignment in early:
        _apply_set(tree, assignment)
    tree = _expand_uses(tree, path)
    for assignment in sets:
        if assignment not in early:
            _apply_set(tree, assignment)
    try:
        recipe = build(Recipe, tree)
    except UserError as err:
        raise UserError(f"recipe {path}: {err}") from None
    if not recipe.name:
        recipe.name = path.stem
    return recipe, path


def _look_in(value: str, recipe_file: Path, cwd: bool) -> list[Path]:
    """Where a recipe's path ``value`` may be, in order: itself when absolute, else (from
    the working folder when ``cwd``,) beside the recipe, under the repository."""
    path = Path(value).expanduser()
    if path.is_absolute():
        return [path]
    return [*([Path.cwd() / path] if cwd else []), recipe_file.parent / path, repo_root() / path]


def resolve_file(value: str | None, recipe_file: Path) -> Path | None:
    """A recipe's relative file path: beside the recipe first, else under the repository."""
    if value is None:
        return None
    candidates = _look_in(value, recipe_file, cwd=False)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise UserError(f"recipe {recipe_file}: file {value!r} not found (looked in "
                    f"{', '.join(str(c.parent) for c in candidates)})")


def resolve_dir(value: str, recipe_file: Path) -> Path:
    """A recipe's folder ``value``: absolute, else from the working folder, beside the recipe,
    or under the repository, the first that exists."""
    candidates = _look_in(value, recipe_file, cwd=True)
    for candidate in candidates:
        if candidate.is_dir():
            return candidate.resolve()
    raise UserError(f"recipe {recipe_file}: folder {value!r} not found (looked in "
                    f"{', '.join(str(c) for c in candidates)})")
