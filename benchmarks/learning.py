"""Learning benchmark: each model's CPU preset trained from random weights on each domain.

For every row (model × domain × input) this trains the model's CPU preset (``PRESETS``) for
``--steps`` optimizer steps on a generated dataset, predicts its test split with the run's
default score threshold (``clutterkit predict``'s rule) and prints one table:

    model  domain  input  steps  mask AP50  mask mAP  box AP50  PQ thing  any mask AP50
    any box AP50  [holdout imgs  holdout mask AP50  holdout any mask/box AP50  holdout
    lone / overlap any mask AP50]  train s  ms/img  RSS MiB

- Datasets (``DOMAINS``): fixed seeds and sizes, generated once per ``--work`` folder with the
  ``clutterkit synth`` command (reused when the folder already holds the same generator, seed
  and image count): cucumber piles (seed 0, 80 images, ``pile.max=12``: RGB and F-RGBD),
  YCB piled on textured backgrounds (seed 0, 60 images at the grasping simulation's camera,
  320×240 px, f 307.5 px; real meshes from ``$CLUTTERKIT_YCB_ROOT`` or
  ``../shared/data/pybullet-object-models-ycb`` when that folder exists, else the built-in
  stand-ins: the header line says which), plant cuttings (seed 0, 100 images).
- Presets (``PRESETS``): each model's CPU preset; a domain may name its own (plants: the
  native-resolution presets). Steps (``STEPS``): per model, sized so that training fits
  ≤ 10 min on 2 idle cores (15 min for plants); ``--steps`` overrides them all.
- AP: COCO mask/box AP of the test split (:func:`clutterkit.train.predict.score_results`,
  the rule validation uses): each object scored under its own category (on plants, its
  occlusion role). "any mask/box AP50" is the class-agnostic AP50 of the same predictions
  (``coco_eval(class_agnostic=True)``: is each object *found*, whatever it is named; on a
  one-category domain the two agree); on plants also the class-agnostic mask AP50 of the
  cuttings that lie alone and of those in an overlap (``GT_GROUPS``; holdout columns, the
  test split's in the JSON); PQ: things PQ of ``P/panoptic`` against the split's panoptic GT
  (:func:`clutterkit.evaluate.panoptic.panoptic_quality`).
- ``--holdout N``: each row is also scored on N more images of its domain (seed
  ``HOLDOUT_SEED``, all in the test split, generated once like the others). The benchmark
  set's own test split is small (plants: 10 images, 49 instances; two runs of one preset that
  differed only in training's random draws read class-agnostic mask AP50 0.465 and 0.218
  there), so the holdout columns are the ones to compare rows by.
- AdaptIS-like rows train stage 1 for ``--steps`` and stage 2 (point proposals, from stage 1's
  weights) for a fifth of them; the train time is their sum.
- Each row runs in a fresh spawned process: peak RSS is that process's ``ru_maxrss`` (its
  DataLoader workers not included). Torch uses ``--threads`` threads.
- Deterministic for a ``--seed`` on CPU (same thread count): the datasets, the sample order,
  augmentation and initialisation are seeded (see :mod:`clutterkit.train.engine`); only the
  times vary.

    .venv/bin/python benchmarks/learning.py --work /tmp/learn            # every row
    .venv/bin/python benchmarks/learning.py --work /tmp/learn --models maskrcnn \\
        --domains cucumbers --inputs rgb --steps 300
    .venv/bin/python benchmarks/learning.py --work /tmp/learn --json learn.json
    # an ablation row beside the preset's (merged into the same JSON, one table):
    .venv/bin/python benchmarks/learning.py --work /tmp/learn --models maskrcnn \
        --domains plants --variant half-scale --set input_size=320 --set crop_size=null \
        --json learn.json
    .venv/bin/python benchmarks/learning.py --work /tmp/learn --models maskrcnn \
        --domains plants --train-num 1000 --json learn.json     # 1,000 other train images
    .venv/bin/python benchmarks/learning.py --work /tmp/learn --models maskrcnn \
        --domains plants --holdout 200 --json learn.json        # also scored on 200 others

Targets (issue 15, 2 CPU cores, ≤ 10 min of training per row): Mask R-CNN tiny on cucumbers
mask AP50 ≥ 0.85, YOLACT++ CPU preset ≥ 0.80, AdaptIS-like PQ things ≥ 0.6, every model on YCB
piled ≥ 0.6; plants ≥ 0.5.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import multiprocessing
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SIM_CAMERA = ["--set", "camera.width=320", "--set", "camera.height=240", "--set",
              "camera.fx=307.5", "--set", "camera.fy=307.5"]
"""The grasping simulation's overhead camera (``clutterkit.synth.grasp_world.SimConfig``), so the YCB
row's Mask R-CNN run can serve as ``sim grasp --detector``."""


def ycb_root() -> Path | None:
    """The real YCB meshes (PyBullet layout) for the YCB domain, or None for the stand-ins."""
    root = Path(os.environ.get("CLUTTERKIT_YCB_ROOT")
                or REPO.parent / "shared" / "data" / "pybullet-object-models-ycb")
    return root if root.is_dir() else None


DOMAINS = {
    "cucumbers": {"command": ["synth", "cucumbers", "--set", "pile.max=12"], "num": 80,
                  "inputs": ["rgb", "fused"]},
    "ycb": {"command": ["synth", "ycb", "--set", "scenes=piled", "--set", "background=textured",
                        *SIM_CAMERA],
            "num": 60, "inputs": ["rgb"]},
    "plants": {"command": ["synth", "plants"], "num": 100, "inputs": ["rgb"]},
}
"""Domain → the synth command (without ``--out``/``--num``/``--seed``), image count, inputs."""

PRESETS = {
    "maskrcnn": ("configs/train/tiny.yaml", []),
    "yolact": ("configs/train/yolact_tiny.yaml", []),
    "adaptis": ("configs/train/adaptis_tiny.yaml", []),
}
"""Model → (CPU preset config file, extra ``--set`` strings)."""

DOMAIN_PRESETS = {
    ("maskrcnn", "plants"): ("configs/train/maskrcnn_plants.yaml", []),
    ("adaptis", "plants"): ("configs/train/adaptis_plants.yaml", []),
    ("yolact", "plants"): ("configs/train/yolact_plants.yaml", []),
}
"""(model, domain) → a domain's own preset, used when its file exists (else ``PRESETS``)."""

STEPS = {"maskrcnn": 900, "yolact": 300, "adaptis": 300}
"""Model → default optimizer steps per row (≤ 10 min of training on 2 idle cores); the
domain's preset's own ``max_steps`` when it has one (plants)."""

GT_GROUPS = {"plants": {"lone": ("Singularized Cutting",),
                        "overlap": ("Target Cutting", "Occluded Cutting")}}
"""Domain → GT subsets also scored apart, by category name: the class-agnostic mask AP50 of
each (``coco_eval(gt_categories=...)``: the other GT objects are crowd regions, a detection
on one neither hit nor false positive), as ``{group}_any_mask_AP50``. Plants: cuttings lying
alone vs cuttings in an overlap (the seed's roles, 002 §3.1)."""

DATA_SEED = 0
"""Seed of every benchmark dataset."""

HOLDOUT_SEED = DATA_SEED + 2
"""Seed of ``--holdout``'s test images (``--train-num``'s training images are seed 1)."""

PRESET_VARIANT = "preset"
"""The variant name of a row trained with its preset alone (no ``--set``, no ``--train-num``)."""


def synth_arguments(domain: str, num: int | None = None, seed: int = DATA_SEED) -> list[str]:
    """The ``clutterkit`` arguments that make ``domain``'s dataset (without ``--out``):
    ``num`` images (default: the domain's) of ``seed``."""
    spec = DOMAINS[domain]
    extra = []
    if domain == "ycb" and ycb_root() is not None:
        extra = ["--set", f"objects.root={ycb_root()}"]
    return [*spec["command"], *extra, "--num", str(num or spec["num"]), "--seed", str(seed)]


def dataset(work: Path, domain: str, workers: int, train_num: int | None = None,
            holdout_num: int | None = None) -> Path:
    """The benchmark dataset of ``domain`` in ``work/data/``, generated unless the folder holds
    one made by the same arguments (recorded in ``work/data/<name>.args.json``). With
    ``train_num``: a training set of that many images of seed ``DATA_SEED + 1`` instead (other
    images than the benchmark set's; rows trained on it are tested on the benchmark set's
    test split). With ``holdout_num``: that many images of seed ``HOLDOUT_SEED``, all in the
    test split (images no row trains on, to score on more than the benchmark set's few test
    images)."""
    if train_num is not None:
        name, arguments = f"{domain}_train{train_num}", \
            synth_arguments(domain, train_num, DATA_SEED + 1)
    elif holdout_num is not None:
        name, arguments = f"{domain}_holdout{holdout_num}", [
            *synth_arguments(domain, holdout_num, HOLDOUT_SEED), "--set", "splits=[0,0,1]"]
    else:
        name, arguments = domain, synth_arguments(domain)
    root = work / "data" / name
    record = work / "data" / f"{name}.args.json"
    if (root / "dataset.json").is_file() and record.is_file() \
            and json.loads(record.read_text()) == arguments:
        return root
    command = [sys.executable, "-m", "clutterkit.cli", *arguments, "--out", str(root),
               "--workers", str(workers), "--quiet"] + (["--overwrite"] if root.exists() else [])
    print(f"generating {name}: clutterkit {' '.join(command[3:])}", flush=True)
    subprocess.run(command, check=True, cwd=REPO)
    record.write_text(json.dumps(arguments) + "\n")
    return root


def preset_of(model: str, domain: str) -> tuple[str, list[str]]:
    """The (config file, extra ``--set`` strings) a row trains with."""
    own = DOMAIN_PRESETS.get((model, domain))
    return own if own is not None and (REPO / own[0]).is_file() else PRESETS[model]


def default_steps(model: str, domain: str) -> int:
    """A row's steps without ``--steps``: a domain preset's ``max_steps``, else ``STEPS``."""
    import yaml

    preset = preset_of(model, domain)[0]
    if preset != PRESETS[model][0]:
        steps = (yaml.safe_load((REPO / preset).read_text()) or {}).get("max_steps")
        if steps:
            return int(steps)
    return STEPS[model]


def _train(model: str, domain: str, data: Path, out: Path, sets: list[str],
           weights: str | None = None):
    """One run_training call with the row's preset and ``sets``; returns fit's summary."""
    from clutterkit.config import load_config
    from clutterkit.train.engine import run_training, train_config_class

    preset, extra = preset_of(model, domain)
    cfg = load_config(train_config_class(model), REPO / preset, extra + sets)
    if weights is not None:
        cfg.model.weights = weights
    return run_training(model, data, out, cfg, overwrite=out.exists(), progress=False)


def _score(run: Path, data_path: Path, pred: Path,
           groups: dict[str, tuple[str, ...]] | None = None) -> dict:
    """Predict ``data_path``'s test split with ``run``'s last checkpoint into ``pred`` and score
    it: COCO mask/box AP per category, class-agnostic mask/box AP50, things PQ, the inference
    time and counts; with ``groups`` (a :data:`GT_GROUPS` entry) each group's class-agnostic
    mask AP50."""
    from clutterkit.dataset import Dataset
    from clutterkit.evaluate.coco import coco_eval
    from clutterkit.evaluate.panoptic import panoptic_quality
    from clutterkit.results import read_results
    from clutterkit.train.predict import predict_run

    result = predict_run(run, data_path, "test", pred, checkpoint="last", device="cpu",
                         overwrite=pred.exists(), ap=True)
    ds = Dataset(data_path)
    gt = ds.load("test")
    results = read_results(pred / "results.json", gt)
    found = {t: coco_eval(gt, results, t, class_agnostic=True) for t in ("segm", "bbox")}
    ids = {c["name"]: c["id"] for c in gt["categories"]}
    by_group = {f"{group}_any_mask_AP50": coco_eval(
        gt, results, "segm", class_agnostic=True,
        gt_categories=[ids[name] for name in names])["AP50"]
        for group, names in (groups or {}).items()}
    metrics = result["metrics"]
    return {"mask_AP50": metrics["segm"]["AP50"], "mask_mAP": metrics["segm"]["mAP"],
            "box_AP50": metrics["bbox"]["AP50"],
            "PQ_things": panoptic_quality(ds, "test", pred)["overall"]["things"]["pq"],
            "any_mask_AP50": found["segm"]["AP50"], "any_box_AP50": found["bbox"]["AP50"],
            **by_group, "infer_ms": result["timing"]["mean_ms"],
            "test_images": result["images"], "detections": result["detections"]}


def row(model: str, domain: str, input_kind: str, data: str, work: str, steps: int,
        seed: int, threads: int, parent_pid: int, *, variant: str = PRESET_VARIANT,
        extra: tuple[str, ...] = (), train_data: str | None = None,
        holdout: str | None = None) -> dict:
    """Train, predict and score one row (run in its own process, which dies with the
    benchmark's process ``parent_pid``); returns its figures. ``variant`` names an ablation:
    ``extra`` ``--set`` strings on top of the preset, training on ``train_data`` (default:
    ``data``'s train split); the test split is always ``data``'s. With ``holdout`` (a dataset
    whose images are all test images) the row is also scored there, as ``holdout_*`` keys."""
    import torch

    from clutterkit.synth.runner import die_with_parent

    die_with_parent(parent_pid)
    from clutterkit.dataset import Dataset

    torch.set_num_threads(threads)
    data_path, runs = Path(data), Path(work) / "runs"
    train_path = Path(train_data) if train_data else data_path
    name = f"{model}_{domain}_{input_kind}" + (
        "" if variant == PRESET_VARIANT else "_" + re.sub(r"[^A-Za-z0-9.-]+", "_", variant))

    def sets(count: int) -> list[str]:
        return [f"max_steps={count}", f"input={input_kind}", f"seed={seed}", "device=cpu",
                "val_every=0", f"ckpt_every={count}", f"log_every={max(count // 20, 1)}",
                *extra]

    started = time.perf_counter()
    summary = _train(model, domain, train_path, runs / name, sets(steps))
    run = runs / name
    if model == "adaptis":  # stage 2: the point-proposal head on stage 1's weights
        stage1 = run / "checkpoints" / "last.pt"
        run = runs / f"{name}_stage2"
        _train(model, domain, train_path, run,
               [*sets(max(steps // 5, 1)), "model.stage=proposals"],
               weights=str(stage1))
    train_seconds = time.perf_counter() - started
    groups = GT_GROUPS.get(domain)
    test = _score(run, data_path, Path(work) / "predictions" / name, groups)
    held = {} if holdout is None else {
        f"holdout_{k}": v for k, v in
        _score(run, Path(holdout), Path(work) / "predictions" / f"{name}_holdout",
               groups).items()}
    return {"model": model, "domain": domain, "input": input_kind, "steps": steps,
            "variant": variant, "sets": list(extra),
            "train_images": len(Dataset(train_path).load("train")["images"]),
            "preset": preset_of(model, domain)[0], **test, **held,
            "train_s": train_seconds, "final_loss": summary["loss"],
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def fmt(value, digits: int = 3) -> str:
    """A table cell: ``-`` for None."""
    return "-" if value is None else f"{value:.{digits}f}"


COLUMNS = [("model", "model", "<9", None), ("domain", "domain", "<10", None),
           ("input", "input", "<6", None), ("variant", "variant", "<12", None),
           ("train imgs", "train_images", ">10", None), ("steps", "steps", ">6", None),
           ("mask AP50", "mask_AP50", ">9", 3), ("mask mAP", "mask_mAP", ">8", 3),
           ("box AP50", "box_AP50", ">8", 3), ("PQ thing", "PQ_things", ">8", 3),
           ("any mask AP50", "any_mask_AP50", ">13", 3),
           ("any box AP50", "any_box_AP50", ">12", 3),
           ("holdout imgs", "holdout_test_images", ">12", None),
           ("holdout mask AP50", "holdout_mask_AP50", ">17", 3),
           ("holdout any mask AP50", "holdout_any_mask_AP50", ">21", 3),
           ("holdout any box AP50", "holdout_any_box_AP50", ">20", 3),
           ("holdout lone any mask AP50", "holdout_lone_any_mask_AP50", ">26", 3),
           ("holdout overlap any mask AP50", "holdout_overlap_any_mask_AP50", ">29", 3),
           ("train s", "train_s", ">8", 0), ("ms/img", "infer_ms", ">7", 0),
           ("RSS MiB", "peak_rss_mib", ">8", 0)]
"""Table columns: (header, row key, format spec, digits or None for text)."""


def table_line(cells: list[str], markdown: bool) -> str:
    """One line of the printed (aligned) or Markdown table."""
    if markdown:
        return "| " + " | ".join(c.strip() for c in cells) + " |"
    return " ".join(f"{c:{spec}}" for c, (_, _, spec, _) in zip(cells, COLUMNS, strict=True))


def row_cells(r: dict) -> list[str]:
    """A finished row's cells, in ``COLUMNS`` order."""
    return [str(r.get(key, "-")) if digits is None else fmt(r.get(key), digits)
            for _, key, _, digits in COLUMNS]


def merge_rows(path: Path, new: dict) -> list[dict]:
    """The rows of ``path`` (a JSON written by this script) with ``new`` replacing the row of
    the same model, domain, input and variant; rows of earlier invocations stay (in the order
    they were first run, within a domain and model)."""
    rows = json.loads(path.read_text())["rows"] if path.is_file() else []

    def key(r: dict) -> tuple:
        return r["model"], r["domain"], r["input"], r.get("variant", PRESET_VARIANT)

    order = [key(r) for r in rows]
    rows = [r for r in rows if key(r) != key(new)] + [new]
    if key(new) not in order:
        order.append(key(new))
    return sorted(rows, key=lambda r: (list(DOMAINS).index(r["domain"]),
                                       list(PRESETS).index(r["model"]), order.index(key(r))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, help="folder for the datasets, runs and predictions")
    parser.add_argument("--models", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    parser.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=list(DOMAINS))
    parser.add_argument("--inputs", nargs="+", default=None, choices=["rgb", "fused", "rgbd"],
                        help="restrict the inputs (default: each domain's)")
    parser.add_argument("--steps", type=int, default=None,
                        help="optimizer steps of every row (default: per model, see STEPS)")
    parser.add_argument("--seed", type=int, default=0, help="run seed")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                        help="training config override on top of each row's preset (an "
                        "ablation; repeatable); name the variant with --variant")
    parser.add_argument("--variant", default=None,
                        help=f"name of this ablation's rows (default: {PRESET_VARIANT!r}, or "
                        "one made of the --set and --train-num given)")
    parser.add_argument("--train-num", type=int, default=None, metavar="N",
                        help="train on N other images of the domain (seed 1) instead of the "
                        "benchmark set's train split; the test split stays the benchmark's")
    parser.add_argument("--holdout", type=int, default=None, metavar="N",
                        help=f"also score every row on N other images of its domain (seed "
                        f"{HOLDOUT_SEED}, all test images): the holdout columns")
    parser.add_argument("--threads", type=int, default=2,
                        help="torch CPU threads per row (1 on a shared, busy machine: threads "
                        "waiting for each other made a step 3-4x slower there)")
    parser.add_argument("--synth-workers", type=int, default=2, help="synth worker processes")
    parser.add_argument("--json", type=Path, default=None,
                        help="also keep the rows here; a row of the same model, domain, "
                        "input and variant replaces the one an earlier run left, other rows stay")
    parser.add_argument("--markdown", type=Path, default=None, metavar="JSON",
                        help="print the rows of JSON (from --json) as a Markdown table; no runs")
    args = parser.parse_args()
    if args.markdown is not None:
        print(table_line([h for h, *_ in COLUMNS], True))
        print("|" + "---|" * len(COLUMNS))
        for r in json.loads(args.markdown.read_text())["rows"]:
            print(table_line(row_cells(r), True))
        return
    if args.work is None:
        parser.error("--work is required (unless --markdown)")
    if args.holdout is not None and args.holdout < 1:
        parser.error(f"--holdout {args.holdout}: need at least 1 image")

    plan = [(model, domain, kind) for domain in args.domains for model in args.models
            for kind in DOMAINS[domain]["inputs"] if args.inputs is None or kind in args.inputs]
    if not plan:
        parser.error("no rows: the --inputs given are not inputs of the --domains given")
    datasets = {d: dataset(args.work, d, args.synth_workers) for d in {p[1] for p in plan}}
    train_sets = {d: None if args.train_num is None else
                  str(dataset(args.work, d, args.synth_workers, args.train_num))
                  for d in datasets}
    holdouts = {d: None if args.holdout is None else
                str(dataset(args.work, d, args.synth_workers, holdout_num=args.holdout))
                for d in datasets}
    variant = args.variant or "+".join(
        [*args.sets, *([f"train{args.train_num}"] if args.train_num else [])]) or PRESET_VARIANT
    spawn = multiprocessing.get_context("spawn")
    meshes = ycb_root() if "ycb" in datasets else None
    print(f"learning benchmark: from random weights, seed {args.seed}, {args.threads} torch "
          f"threads, test split of each dataset"
          + (f"; YCB meshes: {meshes or 'built-in stand-ins'}" if "ycb" in datasets else "")
          + "\n", flush=True)
    print(table_line([h for h, *_ in COLUMNS], False), flush=True)
    for model, domain, kind in plan:  # one line per finished row, the JSON rewritten each time
        steps = args.steps or default_steps(model, domain)
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
            r = pool.submit(row, model, domain, kind, str(datasets[domain]), str(args.work),
                            steps, args.seed, args.threads, os.getpid(), variant=variant,
                            extra=tuple(args.sets), train_data=train_sets[domain],
                            holdout=holdouts[domain]).result()
        r["threads"], r["seed"] = args.threads, args.seed
        print(table_line(row_cells(r), False), flush=True)
        if args.json:
            rows = merge_rows(args.json, r)
            args.json.write_text(json.dumps({"rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
