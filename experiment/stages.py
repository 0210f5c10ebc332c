"""The stages of an experiment, each through the toolkit's own functions, in-process.

Layout of the experiment folder ``X``::

    X/data/<dataset>     clutterkit.synth.runner.run               (kind dataset)
    X/runs/<arm>         clutterkit.train.engine.run_training       (kind run)
    X/pred/<arm>         clutterkit.train.predict.predict_run       (kind predictions)
    X/eval/<arm>         clutterkit.evaluate.report.evaluate_predictions + render.write_report
    X/grasps/<name>      clutterkit.grasp.cli.grasps_on_ground_truth / _on_predictions
    X/scores/<target>.json   detection score (arms) or rectangle-metric grid (grasps)
    X/.stages/<stage>.json   written when a stage has finished: the stage is then reused

A stage that finished is never repeated on ``--resume``; an unfinished one is continued
where the stage itself can continue (a dataset run's ``--resume`` keeps its finished images,
training continues from ``checkpoints/last.pt``) and otherwise redone into a replaced
folder (predictions, evaluations and grasps take seconds).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from clutterkit.experiment.recipe import ArmSpec, DatasetSpec, GraspSpec, Recipe, resolve_file
from clutterkit.outdir import atomic_write_json

STAGES_DIR = ".stages"
SCORES_DIR = "scores"


@dataclass
class Context:
    """What every stage needs: the recipe, where it came from, the folder, the scale."""

    recipe: Recipe
    recipe_file: Path
    out: Path
    scale: str
    device: str = "auto"
    quiet: bool = True

    def data_dir(self, name: str) -> Path:
        return self.out / "data" / name

    def run_dir(self, arm: str) -> Path:
        return self.out / "runs" / arm

    def pred_dir(self, arm: str) -> Path:
        return self.out / "pred" / arm

    def eval_dir(self, arm: str) -> Path:
        return self.out / "eval" / arm

    def grasps_dir(self, name: str) -> Path:
        return self.out / "grasps" / name

    def score_file(self, target: str) -> Path:
        return self.out / SCORES_DIR / f"{target}.json"

    def arm(self, name: str) -> ArmSpec:
        return next(a for a in self.recipe.arms if a.name == name)


@dataclass
class Stage:
    """One unit of work: ``run(ctx)`` writes ``folder``; ``id`` names its done-marker."""

    id: str
    label: str
    run: Callable[[Context], dict]


def done_file(ctx: Context, stage_id: str) -> Path:
    """The marker that says stage ``stage_id`` finished."""
    return ctx.out / STAGES_DIR / f"{stage_id.replace('/', '--')}.json"


def _dataset_stage(spec: DatasetSpec) -> Stage:
    def run(ctx: Context) -> dict:
        from clutterkit.dataset import MANIFEST, read_manifest
        from clutterkit.synth.cli import GENERATORS
        from clutterkit.synth.runner import RUN_STATE, RunOptions
        from clutterkit.synth.runner import run as run_generator

        scale = getattr(spec, ctx.scale)
        out = ctx.data_dir(spec.name)
        config = resolve_file(spec.config, ctx.recipe_file)
        generator = GENERATORS[spec.generator](config, [*spec.overrides, *scale.overrides])
        resume = (out / RUN_STATE).is_file()
        if not resume and (out / MANIFEST).is_file():  # finished before its marker was written
            manifest = read_manifest(out)
            return {"images": sum(manifest["splits"].values()), "per_split": manifest["splits"],
                    "resumed": False}
        summary = run_generator(generator, RunOptions(
            out=out, num=scale.num, seed=spec.seed, workers=2, resume=resume,
            overwrite=out.exists() and not resume, split_ratios=tuple(generator.config.splits),
            progress=not ctx.quiet))
        return {"images": summary.images, "instances": summary.instances,
                "per_split": summary.per_split, "resumed": resume}

    return Stage(f"data/{spec.name}", f"synth {spec.generator} → data/{spec.name}", run)


def train_config(ctx: Context, arm: ArmSpec):
    """The resolved TrainConfig of ``arm`` at the context's scale (preset ← overrides ←
    scale overrides ← steps, input, device)."""
    from clutterkit.config import build, load_config, to_dict
    from clutterkit.train.engine import train_config_class

    scale = getattr(arm, ctx.scale)
    cls = train_config_class(arm.model)
    cfg = load_config(cls, resolve_file(arm.preset, ctx.recipe_file),
                      [*arm.overrides, *scale.overrides])
    cfg = build(cls, {**to_dict(cfg), "max_steps": scale.steps, "input": arm.input,
                      "device": ctx.device})
    if arm.weights_from is not None:
        cfg.model.weights = str(ctx.run_dir(arm.weights_from) / "checkpoints" / "last.pt")
    return cfg


def _train_stage(arm: ArmSpec) -> Stage:
    def run(ctx: Context) -> dict:
        from clutterkit.train.engine import run_training

        out = ctx.run_dir(arm.name)
        cfg = train_config(ctx, arm)
        resume = (out / "checkpoints" / "last.pt").is_file()
        summary = run_training(arm.model, ctx.data_dir(arm.data), out, cfg, resume=resume,
                               overwrite=out.exists() and not resume, progress=not ctx.quiet)
        return {"steps": summary["step"], "loss": summary["loss"],
                "best_mAP": summary["best_mAP"], "seconds": summary["seconds"],
                "resumed_from_checkpoint": resume}

    return Stage(f"runs/{arm.name}", f"train {arm.model} ({arm.input}) → runs/{arm.name}", run)


def _predict_stage(arm: ArmSpec) -> Stage:
    def run(ctx: Context) -> dict:
        from clutterkit.train.predict import predict_run

        out = ctx.pred_dir(arm.name)
        summary = predict_run(ctx.run_dir(arm.name), ctx.data_dir(arm.test or arm.data),
                              arm.split, out, device=ctx.device, overwrite=out.exists(),
                              progress=not ctx.quiet)
        return {"images": summary["images"], "detections": summary["detections"],
                "fps": summary["timing"]["fps"]}

    return Stage(f"pred/{arm.name}", f"predict → pred/{arm.name}", run)


def _evaluate_stage(arm: ArmSpec) -> Stage:
    def run(ctx: Context) -> dict:
        from clutterkit.dataset import Dataset
        from clutterkit.evaluate.cli import KIND, LEGACY_FILE
        from clutterkit.evaluate.coco import read_results
        from clutterkit.evaluate.render import REPORT_FILES, write_report
        from clutterkit.evaluate.report import EvaluateConfig, evaluate_predictions
        from clutterkit.experiment.metrics import detection_score
        from clutterkit.outdir import claim_dir

        out, pred = ctx.eval_dir(arm.name), ctx.pred_dir(arm.name)
        data = ctx.data_dir(arm.test or arm.data)
        report = evaluate_predictions(pred, data, arm.split, EvaluateConfig(),
                                      run_dir=ctx.run_dir(arm.name))
        claim = claim_dir(out, KIND, owned=REPORT_FILES, overwrite=out.exists(),
                          inputs=[pred, data], legacy=LEGACY_FILE)
        try:
            write_report(report, claim.path)
        finally:
            claim.release()
        gt = Dataset(data).load(arm.split)
        score = detection_score(gt, read_results(pred / "results.json", gt),
                                ctx.recipe.detection_confidence)
        atomic_write_json(ctx.score_file(arm.name), {"detection": score})
        segm = report.metrics["ap"].get("segm", {}).get("overall", {})
        return {"mask_mean_050": segm.get("mean_050"), "detection": score["performance"]}

    return Stage(f"eval/{arm.name}", f"evaluate → eval/{arm.name}", run)


def _grasps_stage(spec: GraspSpec) -> Stage:
    def run(ctx: Context) -> dict:
        import yaml

        from clutterkit.config import load_config, to_dict
        from clutterkit.dataset import Dataset
        from clutterkit.evaluate.coco import read_results
        from clutterkit.evaluate.grasps import ground_truth_rects, rectangle_metric_grid
        from clutterkit.grasp.cip_config import CIPConfig
        from clutterkit.grasp.cli import (
            KIND,
            OWNED,
            grasps_on_ground_truth,
            grasps_on_predictions,
        )
        from clutterkit.outdir import atomic_write_text, claim_dir

        out, data = ctx.grasps_dir(spec.name), ctx.data_dir(spec.data)
        config = load_config(CIPConfig, None, list(spec.overrides))
        instances = Dataset(data).load(spec.split)
        inputs = [data]
        if spec.masks == "gt":
            records, timing = grasps_on_ground_truth(instances, config)
        else:
            pred = ctx.pred_dir(spec.masks)
            inputs.append(pred)
            results = read_results(pred / "results.json", instances, need_masks=True)
            records, timing = grasps_on_predictions(instances, results, config, spec.match_iou)
        claim = claim_dir(out, KIND, owned=OWNED, overwrite=out.exists(), inputs=inputs,
                          legacy="grasps.json")
        try:
            atomic_write_json(claim.path / "grasps.json", records)
            atomic_write_json(claim.path / "timing.json", timing)
            atomic_write_text(claim.path / "config.yaml",
                              yaml.safe_dump(to_dict(config), sort_keys=False))
        finally:
            claim.release()
        grid = rectangle_metric_grid(records, ground_truth_rects(instances))
        atomic_write_json(ctx.score_file(spec.name), {"grid": grid, "timing": timing})
        return {"instances": grid["num_instances"], "ms_per_image": timing["ms_per_image"]}

    return Stage(f"grasps/{spec.name}", f"CIP grasps on {spec.masks} masks → grasps/{spec.name}",
                 run)


def plan_stages(recipe: Recipe) -> list[Stage]:
    """Every stage of ``recipe`` in the order it runs: datasets, then per arm train →
    predict → evaluate, then grasps."""
    stages = [_dataset_stage(d) for d in recipe.datasets]
    for arm in recipe.arms:
        stages.append(_train_stage(arm))
        if arm.evaluate:
            stages += [_predict_stage(arm), _evaluate_stage(arm)]
    stages += [_grasps_stage(g) for g in recipe.grasps]
    return stages


def run_stage(ctx: Context, stage: Stage, echo: Callable[[str], None]) -> dict:
    """Run ``stage`` unless its done-marker exists; write the marker after it finished.

    Returns the stage's record (``{"id", "seconds", "reused", ...}``).
    """
    marker = done_file(ctx, stage.id)
    if marker.is_file():
        from clutterkit.dataset import read_json

        record = read_json(marker)
        echo(f"  {stage.label}: done earlier, reused")
        return {**record, "reused": True}
    started = time.perf_counter()
    record = {"id": stage.id, **stage.run(ctx)}
    record["seconds"] = round(time.perf_counter() - started, 3)
    atomic_write_json(marker, record)
    echo(f"  {stage.label}: {record['seconds']:.1f} s")
    return {**record, "reused": False}
