"""Learning benchmark: each model's CPU preset trained from random weights on each domain.

For every row (model × domain × input) this trains the model's CPU preset (``PRESETS``) for
``--steps`` optimizer steps on a generated dataset, predicts its test split with the run's
default score threshold (``clutterkit predict``'s rule) and prints one table:

    model  domain  input  mask AP50  mask mAP  box AP50  PQ things  train s  infer ms/img  peak RSS MiB

- Datasets (``DOMAINS``): fixed seeds and sizes, generated once per ``--work`` folder with the
  ``clutterkit synth`` command (reused when the folder already holds the same generator, seed
  and image count): cucumber piles (seed 0, 80 images, ``pile.max=12``: RGB and F-RGBD),
  YCB piled on textured backgrounds (seed 0, 60 images), plant cuttings (seed 0, 100 images).
- AP: COCO mask/box AP of the test split (:func:`clutterkit.train.predict.score_results`,
  the rule validation uses); PQ: things PQ of ``P/panoptic`` against the split's panoptic GT
  (:func:`clutterkit.evaluate.panoptic.panoptic_quality`).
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

Targets (issue 15, 2 CPU cores, ≤ 10 min of training per row): Mask R-CNN tiny on cucumbers
mask AP50 ≥ 0.85, YOLACT++ CPU preset ≥ 0.80, AdaptIS-like PQ things ≥ 0.6, every model on YCB
piled ≥ 0.6; plants ≥ 0.5.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import multiprocessing
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

DOMAINS = {
    "cucumbers": {"command": ["synth", "cucumbers", "--set", "pile.max=12"], "num": 80,
                  "inputs": ["rgb", "fused"]},
    "ycb": {"command": ["synth", "ycb", "--set", "scenes=piled", "--set", "background=textured"],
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

DATA_SEED = 0
"""Seed of every benchmark dataset."""


def dataset(work: Path, domain: str, workers: int) -> Path:
    """The benchmark dataset of ``domain`` in ``work/data/``, generated when absent."""
    spec = DOMAINS[domain]
    root = work / "data" / domain
    manifest = root / "dataset.json"
    if manifest.is_file():
        info = json.loads(manifest.read_text())
        if info.get("seed") == DATA_SEED and info.get("num_images") == spec["num"]:
            return root
    command = [sys.executable, "-m", "clutterkit.cli", *spec["command"], "--out", str(root),
               "--num", str(spec["num"]), "--seed", str(DATA_SEED), "--workers", str(workers),
               "--quiet"] + (["--overwrite"] if root.exists() else [])
    print(f"generating {domain}: {' '.join(command[3:])}", flush=True)
    subprocess.run(command, check=True, cwd=REPO)
    return root


def _train(model: str, data: Path, out: Path, sets: list[str], weights: str | None = None):
    """One run_training call with the model's preset and ``sets``; returns fit's summary."""
    from clutterkit.config import load_config
    from clutterkit.train.engine import run_training, train_config_class

    preset, extra = PRESETS[model]
    cfg = load_config(train_config_class(model), REPO / preset, extra + sets)
    if weights is not None:
        cfg.model.weights = weights
    return run_training(model, data, out, cfg, overwrite=out.exists(), progress=False)


def row(model: str, domain: str, input_kind: str, data: str, work: str, steps: int,
        seed: int, threads: int) -> dict:
    """Train, predict and score one row (run in its own process); returns its figures."""
    import torch

    from clutterkit.dataset import Dataset
    from clutterkit.evaluate.panoptic import panoptic_quality
    from clutterkit.train.predict import predict_run

    torch.set_num_threads(threads)
    data_path, runs = Path(data), Path(work) / "runs"
    name = f"{model}_{domain}_{input_kind}"

    def sets(count: int) -> list[str]:
        return [f"max_steps={count}", f"input={input_kind}", f"seed={seed}", "device=cpu",
                "val_every=0", f"ckpt_every={count}", f"log_every={max(count // 20, 1)}"]

    started = time.perf_counter()
    summary = _train(model, data_path, runs / name, sets(steps))
    run = runs / name
    if model == "adaptis":  # stage 2: the point-proposal head on stage 1's weights
        stage1 = run / "checkpoints" / "last.pt"
        run = runs / f"{name}_stage2"
        _train(model, data_path, run, [*sets(max(steps // 5, 1)), "model.stage=proposals"],
               weights=str(stage1))
    train_seconds = time.perf_counter() - started
    pred = Path(work) / "predictions" / name
    result = predict_run(run, data_path, "test", pred, checkpoint="last", device="cpu",
                         overwrite=pred.exists(), ap=True)
    pq = panoptic_quality(Dataset(data_path), "test", pred)["overall"]["things"]["pq"]
    metrics = result["metrics"]
    return {"model": model, "domain": domain, "input": input_kind, "steps": steps,
            "mask_AP50": metrics["segm"]["AP50"], "mask_mAP": metrics["segm"]["mAP"],
            "box_AP50": metrics["bbox"]["AP50"], "PQ_things": pq,
            "train_s": train_seconds, "final_loss": summary["loss"],
            "infer_ms": result["timing"]["mean_ms"], "test_images": result["images"],
            "detections": result["detections"],
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def fmt(value, digits: int = 3) -> str:
    """A table cell: ``-`` for None."""
    return "-" if value is None else f"{value:.{digits}f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True,
                        help="folder for the datasets, runs and predictions")
    parser.add_argument("--models", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    parser.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=list(DOMAINS))
    parser.add_argument("--inputs", nargs="+", default=None, choices=["rgb", "fused", "rgbd"],
                        help="restrict the inputs (default: each domain's)")
    parser.add_argument("--steps", type=int, default=600, help="optimizer steps per row")
    parser.add_argument("--seed", type=int, default=0, help="run seed")
    parser.add_argument("--threads", type=int, default=2,
                        help="torch CPU threads per row (1 on a shared, busy machine: threads "
                        "waiting for each other made a step 3-4x slower there)")
    parser.add_argument("--synth-workers", type=int, default=2, help="synth worker processes")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args()

    plan = [(model, domain, kind) for domain in args.domains for model in args.models
            for kind in DOMAINS[domain]["inputs"] if args.inputs is None or kind in args.inputs]
    if not plan:
        parser.error("no rows: the --inputs given are not inputs of the --domains given")
    datasets = {d: dataset(args.work, d, args.synth_workers) for d in {p[1] for p in plan}}
    spawn = multiprocessing.get_context("spawn")
    print(f"learning benchmark: {args.steps} steps per row from random weights, seed "
          f"{args.seed}, {args.threads} torch threads, test split of each dataset\n", flush=True)
    print(f"{'model':<9} {'domain':<10} {'input':<6} {'mask AP50':>9} {'mask mAP':>8} "
          f"{'box AP50':>8} {'PQ thing':>8} {'train s':>8} {'ms/img':>7} {'RSS MiB':>8}",
          flush=True)
    rows = []
    for model, domain, kind in plan:  # one line per finished row, the JSON rewritten each time
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
            r = pool.submit(row, model, domain, kind, str(datasets[domain]), str(args.work),
                            args.steps, args.seed, args.threads).result()
        rows.append(r)
        print(f"{r['model']:<9} {r['domain']:<10} {r['input']:<6} {fmt(r['mask_AP50']):>9} "
              f"{fmt(r['mask_mAP']):>8} {fmt(r['box_AP50']):>8} {fmt(r['PQ_things']):>8} "
              f"{r['train_s']:>8.0f} {fmt(r['infer_ms'], 0):>7} {r['peak_rss_mib']:>8.0f}",
              flush=True)
        if args.json:
            args.json.write_text(json.dumps({"steps": args.steps, "seed": args.seed,
                                             "threads": args.threads, "rows": rows},
                                            indent=1) + "\n")


if __name__ == "__main__":
    main()
