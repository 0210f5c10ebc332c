"""`clutterkit experiment`: the five built-in recipes at smoke scale, resume after a crash,
``--reuse`` of another experiment's finished stages, bad recipes as one line.

One module-scoped set of smoke runs (:func:`smoke_runs`) serves every test that needs a
finished experiment: frgbd, dr, occlusion and grasp-loop once each, cip once on its own and
once reading the occlusion run's stages (``--reuse``).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from clutterkit.cli import app
from clutterkit.experiment.recipe import builtin_names, load_recipe
from clutterkit.experiment.runner import run_experiment

EXPERIMENTS = ("frgbd", "dr", "occlusion", "cip", "grasp-loop")


def _run_cli(*args: str):
    return CliRunner().invoke(app, ["experiment", *args], catch_exceptions=False)


def _comparable(results: dict, recipe_file: str | None = None) -> dict:
    """The numbers of results.json that do not come from a clock (FPS, ms per image)."""
    from clutterkit.experiment.recipe import TIMING_METRICS, parse_metric

    claims = [{k: c[k] for k in ("id", "ours", "seed", "reproduced")} for c in results["claims"]
              if not c["timing"]]
    recipe, _ = load_recipe(recipe_file or results["experiment"])
    tables = {}
    for table in recipe.seed_tables:
        rows = results["seed_tables"][table.id]["rows"]
        tables[table.id] = [None if row["ours"] is None else [
            v for v, m in zip(row["ours"], spec.metrics if spec.metrics is not None else table.metrics,
                                strict=True)
            if m == "-" or parse_metric(m, "test")[0] not in TIMING_METRICS]
            for row, spec in zip(rows, table.rows, strict=True)]
    return {"claims": claims, "tables": tables, "arms": results["arms"]}


def _tree_state(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` (hidden ones, folders and ``root`` itself included):
    relative path → (is folder, size, mtime in ns, bytes of a file)."""
    state = {}
    for path in [root, *sorted(root.rglob("*"))]:
        info = path.lstat()
        data = None if path.is_dir() else path.read_bytes()
        state[str(path.relative_to(root))] = (path.is_dir(), info.st_size, info.st_mtime_ns,
                                              data)
    return state


USED_STAGES = ["data/plants", "data/plants_test", "runs/AdaptIS-stage1", "runs/AdaptIS",
               "pred/AdaptIS", "eval/AdaptIS", "runs/MaskRCNN", "pred/MaskRCNN", "eval/MaskRCNN"]
"""The occlusion recipe's stages the cip recipe takes (``uses``)."""


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    """Each built-in experiment run once at smoke scale through the CLI; cip twice: on its
    own (``cip``) and reading the occlusion run's stages (``cip_reuse``, with the occlusion
    folder's state before and after it in ``occlusion_before`` / ``occlusion_after``)."""
    root = tmp_path_factory.mktemp("experiments")
    outs = {}
    for name in EXPERIMENTS:
        out = root / name
        result = _run_cli("run", name, "--out", str(out), "--scale", "smoke", "--quiet")
        assert result.exit_code == 0, result.output
        outs[name] = out
    outs["occlusion_before"] = _tree_state(outs["occlusion"])
    out = root / "cip_reuse"
    result = _run_cli("run", "cip", "--out", str(out), "--scale", "smoke", "--quiet",
                      "--reuse", str(outs["occlusion"]))
    assert result.exit_code == 0, result.output
    outs["cip_reuse"], outs["cip_reuse_output"] = out, result.output
    outs["occlusion_after"] = _tree_state(outs["occlusion"])
    return outs


def test_list_names_the_five_experiments():
    result = _run_cli("list")
    assert result.exit_code == 0, result.output
    assert set(EXPERIMENTS) <= set(builtin_names())
    for name in EXPERIMENTS:
        assert name in result.output


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_smoke_run_writes_results_and_a_report_with_the_seed_tables(smoke_runs, name):
    out = smoke_runs[name]
    results = json.loads((out / "results.json").read_text())
    recipe, _ = load_recipe(name)
    assert [c["id"] for c in results["claims"]] == [c.id for c in recipe.claims]
    for claim in results["claims"]:
        assert claim["seed"] is not None and claim["sentence"]
        assert claim["reproduced"] in (True, False, None)
        if claim["ours"] is not None:
            assert claim["difference"] == pytest.approx(claim["ours"] - claim["seed"])
    experiment = json.loads((out / "experiment.json").read_text())
    assert experiment["scale"] == "smoke" and experiment["code"]["clutterkit"]
    assert experiment["recipe"]["name"] == name
    report = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    for table in recipe.seed_tables:
        seeded = next(r for r in table.rows if any(v is not None for v in r.values))
        first = next(v for v in seeded.values if v is not None)
        assert f"{seeded.label} (seed)" in report
        assert f"{first:.{table.digits}f}" in report
        ours = [r for r in table.rows if r.target is not None]
        assert ours and f"(ours: {ours[0].target})" in report
    assert "Claims: the seed" in report and "Claims: the seed" in html
    for arm in recipe.arms:
        assert (out / "runs" / arm.name / "checkpoints" / "last.pt").is_file()
        if arm.evaluate:  # a GR-ConvNet arm: clutterkit predict's rectangle metric
            folder = "pred" if arm.model == "grconvnet" else "eval"
            assert (out / folder / arm.name / "metrics.json").is_file()
    for trials in recipe.trials:
        assert (out / "trials" / trials.name / "trials.jsonl").is_file()
    for d in recipe.datasets:
        assert (out / "data" / d.name / "dataset.json").is_file()


TINY_RECIPE = """
name: tiny
title: "A user's recipe: one plant set, one Mask R-CNN"
seed_work: 002_5fee67a01e17e683.txt
datasets:
  - name: plants
    generator: plants
    smoke: {num: 4, overrides: ["size=[96,96]", "instances=[2,3]", "splits=[2,1,1]"]}
arms:
  - name: M
    model: maskrcnn
    data: plants
    preset: configs/train/tiny.yaml
    smoke:
      steps: 4
      overrides: [input_size=64, "model.anchor_sizes=[8,16,32,64,128]",
                  model.rpn_batch_size_per_image=64, model.box_batch_size_per_image=32,
                  model.box_score_thresh=0.0, workers=0, val_every=0, warmup_steps=1,
                  schedule=constant, lr=0.03, batch_size=1, ckpt_every=2]
claims:
  - id: some_ap
    statement: "mask AP at IoU 0.5 of at least 0.5"
    source: "a test"
    kind: at_least
    a: {target: M, metric: "mask_ap:0.50"}
    seed_a: 0.5
seed_tables:
  - id: t
    caption: "mask AP"
    source: "a test"
    header: ["0.50", "0.75", "Mean@0.50"]
    metrics: ["mask_ap:0.50", "mask_ap:0.75", mask_mean_050]
    rows:
      - {label: M, target: M, values: [0.9, 0.8, 0.7]}
"""


def test_a_run_killed_mid_training_resumes_to_the_same_numbers(tmp_path, monkeypatch):
    from clutterkit.train import engine

    recipe = tmp_path / "tiny.yaml"
    recipe.write_text(TINY_RECIPE)
    quiet = {"scale": "smoke", "echo": lambda line: None}
    reference = run_experiment(str(recipe), tmp_path / "uninterrupted", **quiet)

    fit = engine.fit

    def killed_after_two_steps(*args, **kwargs):
        fit(*args, **{**kwargs, "stop_after": 2})  # checkpoint of step 2 written, then dies
        raise KeyboardInterrupt("simulated kill")

    out = tmp_path / "crashed"
    monkeypatch.setattr(engine, "fit", killed_after_two_steps)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(str(recipe), out, **quiet)
    monkeypatch.setattr(engine, "fit", fit)
    assert not (out / "results.json").exists()
    assert engine.load_checkpoint(out / "runs" / "M" / "checkpoints" / "last.pt")["step"] == 2
    data_stamp = (out / "data" / "plants" / "dataset.json").stat().st_mtime_ns
    with pytest.raises(Exception, match="not empty"):
        run_experiment(str(recipe), out, **quiet)
    results = run_experiment(str(recipe), out, resume=True, **quiet)
    assert results["stages"]["data/plants"]["reused"]
    assert not results["stages"]["runs/M"]["reused"]
    assert (out / "data" / "plants" / "dataset.json").stat().st_mtime_ns == data_stamp
    log = [json.loads(line) for line in (out / "runs" / "M" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log if r["kind"] == "train"][-1] == 4
    assert _comparable(results, str(recipe)) == _comparable(reference, str(recipe))
    again = run_experiment(str(recipe), out, resume=True, **quiet)  # all done: all reused
    assert all(v["reused"] for v in again["stages"].values())
    assert _comparable(again, str(recipe)) == _comparable(reference, str(recipe))


def test_cip_takes_the_occlusion_recipes_datasets_and_arms():
    occlusion, _ = load_recipe("occlusion")
    cip, _ = load_recipe("cip")
    assert cip.uses is not None and cip.uses.recipe == "occlusion"
    for kind in ("datasets", "arms"):
        names = getattr(cip.uses, kind)
        assert [i.name for i in getattr(cip, kind)] == names  # nothing of its own besides
        theirs = {i.name: i for i in getattr(occlusion, kind)}
        assert [i for i in getattr(cip, kind)] == [theirs[n] for n in names]
    changed, _ = load_recipe("cip", ["arms.AdaptIS.cpu.steps=7"])  # --set reaches them
    assert changed.arms[1].cpu.steps == 7


def test_reuse_reads_the_other_folder_in_place_and_never_writes_it(smoke_runs):
    from clutterkit.experiment.reuse import used_stage_ids

    occlusion, out = smoke_runs["occlusion"].resolve(), smoke_runs["cip_reuse"]
    assert used_stage_ids(load_recipe("cip")[0]) == USED_STAGES
    assert smoke_runs["occlusion_after"] == smoke_runs["occlusion_before"]
    assert "reading 9 finished stages from" in smoke_runs["cip_reuse_output"]
    experiment = json.loads((out / "experiment.json").read_text())
    assert experiment["reused"] == {stage: str(occlusion) for stage in USED_STAGES}
    results = json.loads((out / "results.json").read_text())
    for stage in USED_STAGES:
        assert results["stages"][stage] == {**results["stages"][stage], "reused": True,
                                            "from": str(occlusion)}
        kind, name = stage.split("/")
        assert not (out / kind / name).exists()  # read there, not copied here
    for grasps in ("grasps/gt_masks", "grasps/predicted_masks"):
        assert results["stages"][grasps]["reused"] is False
        assert (out / grasps / "grasps.json").is_file()
    own = json.loads((smoke_runs["cip"] / "results.json").read_text())
    assert json.loads((smoke_runs["cip"] / "experiment.json").read_text())["reused"] == {}
    assert all(own["stages"][s]["from"] is None for s in USED_STAGES)
    assert (smoke_runs["cip"] / "runs" / "AdaptIS" / "checkpoints" / "last.pt").is_file()
    # Same seeds and settings: reading occlusion's stages gives cip's own numbers.
    assert _comparable(results) == _comparable(own)


def test_resume_with_reuse_repeats_nothing(smoke_runs):
    out, occlusion = smoke_runs["cip_reuse"], smoke_runs["occlusion"]
    before = _tree_state(out / ".stages")
    for extra in (["--reuse", str(occlusion)], []):  # without it: the folder it recorded
        result = _run_cli("run", "cip", "--out", str(out), "--scale", "smoke", "--quiet",
                          "--resume", *extra)
        assert result.exit_code == 0, result.output
        results = json.loads((out / "results.json").read_text())
        assert all(v["reused"] for v in results["stages"].values())
        assert _tree_state(out / ".stages") == before
    assert _tree_state(occlusion) == smoke_runs["occlusion_before"]


def _one_error_line(result) -> str:
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    return lines[0]


def test_reuse_of_a_differing_or_unfinished_stage_is_refused(smoke_runs, tmp_path):
    import yaml

    from clutterkit.train.engine import train_config_class as config_class

    occlusion = smoke_runs["occlusion"]
    cases = [
        (["--set", "arms.AdaptIS.smoke.steps=3"],
         "stage runs/AdaptIS differs in steps (here 3, there 2)"),
        (["--set", "datasets.plants_test.seed=5"],
         "stage data/plants_test differs in seed (here 5, there 1)"),
        (["--set", "arms.AdaptIS-stage1.preset=configs/train/adaptis_r50.yaml"],
         "stage runs/AdaptIS-stage1 differs in config."),  # the preset's contents
        (["--device", "cpu"], "stage runs/AdaptIS-stage1 differs in device"),
    ]
    for extra, message in cases:
        result = _run_cli("run", "cip", "--out", str(tmp_path / "X"), "--scale", "smoke",
                          "--reuse", str(occlusion), *extra)
        assert message in _one_error_line(result)
        assert not (tmp_path / "X").exists()
    assert _tree_state(occlusion) == smoke_runs["occlusion_before"]

    older = tmp_path / "older"  # its TrainConfig lacks a key (a field added since) or differs
    shutil.copytree(occlusion, older)
    config_file = older / "runs" / "AdaptIS" / "config.yaml"
    config = yaml.safe_load(config_file.read_text())
    assert config["clip_grad_norm"] == config_class("adaptis")().clip_grad_norm
    del config["clip_grad_norm"]
    config_file.write_text(yaml.safe_dump(config, sort_keys=False))
    result = _run_cli("run", "cip", "--out", str(tmp_path / "ok"), "--scale", "smoke",
                      "--quiet", "--reuse", str(older))
    assert result.exit_code == 0, result.output  # absent: the default, which ours is
    config["clip_grad_norm"] = 9.0
    config_file.write_text(yaml.safe_dump(config, sort_keys=False))
    result = _run_cli("run", "cip", "--out", str(tmp_path / "X"), "--scale", "smoke",
                      "--reuse", str(older))
    assert "stage runs/AdaptIS differs in config.clip_grad_norm" in _one_error_line(result)

    partly = tmp_path / "partly"  # an occlusion run whose AdaptIS has not finished
    shutil.copytree(occlusion, partly)
    (partly / ".stages" / "pred--AdaptIS.json").unlink()
    result = _run_cli("run", "cip", "--out", str(tmp_path / "X"), "--scale", "smoke",
                      "--reuse", str(partly))
    assert "stage pred/AdaptIS has not finished there" in _one_error_line(result)
    for args, message in (
            (["cip", "--reuse", str(smoke_runs["frgbd"])],
             "an experiment of recipe 'frgbd', not 'occlusion'"),
            (["occlusion", "--reuse", str(partly)], "takes nothing from another recipe"),
            (["cip", "--reuse", str(tmp_path / "nowhere")], "no such folder"),
            (["cip", "--reuse", str(partly), "--scale", "cpu"], "differs in scale")):
        result = _run_cli("run", *args, "--out", str(tmp_path / "X"))
        assert message in _one_error_line(result)
    assert not (tmp_path / "X").exists()


def test_a_resume_after_the_reused_folder_is_deleted_says_so(smoke_runs, tmp_path):
    lent = tmp_path / "occlusion"
    shutil.copytree(smoke_runs["occlusion"], lent)
    out = tmp_path / "X"
    result = _run_cli("run", "cip", "--out", str(out), "--scale", "smoke", "--quiet",
                      "--reuse", str(lent))
    assert result.exit_code == 0, result.output
    shutil.rmtree(lent)
    result = _run_cli("run", "cip", "--out", str(out), "--scale", "smoke", "--resume")
    line = _one_error_line(result)
    assert "no such folder" in line and "restore that folder" in line
    result = _run_cli("run", "cip", "--out", str(out), "--scale", "smoke", "--resume",
                      "--reuse", str(smoke_runs["occlusion"]))
    assert "was started reading stages from" in _one_error_line(result)


def test_resume_with_another_recipe_is_refused(smoke_runs):
    result = CliRunner().invoke(app, ["experiment", "run", "occlusion", "--out",
                                      str(smoke_runs["occlusion"]), "--resume", "--set",
                                      "arms.MaskRCNN.smoke.steps=3"])
    assert result.exit_code == 2
    assert "another recipe" in result.output


@pytest.mark.parametrize("text, message", [
    ("name: bad\ndatasetz: []\n", "unknown config key 'datasetz'"),
    ("name: bad\narms:\n  - {name: A, model: mask, data: d}\n", "is not one of"),
    ("name: bad\ndatasets: [{name: d, generator: plants}]\narms:\n"
     "  - {name: A, model: maskrcnn, data: nope}\n", "dataset 'nope' is not in datasets"),
    ("name: bad\ndatasets: [{name: d}]\narms: [{name: A, data: d}]\nclaims:\n"
     "  - {id: c, kind: at_least, a: {target: A, metric: mask_mean_05}, seed_a: 1}\n",
     "did you mean mask_mean_050"),
    ("name: bad\nuses: {recipe: occlusion, arms: [Nope]}\n",
     "uses.arms: 'Nope' is not one of recipe 'occlusion''s arms"),
    ("name: bad\nuses: {recipe: occlusion, datasets: [plants, plants_test], arms: [AdaptIS]}\n",
     "AdaptIS starts from 'AdaptIS-stage1', which uses.arms does not take; add it"),
    ("name: bad\nuses: {recipe: occlusion, datasets: [plants]}\ndatasets: [{name: plants}]\n",
     "also declared in this recipe's datasets"),
    ("name: bad\ndatasets: [{name: d, generator: sim}]\narms: [{name: G, model: grconvnet, "
     "data: d}]\ntrials: [{name: T, detector: G}]\n",
     "trials.T.detector: 'G' is neither gt nor a maskrcnn arm"),
    ("name: bad\ntrials: [{name: T, scenarios: [isolated, heaped]}]\n",
     "trials.T.scenarios: ['heaped']"),
])
def test_a_bad_recipe_is_one_line(tmp_path, text, message):
    recipe = tmp_path / "bad.yaml"
    recipe.write_text(text)
    result = CliRunner().invoke(app, ["experiment", "run", str(recipe), "--out",
                                      str(tmp_path / "X")])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0]
    assert not (tmp_path / "X").exists()


def test_unknown_experiment_and_bad_set_are_one_line(tmp_path):
    for args, message in ((["nosuch"], "not a built-in experiment"),
                          (["grasp-loop", "--set", "objects=no/such/folder"],
                           "folder 'no/such/folder' not found"),
                          (["occlusion", "--set", "arms.Nope.smoke.steps=2"],
                           "no item named 'Nope'"),
                          (["occlusion", "--scale", "huge"], "--scale 'huge'")):
        result = CliRunner().invoke(app, ["experiment", "run", *args, "--out",
                                          str(tmp_path / "X")])
        assert result.exit_code == 2, result.output
        assert message in result.output


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_scale_of_a_builtin_recipe_resolves(name, tmp_path):
    """cpu and paper settings are not run in tests, so check that each one builds: every
    arm's TrainConfig and every dataset's generator config and plan."""
    from clutterkit.experiment.stages import Context, cip_config, make_generator, train_config

    recipe, path = load_recipe(name)
    for scale in ("smoke", "cpu", "paper"):
        ctx = Context(recipe, path, tmp_path, scale)
        for arm in recipe.arms:
            assert train_config(ctx, arm).max_steps == getattr(arm, scale).steps
        for spec in recipe.datasets:
            size = getattr(spec, scale)
            assert len(make_generator(ctx, spec).plan(size.num, spec.seed)) == size.num
        for grasps in recipe.grasps:
            cip_config(ctx, grasps).check()


def test_a_scale_preset_replaces_the_arms_preset_at_that_scale_only(tmp_path):
    """occlusion's cpu arms train with the native-resolution plant presets; smoke keeps the
    arm's own tiny preset (and cip, which takes those arms, follows)."""
    from clutterkit.experiment.stages import Context, train_config

    for name in ("occlusion", "cip"):
        recipe, path = load_recipe(name)
        arm = next(a for a in recipe.arms if a.name == "AdaptIS-stage1")
        cpu = train_config(Context(recipe, path, tmp_path, "cpu"), arm)
        smoke = train_config(Context(recipe, path, tmp_path, "smoke"), arm)
        assert (cpu.crop_size, cpu.input_size, cpu.model.backbone) == (256, 0, "resnet18")
        assert (smoke.crop_size, smoke.model.backbone) == (None, "unet")


def _target(mean_050=None, pq_normal=None, pq_complex=None):
    from clutterkit.experiment.metrics import Target

    levels = {k: {"things": {"pq": v}} for k, v in (("normal", pq_normal),
                                                    ("complex", pq_complex)) if v is not None}
    return Target(evaluation={"ap": {"segm": {"overall": {"mean_050": mean_050}}},
                              "panoptic": {"applicable": True, "by_occlusion": levels}})


def test_grasp_loop_reports_every_cell_of_table_4_3_with_binomial_intervals(smoke_runs):
    from clutterkit.experiment.stages import wilson_interval

    out = smoke_runs["grasp-loop"]
    results = json.loads((out / "results.json").read_text())
    assert set(results["trials"]) == {"Oracle", "LearnedDetector", "Learned"}
    for name, score in results["trials"].items():
        assert list(score["scenarios"]) == ["isolated", "packed", "piled", "cluttered"], name
        for m in score["scenarios"].values():
            assert m["trials"] == 1 and m["success"] in (0.0, 1.0)
            low, high = wilson_interval(m["successes"], m["trials"])
            assert (m["success_low"], m["success_high"]) == (low, high)
            assert low <= m["success"] <= high
    rows = results["seed_tables"]["table4_3"]["rows"]
    assert rows[0]["seed"] == [94, 89, 85, 80] and len(rows[0]["ours"]) == 4
    report = (out / "report.md").read_text()
    assert "Success % [95 % CI]" in report and "Perception alone on held-out frames" in report
    for scenario, thesis in (("isolated", 94), ("packed", 89), ("piled", 85), ("cluttered", 80)):
        assert f"| Learned | Detector / Grasper | {scenario} | 1 |" in report
        assert f"| {thesis} |" in report


def test_the_recipes_scenarios_are_the_grasping_worlds():
    from clutterkit.experiment.recipe import TRIAL_SCENARIOS
    from clutterkit.synth.grasp_world import SCENARIOS

    assert TRIAL_SCENARIOS == SCENARIOS


def test_wilson_intervals_match_the_textbook_values():
    from clutterkit.experiment.stages import wilson_interval

    low, high = wilson_interval(45, 50)  # 90 % of 50: Wilson 95 % interval 78.6-95.7 %
    assert (round(100 * low, 1), round(100 * high, 1)) == (78.6, 95.7)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


@pytest.mark.parametrize("claim, targets, ours, reproduced", [
    ({"kind": "difference", "a": {"target": "A", "metric": "mask_mean_050"},
      "b": {"target": "B", "metric": "mask_mean_050"}, "seed_a": 0.61, "seed_b": 0.57},
     {"A": _target(0.5), "B": _target(0.4)}, 0.1, True),
    ({"kind": "difference", "a": {"target": "A", "metric": "mask_mean_050"},
      "b": {"target": "B", "metric": "mask_mean_050"}, "seed_a": 0.61, "seed_b": 0.57},
     {"A": _target(0.3), "B": _target(0.4)}, -0.1, False),
    ({"kind": "ratio", "a": {"target": "A", "metric": "mask_mean_050"},
      "b": {"target": "B", "metric": "mask_mean_050"}, "seed_a": 11.6, "seed_b": 3.1},
     {"A": _target(0.5), "B": _target(0.25)}, 2.0, True),
    ({"kind": "close", "a": {"target": "A", "metric": "pq:complex*100"},
      "b": {"target": "A", "metric": "pq:normal*100"}, "seed_a": 83.5, "seed_b": 82.9,
      "tolerance": 5, "floor": 50}, {"A": _target(pq_normal=0.8, pq_complex=0.78)}, -2.0, True),
    ({"kind": "close", "a": {"target": "A", "metric": "pq:complex*100"},
      "b": {"target": "A", "metric": "pq:normal*100"}, "seed_a": 83.5, "seed_b": 82.9,
      "tolerance": 5, "floor": 50}, {"A": _target(pq_normal=0.01, pq_complex=0.0)}, -1.0, False),
    ({"kind": "at_least", "a": {"target": "A", "metric": "mask_mean_050*100"}, "seed_a": 94,
      "tolerance": 5}, {"A": _target(0.9)}, 90.0, True),
    ({"kind": "at_least", "a": {"target": "A", "metric": "pq:complex"}, "seed_a": 0.9},
     {"A": _target(0.9)}, None, None),
])
def test_claim_rules(claim, targets, ours, reproduced):
    from clutterkit.config import build
    from clutterkit.experiment.claims import judge_claim
    from clutterkit.experiment.recipe import ClaimSpec

    record = judge_claim(build(ClaimSpec, {"id": "c", "statement": "s", **claim}), targets)
    assert record["reproduced"] is reproduced
    assert (record["ours"] is None) if ours is None else record["ours"] == pytest.approx(ours)
    assert record["sentence"].startswith({True: "Reproduced", False: "Not reproduced",
                                          None: "Not decided"}[reproduced])


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_paper_arm_starts_from_the_seeds_pretrained_weights(name, tmp_path):
    """Mask R-CNN arms from torchvision's MS-COCO model, YOLACT++ and AdaptIS from an ImageNet
    backbone (an arm that continues another's run, AdaptIS stage 2, from that run);
    ``pretrained=false`` turns every one back to random weights. The smaller scales keep
    random weights (nothing is downloaded in tests)."""
    from clutterkit.experiment.stages import Context, train_config
    from clutterkit.train.models import pretrained_weights

    recipe, path = load_recipe(name)
    expected = {"maskrcnn": ("model.weights", "COCO_V1"),
                "yolact": ("model.backbone_weights", "IMAGENET1K_V1"),
                "adaptis": ("model.backbone_weights", "IMAGENET1K_V1"),
                "grconvnet": None}  # the thesis's Cornell weights are not torchvision's
    for arm in recipe.arms:
        paper = train_config(Context(recipe, path, tmp_path, "paper"), arm).model
        named = [(setting, w.name) for setting, w in pretrained_weights(arm.model, paper)]
        if arm.weights_from is not None:
            assert named == [] and paper.weights.endswith("last.pt"), arm.name
        else:
            assert named == ([] if expected[arm.model] is None else [expected[arm.model]]), \
                arm.name
        for scale in ("smoke", "cpu"):
            cfg = train_config(Context(recipe, path, tmp_path, scale), arm).model
            assert pretrained_weights(arm.model, cfg) == [], (arm.name, scale)
    random, _ = load_recipe(name, ["pretrained=false"])
    for arm in random.arms:
        paper = train_config(Context(random, path, tmp_path, "paper"), arm).model
        assert pretrained_weights(arm.model, paper) == []
        assert getattr(paper, "backbone_weights", None) is None


def test_offline_the_paper_scale_stops_before_any_stage(tmp_path, monkeypatch):
    import urllib.error

    import torch

    def offline(*args, **kwargs):
        raise urllib.error.URLError("no network")

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    result = CliRunner().invoke(app, ["experiment", "run", "frgbd", "--scale", "paper",
                                      "--out", str(tmp_path / "X")])
    assert result.exit_code == 2, result.output
    line = _one_error_line(result)
    assert "maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth (MRGBD/MRGB)" in line
    assert "resnet50-0676ba61.pth (YRGBD/YRGB)" in line
    assert str(tmp_path / "torch" / "hub" / "checkpoints") in line
    assert "--set pretrained=false" in line
    assert not (tmp_path / "X").exists()
