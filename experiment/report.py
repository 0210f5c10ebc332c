"""``X/results.json``, ``X/report.md`` and ``X/report.html`` of an experiment.

The report is one :class:`clutterkit.evaluate.render.Report`, rendered by the evaluator's
:func:`~clutterkit.evaluate.render.write_report`: first the claims (ours beside the seed's,
reproduced or not), then each seed table with our row under the seed's, the size of this
run (images per split, steps, seconds per stage), then the per-arm tables of
:func:`clutterkit.evaluate.compare.compare_evaluations` (AP per IoU threshold, mask quality,
grab lines, PQ) and the grasp grids.
"""

from __future__ import annotations

from pathlib import Path

from clutterkit import __version__
from clutterkit.dataset import read_json, read_manifest, utc_now
from clutterkit.evaluate.compare import compare_evaluations
from clutterkit.evaluate.records import read_evaluation
from clutterkit.evaluate.render import Report, Section, Table, write_report
from clutterkit.experiment.claims import judge_claim, seed_table_rows
from clutterkit.experiment.metrics import Target
from clutterkit.experiment.stages import Context, train_config
from clutterkit.outdir import atomic_write_json


def load_targets(ctx: Context) -> dict[str, Target]:
    """Every arm's evaluation and detection score and every grasps entry's grid, from ``X``."""
    targets: dict[str, Target] = {}
    for arm in ctx.recipe.arms:
        if not arm.evaluate:
            continue
        score = read_json(ctx.score_file(arm.name))
        if arm.model == "grconvnet":
            targets[arm.name] = Target(grasps=score)
            continue
        targets[arm.name] = Target(evaluation=read_evaluation(ctx.eval_dir(arm.name)),
                                   detection=score.get("detection"),
                                   extra={"detection_by_scenario":
                                          score.get("detection_by_scenario") or {}})
    for g in ctx.recipe.grasps:
        targets[g.name] = Target(grasps=read_json(ctx.score_file(g.name)))
    for t in ctx.recipe.trials:
        targets[t.name] = Target(trials=read_json(ctx.score_file(t.name)))
    return targets


def _cell(value, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _claims_section(claims: list[dict]) -> Section:
    section = Section("Claims of the source work", " ".join(c["sentence"] for c in claims))
    rows = []
    for c in claims:
        rows.append([c["id"], c["statement"], c["source"], c["kind"],
                     _cell(c["seed"], 4), _cell(c["ours"], 4), _cell(c["difference"], 4),
                     {True: "yes", False: "no", None: "n/a"}[c["reproduced"]]])
    section.tables.append(Table("table-claims", "Claims: the seed's value beside ours",
                                ["Claim", "Statement", "Seed source", "Rule", "Seed", "Ours",
                                 "Ours − seed", "Reproduced"], rows))
    return section


def _seed_table_section(table, rows: list[dict]) -> Section:
    body = []
    for row in rows:
        body.append([f"{row['label']} (seed)"] + [_cell(v, table.digits) for v in row["seed"]])
        if row["ours"] is not None:
            body.append([f"{row['label']} (ours: {row['target']})"]
                        + [_cell(v, table.digits) for v in row["ours"]])
    section = Section(f"{table.caption} — seed beside ours",
                      f"Seed values transcribed from {table.source}; our rows computed on "
                      "this run's test data (same units).")
    section.tables.append(Table(f"table-seed-{table.id}", table.caption,
                                ["Row"] + list(table.header), body))
    return section


def _scale_section(ctx: Context, records: dict) -> tuple[Section, dict]:
    recipe = ctx.recipe
    data_rows, size = [], {"datasets": {}, "arms": {}}
    for spec in recipe.datasets:
        manifest = read_manifest(ctx.data_dir(spec.name))
        splits = manifest["splits"]
        size["datasets"][spec.name] = {"generator": spec.generator, "splits": splits}
        data_rows.append([spec.name, spec.generator, str(sum(splits.values())),
                          f"{splits.get('train', 0)}/{splits.get('val', 0)}/"
                          f"{splits.get('test', 0)}",
                          _cell(records.get(f"data/{spec.name}", {}).get("seconds"), 1)])
    arm_rows = []
    for arm in recipe.arms:
        cfg = train_config(ctx, arm)
        size["arms"][arm.name] = {"model": arm.model, "input": arm.input,
                                  "steps": cfg.max_steps, "batch_size": cfg.batch_size,
                                  "input_size": cfg.input_size}
        seconds = sum(records.get(f"{k}/{arm.name}", {}).get("seconds") or 0.0
                      for k in ("runs", "pred", "eval"))
        arm_rows.append([arm.name, arm.model, arm.input, arm.data, arm.test or arm.data,
                         str(cfg.max_steps), str(cfg.batch_size), str(cfg.input_size),
                         f"{seconds:.1f}"])
    note = recipe.scale_notes.get(ctx.scale, "")
    lent: dict[str, list[str]] = {}
    for stage_id, folder in ctx.sources.items():
        lent.setdefault(str(folder), []).append(stage_id)
    for folder, ids in lent.items():
        note += (f" Read from the experiment folder {folder} (--reuse; same specification, "
                 f"seconds are its own): {', '.join(ids)}.")
    section = Section(f"Size of this run (scale {ctx.scale})", note.strip())
    section.tables.append(Table("table-datasets", "Datasets made", ["Dataset", "Generator",
                                "Images", "train/val/test", "Seconds"], data_rows))
    section.tables.append(Table("table-arms", "Arms trained", [
        "Arm", "Model", "Input", "Trained on", "Tested on", "Steps", "Batch", "Input size",
        "Seconds (train+predict+evaluate)"], arm_rows))
    return section, size


def _grasp_section(ctx: Context, targets: dict[str, Target]) -> Section | None:
    if not ctx.recipe.grasps:
        return None
    section = Section("Grasp rectangle metric (seed 002 Table 3)")
    for g in ctx.recipe.grasps:
        grid = targets[g.name].grasps["grid"]
        timing = targets[g.name].grasps["timing"]
        rows = [[f"{t:.2f}"] + ["-" if v is None else f"{100 * v:.0f}" for v in row]
                for t, row in zip(grid["iou_thresholds"], grid["accuracy"], strict=True)]
        ms = timing.get("ms_per_image")
        section.tables.append(Table(
            f"table-grasps-{g.name}", f"{g.name}: CIP on {g.masks} masks, rectangle metric [%] "
            f"({grid['num_instances']} instances, "
            f"{'-' if ms is None else f'{ms:.1f}'} ms per image)",
            ["IoU"] + [f"angle {a:g}°" for a in grid["angle_thresholds_deg"]], rows))
    return section


def _trials_section(ctx: Context, targets: dict[str, Target]) -> Section | None:
    """Per trials entry, every scenario's success with its binomial 95 % interval beside
    Table 4.3, target recall (perception) and the failures split by cause."""
    if not ctx.recipe.trials:
        return None
    # start-up: defers numpy, cv2, pycocotools, pyrender, pybullet, trimesh, scipy
    from clutterkit.sim.report import THESIS_SUCCESS, THESIS_TRIALS

    rows = []
    for t in ctx.recipe.trials:
        score = targets[t.name].trials
        for scenario, m in score["scenarios"].items():
            rows.append([t.name, f"{t.detector} / {t.grasper}", scenario, str(m["trials"]),
                         f"{100 * m['success']:.0f} [{100 * m['success_low']:.0f}, "
                         f"{100 * m['success_high']:.0f}]",
                         f"{100 * THESIS_SUCCESS[scenario]:.0f}", str(THESIS_TRIALS[scenario]),
                         f"{100 * m['target_recall']:.0f}", str(m["perception_failures"]),
                         str(m["grasping_failures"])])
    section = Section("Target-driven grasping trials beside seed 001 Table 4.3", (
        "Success % with its binomial 95 % interval (Wilson score) per scenario; target recall: "
        "the share of trials whose every acted-on target detection had mask IoU ≥ 0.5 with "
        "the target's true visible mask (the oracle detector's is its visibility); a failed "
        "trial is a perception failure unless that held, else a grasping failure. Each trials "
        "folder (X/trials/<name>) holds the full sim grasp report."))
    section.tables.append(Table("table-trials", "Success per scenario beside Table 4.3", [
        "Trials", "Detector / grasper", "Scenario", "Trials run", "Success % [95 % CI]",
        "Thesis %", "Thesis trials", "Target recall %", "Perception failures",
        "Grasping failures"], rows))
    held_out = []
    for arm in ctx.recipe.arms:
        target = targets.get(arm.name)
        if target is None:
            continue
        if arm.model == "grconvnet":
            held_out.append([arm.name, "all", str(target.grasps.get("images")),
                             "rectangle metric (IoU > 0.25, angle < 30°)",
                             f"{100 * target.grasps['rectangle']:.1f}"])
        for scenario, s in target.extra.get("detection_by_scenario", {}).items():
            held_out.append([arm.name, scenario, str(s["instances"]),
                             f"recall (class and mask IoU ≥ {s['min_iou']}, confidence ≥ "
                             f"{s['confidence']})", "-" if s["performance"] is None
                             else f"{100 * s['performance']:.1f}"])
    if held_out:
        section.tables.append(Table("table-held-out", "Perception alone on held-out frames "
                                    "(the test split of the training frames)", [
                                        "Arm", "Scenario", "Instances (detector) / images "
                                        "(grasper)", "Measure", "%"], held_out))
    return section


def write_results_and_report(ctx: Context, records: dict) -> dict:
    """Judge the claims, write ``X/results.json`` and the report; return the results."""
    recipe = ctx.recipe
    targets = load_targets(ctx)
    claims = [judge_claim(c, targets) for c in recipe.claims]
    tables = {t.id: {"caption": t.caption, "source": t.source, "header": list(t.header),
                     "rows": seed_table_rows(t, targets)} for t in recipe.seed_tables}
    size_section, size = _scale_section(ctx, records)
    results = {
        "experiment": recipe.name, "title": recipe.title, "seed_work": recipe.seed_work,
        "scale": ctx.scale, "clutterkit_version": __version__, "created": utc_now(),
        "claims": claims, "seed_tables": tables, "size": size,
        "arms": {name: {"detection": t.detection,
                        "mask_mean_050": (((t.evaluation or {}).get("ap") or {}).get("segm")
                                          or {}).get("overall", {}).get("mean_050")}
                 for name, t in targets.items() if t.evaluation is not None},
        "trials": {t.name: targets[t.name].trials for t in recipe.trials},
        "stages": {k: {"seconds": v.get("seconds"), "reused": v.get("reused"),
                       "from": v.get("from")} for k, v in records.items()},
    }
    atomic_write_json(ctx.out / "results.json", results)
    sections = [Section("Experiment", f"{recipe.title} ({recipe.seed_work}). {recipe.summary}"),
                _claims_section(claims)]
    sections += [_seed_table_section(t, tables[t.id]["rows"]) for t in recipe.seed_tables]
    sections.append(size_section)
    evaluated = [a.name for a in recipe.arms if a.evaluate and a.model != "grconvnet"]
    if evaluated:
        compared = compare_evaluations([ctx.eval_dir(n) for n in evaluated], evaluated)
        grasp_title = "Grasp rectangle metric"  # ours below holds the grids of the grasps
        sections += [s for s in compared.sections
                     if not (recipe.grasps and s.title.startswith(grasp_title))]
    for extra in (_grasp_section(ctx, targets), _trials_section(ctx, targets)):
        if extra is not None:
            sections.append(extra)
    report = Report(f"clutterkit experiment {recipe.name} (scale {ctx.scale})",
                    {"kind": "experiment", "results": "results.json",
                     "clutterkit_version": __version__}, sections)
    write_report(report, Path(ctx.out))
    return results
