"""``--reuse Y``: read the stages of the datasets and arms a recipe ``uses`` from another
experiment folder Y, in place, when Y finished them with the very same specification.

A stage's specification (:func:`stage_spec`) is everything its output depends on, fully
resolved and with its inputs' specifications nested in it:

- ``data/<d>``: generator, seed, num, scale, overrides, the resolved generator config (so
  the config file's contents, not its name);
- ``runs/<arm>``: model, input, steps, device, scale, overrides, the resolved TrainConfig
  (the preset's contents; ``model.weights`` left out, it names a folder), the dataset it
  trains on and the arm it starts from;
- ``pred/<arm>``: the run, the dataset and split it predicts, device;
- ``eval/<arm>``: the predictions, the detection score's confidence;
- ``grasps/<g>``: the dataset and split, the masks (``gt`` or the predictions), the match
  IoU, the resolved CIPConfig.

Ours is computed from this run's recipe and the files and code as they are now; Y's from
what Y recorded: ``Y/experiment.json`` (recipe, scale) and the resolved configs its stages
wrote (``data/<d>/dataset.json``, ``runs/<arm>/config.yaml``, ``grasps/<g>/config.yaml``).
A config key Y's record lacks (a field added to the config since Y ran) counts as that
field's default, as the project adds a knob with the old behaviour as its default; a key
only Y has (a field removed since) is a difference.
Y is only read: no claim, no lock, no marker, nothing written. A stage Y has not finished,
or whose specification differs, is refused in one line naming the stage and the first
differing key (:func:`plan_reuse`), before the run's own folder is touched.

X keeps reading those stages from Y: ``X/experiment.json`` records Y (``reused``), and a
later ``--resume`` of X (with or without ``--reuse``) checks Y again. Once Y is deleted or
changed, that next run of X stops in one line naming Y; X's finished ``results.json`` and
report stay as they were, but X cannot be continued or reported again without Y (copy the
stages into X by running it afresh without ``--reuse``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import yaml

from clutterkit.config import build, to_dict
from clutterkit.dataset import read_json, read_manifest
from clutterkit.errors import UserError
from clutterkit.experiment.recipe import Recipe, load_recipe, used_recipe_path
from clutterkit.experiment.stages import (
    Context,
    cip_config,
    done_file,
    make_generator,
    plan_stages,
    train_config,
)
from clutterkit.grasp.cip_config import CIPConfig
from clutterkit.synth.cli import GENERATORS


def used_stage_ids(recipe: Recipe) -> list[str]:
    """Ids of the stages of the datasets and arms ``recipe`` takes from another recipe
    (``uses``), in run order; empty without ``uses``."""
    if recipe.uses is None:
        return []
    taken = {("data", d) for d in recipe.uses.datasets}
    taken |= {(kind, a) for a in recipe.uses.arms for kind in ("runs", "pred", "eval")}
    return [s.id for s in plan_stages(recipe) if tuple(s.id.split("/", 1)) in taken]


def _plain(value):
    """``value`` as JSON reads it back (tuples → lists), so two specs compare as data."""
    return json.loads(json.dumps(value))


def _read_yaml(path: Path) -> dict:
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise UserError(f"--reuse: {path}: cannot read it ({err})") from None


def _with_defaults(recorded: dict, defaults: dict) -> dict:
    """``recorded`` with every key it lacks (at any depth) taken from ``defaults``."""
    out = dict(recorded)
    for key, value in defaults.items():
        if key not in out:
            out[key] = value
        elif isinstance(out[key], dict) and isinstance(value, dict):
            out[key] = _with_defaults(out[key], value)
    return out


def stage_spec(ctx: Context, stage_id: str, *, recorded: bool = False,
               memo: dict | None = None) -> dict:
    """The specification of stage ``stage_id`` of ``ctx`` (module docstring), a JSON-able
    dict. ``recorded``: take the resolved configs from what the stages wrote in ``ctx.out``
    (a finished folder) instead of resolving them from the recipe's files now."""
    memo = {} if memo is None else memo
    if stage_id in memo:
        return memo[stage_id]
    kind, name = stage_id.split("/", 1)
    recipe = ctx.recipe

    def spec_of(other: str) -> dict:
        return stage_spec(ctx, other, recorded=recorded, memo=memo)

    if kind == "data":
        d = next(x for x in recipe.datasets if x.name == name)
        size = getattr(d, ctx.scale)
        spec = {"scale": ctx.scale, "generator": d.generator, "seed": d.seed, "num": size.num,
                "overrides": [*d.overrides, *size.overrides]}
        if recorded:
            manifest = read_manifest(ctx.data_dir(name))
            defaults = to_dict(GENERATORS[d.generator](None, []).config)
            spec.update(generator=manifest["generator"], seed=manifest["seed"],
                        num=sum(manifest["splits"].values()),
                        config=_with_defaults(manifest["config"] or {}, _plain(defaults)))
        else:
            spec["config"] = to_dict(make_generator(ctx, d).config)
    elif kind in ("runs", "pred", "eval"):
        arm = next(a for a in recipe.arms if a.name == name)
        if kind == "runs":
            size = getattr(arm, ctx.scale)
            if recorded:
                from clutterkit.train.engine import train_config_class  # start-up: defers torch

                config = _with_defaults(_read_yaml(ctx.run_dir(name) / "config.yaml"),
                                        _plain(to_dict(train_config_class(arm.model)())))
            else:
                config = to_dict(train_config(ctx, arm))
            config.get("model", {}).pop("weights", None)  # a path; weights_from says whose
            spec = {"scale": ctx.scale, "model": arm.model, "input": arm.input,
                    "steps": size.steps, "device": ctx.device,
                    "overrides": [*arm.overrides, *size.overrides], "config": config,
                    "data": spec_of(f"data/{arm.data}"),
                    "weights_from": None if arm.weights_from is None
                    else spec_of(f"runs/{arm.weights_from}")}
        elif kind == "pred":
            spec = {"run": spec_of(f"runs/{name}"), "data": spec_of(f"data/{arm.test or arm.data}"),
                    "split": arm.split, "device": ctx.device}
        else:
            spec = {"predictions": spec_of(f"pred/{name}"),
                    "detection_confidence": recipe.detection_confidence}
    elif kind == "grasps":
        g = next(x for x in recipe.grasps if x.name == name)
        if recorded:
            config = _with_defaults(_read_yaml(ctx.grasps_dir(name) / "config.yaml"),
                                    _plain(to_dict(CIPConfig())))
        else:
            config = to_dict(cip_config(ctx, g))
        spec = {"data": spec_of(f"data/{g.data}"), "split": g.split,
                "masks": "gt" if g.masks == "gt" else spec_of(f"pred/{g.masks}"),
                "match_iou": g.match_iou, "config": config}
    else:
        raise ValueError(f"stage_spec: unknown stage {stage_id!r}")
    memo[stage_id] = _plain(spec)
    return memo[stage_id]


def first_difference(ours, theirs, path: str = "") -> tuple[str, object, object] | None:
    """The first key (dotted path, in ``ours``' order) where two JSON-able values differ, with
    both values there; None when they are equal."""
    if isinstance(ours, dict) and isinstance(theirs, dict):
        for key in [*ours, *(k for k in theirs if k not in ours)]:
            if key not in ours or key not in theirs:
                return f"{path}{key}", ours.get(key, "(absent)"), theirs.get(key, "(absent)")
            found = first_difference(ours[key], theirs[key], f"{path}{key}.")
            if found:
                return found
        return None
    if isinstance(ours, list) and isinstance(theirs, list) and len(ours) == len(theirs):
        for i, (a, b) in enumerate(zip(ours, theirs, strict=True)):
            found = first_difference(a, b, f"{path}{i}.")
            if found:
                return found
        return None
    return None if ours == theirs else (path.rstrip(".") or "(the whole value)", ours, theirs)


def _shown(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def read_experiment(folder: Path) -> tuple[Context, dict]:
    """The :class:`Context` of finished or partly finished experiment folder ``folder`` (from
    its ``experiment.json``, read only) and that file's content."""
    path = folder / "experiment.json"
    if not path.is_file():
        raise UserError(f"--reuse {folder}: no experiment.json there (not an experiment folder, "
                        "or deleted)")
    done = read_json(path)
    if not isinstance(done, dict) or not isinstance(done.get("recipe"), dict):
        raise UserError(f"--reuse {folder}: experiment.json holds no recipe")
    try:
        recipe = build(Recipe, done["recipe"])
    except UserError as err:
        raise UserError(f"--reuse {folder}: its recipe does not load here ({err})") from None
    ctx = Context(recipe, Path(str(done.get("recipe_file", folder))), folder,
                  str(done.get("scale")), device=recipe.device)
    return ctx, done


def plan_reuse(ctx: Context, folder: Path,
               echo: Callable[[str], None] = lambda line: None) -> dict[str, Path]:
    """Stage id → ``folder`` for every stage of what ``ctx.recipe`` ``uses``, after checking
    that ``folder`` finished each with the same specification; raises :class:`UserError`
    (one line: the stage and the first differing key) otherwise. Reads ``folder`` only."""
    recipe = ctx.recipe
    if recipe.uses is None:
        raise UserError(f"--reuse: recipe {recipe.name!r} takes nothing from another recipe "
                        "(no uses: key), so there is nothing to read from another folder")
    folder = Path(folder).resolve()
    if not folder.is_dir():
        raise UserError(f"--reuse {folder}: no such folder")
    used_name = load_recipe(str(used_recipe_path(recipe.uses.recipe, ctx.recipe_file)))[0].name
    theirs_ctx, _ = read_experiment(folder)
    if theirs_ctx.recipe.name != used_name:
        raise UserError(f"--reuse {folder}: an experiment of recipe {theirs_ctx.recipe.name!r}, "
                        f"not {used_name!r} (the recipe {recipe.name} uses)")
    their_ids = {s.id for s in plan_stages(theirs_ctx.recipe)}
    ours_memo: dict = {}
    theirs_memo: dict = {}
    sources = {}
    for stage_id in used_stage_ids(recipe):
        if stage_id not in their_ids:
            raise UserError(f"--reuse {folder}: stage {stage_id} is not one of its stages")
        if not done_file(theirs_ctx, stage_id).is_file():
            raise UserError(f"--reuse {folder}: stage {stage_id} has not finished there; finish "
                            f"it (experiment run {used_name} --out {folder} --resume) or run "
                            "without --reuse")
        found = first_difference(stage_spec(ctx, stage_id, memo=ours_memo),
                                 stage_spec(theirs_ctx, stage_id, recorded=True,
                                            memo=theirs_memo))
        if found:
            key, a, b = found
            raise UserError(f"--reuse {folder}: stage {stage_id} differs in {key} (here "
                            f"{_shown(a)}, there {_shown(b)}); not reusing it (run without "
                            "--reuse, or with the same recipe, --set and --scale)")
        sources[stage_id] = folder
    echo(f"reading {len(sources)} finished stages from {folder}: {', '.join(sources)}")
    return sources
