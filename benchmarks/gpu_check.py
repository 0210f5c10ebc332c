"""GPU check: the paper presets on CUDA with AMP, their speed, memory and test figures, from
the bundle alone (issues 15, 26).

Run it through ``benchmarks/gpu_check.sh``, which installs the bundle's wheels
(``benchmarks/gpu_bundle.py``) and puts this checkout on ``PYTHONPATH``. On one device, in
one run:

1. trains each model's *paper* preset ``--steps`` optimizer steps, from random weights (the
   GPU machine has no network, so no pretrained weights: ``model.weights`` and
   ``model.backbone_weights`` are set to null and the output says so), with float16 autocast +
   GradScaler on CUDA (``amp=true``; the engine runs AMP on CUDA only):

   | model | preset | data (bundle) |
   |---|---|---|
   | Mask R-CNN R50-FPN, 640 px, seed 000's anchors | ``configs/train/maskrcnn.yaml`` | cucumbers |
   | YOLACT++ R50 + DCN, 550 px | ``configs/train/yolact_plus_r50.yaml`` | cucumbers |
   | AdaptIS-like R50-FPN, 640 px | ``configs/train/adaptis_r50.yaml`` | plants |
   | GR-ConvNet, 224-px RGB-D crops | ``configs/train/grconvnet_paper.yaml`` | ycb_grasps |

   and reports seconds per step, images per second, peak memory (CUDA:
   ``torch.cuda.max_memory_allocated``; CPU: the process's peak RSS), all in MiB;
2. predicts the bundle's test split with each trained run: mask AP50 (pycocotools), or for
   GR-ConvNet the rectangle metric (IoU > 0.25, angle < 30°, top-1); ``clutterkit evaluate``
   writes each segmentation run's report. After a few hundred
   steps on a few dozen images these prove the path end to end; they are not learning
   figures;
3. runs ``benchmarks/infer_fps.py --sizes 550`` (YOLACT++ vs Mask R-CNN, ResNet-50, batch 1);
4. a 2-process DDP smoke run (``torchrun``, the tiny Mask R-CNN, ``--steps`` steps): nccl on
   CUDA when there are 2 GPUs; with one GPU it is skipped and the reason recorded (NCCL
   refuses two ranks on one device); gloo on the CPU.

Prints one table and, with ``--json``, writes every figure. ``--device cpu`` is the dry run
(``bash benchmarks/gpu_check.sh --device cpu --steps 2``): the same path on the CPU at batch 1
(``--batch`` to change), 2 timed FPS calls. Sized for ≤ 8 min on an H100-class GPU at the
defaults (``--steps 200``). Exits 2 with one line when ``--device cuda`` finds no CUDA device or
the bundle's data are missing.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import subprocess
import sys
import time
from pathlib import Path

from machine import cpu_name

REPO = Path(__file__).resolve().parents[1]

PAPER_PRESETS = {
    "maskrcnn": ("configs/train/maskrcnn.yaml", "cucumbers"),
    "yolact": ("configs/train/yolact_plus_r50.yaml", "cucumbers"),
    "adaptis": ("configs/train/adaptis_r50.yaml", "plants"),
    "grconvnet": ("configs/train/grconvnet_paper.yaml", "ycb_grasps"),
}
"""Model → (its paper preset, the bundle dataset it trains and is tested on)."""
RANDOM_WEIGHTS = {
    "maskrcnn": ["model.weights=null", "model.backbone_weights=null"],
    "yolact": ["model.backbone_weights=null"],
    "adaptis": ["model.backbone_weights=null"],
    "grconvnet": [],
}
"""Overrides that keep each model off pretrained weights (GR-ConvNet has none to load)."""
RANDOM_WEIGHTS_NOTE = ("random weights: the GPU machine reaches no network, so no pretrained "
                       "weights (model.weights / model.backbone_weights set to null)")


def peak_mib(device: str) -> float:
    """Peak memory since the last reset: CUDA allocations, or on the CPU this process's peak
    resident set (Linux reports KiB), in MiB."""
    import torch

    if device == "cuda":
        return torch.cuda.max_memory_allocated() / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def train_one(model: str, data: Path, out: Path, steps: int, batch: int | None,
              device: str) -> dict:
    """Train ``model``'s paper preset ``steps`` steps on ``device`` (AMP on CUDA), then score
    the test split; its speed, memory and test figure."""
    import torch

    from clutterkit.config import load_config
    from clutterkit.train.engine import run_training, train_config_class

    preset, _ = PAPER_PRESETS[model]
    sets = [f"max_steps={steps}", f"device={device}", f"amp={str(device == 'cuda').lower()}",
            "val_every=0", f"ckpt_every={steps}", f"log_every={max(steps // 10, 1)}",
            f"warmup_steps={min(20, steps - 1)}", f"workers={8 if device == 'cuda' else 2}",
            *RANDOM_WEIGHTS[model]]
    if batch is not None:
        sets.append(f"batch_size={batch}")
    cfg = load_config(train_config_class(model), REPO / preset, sets)
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    started = time.perf_counter()
    summary = run_training(model, data, out, cfg, overwrite=out.exists(), progress=False)
    seconds = time.perf_counter() - started
    row = {"model": model, "preset": preset, "data": data.name, "steps": steps,
           "batch": cfg.batch_size, "input_size": cfg.input_size, "amp": cfg.amp,
           "train_s": seconds, "s_per_step": seconds / steps,
           "images_per_s": steps * cfg.batch_size / seconds, "final_loss": summary["loss"],
           "train_peak_mib": peak_mib(device)}
    pred = out.parent / f"{out.name}_pred"
    if model == "grconvnet":
        from clutterkit.train.grconv import evaluate_run

        result = evaluate_run(out, data, "test", "last", device, out=pred,
                              overwrite=pred.exists())
        row.update(test_metric="rectangle@0.25,30°", test_value=result["rectangle_accuracy"],
                   infer_ms=None)
    else:
        from clutterkit.train.predict import predict_run

        result = predict_run(out, data, "test", pred, checkpoint="last", device=device,
                             overwrite=pred.exists(), ap=True, progress=False)
        row.update(test_metric="mask AP50", test_value=result["metrics"]["segm"]["AP50"],
                   infer_ms=result["timing"]["mean_ms"],
                   evaluate_s=evaluate_one(pred, data, out.parent / f"{out.name}_eval", out))
    return row


def evaluate_one(pred: Path, data: Path, out: Path, run: Path) -> float:
    """``clutterkit evaluate`` of prediction folder ``pred`` (its report: metrics.json,
    report.md/html, figures), as a user runs it; its seconds. Subprocesses start outside the
    checkout's root: ``-m`` puts the working folder first on sys.path, where the root's
    ``clutterkit/`` (the core package alone) would hide the linked package."""
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "clutterkit.cli", "evaluate", str(pred), "--data",
                    str(data), "--split", "test", "--run", str(run), "--out", str(out),
                    "--overwrite"], cwd=out.parent, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def ddp_smoke(device: str, data: Path, out: Path, steps: int) -> dict:
    """Two ``torchrun`` processes train the tiny Mask R-CNN ``steps`` steps (nccl on CUDA,
    gloo on the CPU); with fewer than 2 GPUs on CUDA it is skipped, with the reason."""
    import torch

    if device == "cuda" and torch.cuda.device_count() < 2:
        return {"ran": False, "backend": "nccl",
                "why": f"{torch.cuda.device_count()} GPU: NCCL refuses two ranks on one "
                       "device ('Duplicate GPU detected'), so a 2-process nccl run needs 2 GPUs"}
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2",
               f"--master_port={port}", "-m", "clutterkit.cli", "train", "maskrcnn",
               "--data", str(data), "--out", str(out),
               "--config", str(REPO / "configs" / "train" / "tiny.yaml"),
               "--device", device, "--quiet", "--overwrite", "--workers", "0",
               "--set", f"max_steps={steps}", "--set", "val_every=0", "--set", "batch_size=2"]
    started = time.perf_counter()
    out.parent.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(command, cwd=out.parent, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    seconds = time.perf_counter() - started
    result = {"ran": True, "backend": "nccl" if device == "cuda" else "gloo",
              "returncode": done.returncode, "seconds": seconds}
    run_json = out / "run.json"
    if done.returncode == 0 and run_json.is_file():
        result["world_size"] = json.loads(run_json.read_text())["world_size"]
    else:
        lines = (done.stdout + done.stderr).splitlines()
        errors = [line for line in lines if line.startswith("error")]  # clutterkit's one line
        result["tail"] = "\n".join(errors + lines[-30:])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", type=Path, default=REPO / ".gpu",
                        help="the bundle (benchmarks/gpu_bundle.py build); its data/ is used")
    parser.add_argument("--work", type=Path, required=True, help="folder for runs and figures")
    parser.add_argument("--device", default="cuda", choices=["cuda", "cpu"],
                        help="cuda (the check) or cpu (the dry run)")
    parser.add_argument("--steps", type=int, default=200, help="training steps per model")
    parser.add_argument("--batch", type=int, default=None,
                        help="batch size for every model (default: each preset's on CUDA, 1 on "
                             "the CPU)")
    parser.add_argument("--models", nargs="+", default=list(PAPER_PRESETS),
                        choices=list(PAPER_PRESETS))
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error("--steps must be ≥ 1")
    import torch

    if args.device == "cuda" and not torch.cuda.is_available():
        print("error: no CUDA device (torch.cuda.is_available() is False); "
              "--device cpu runs the dry run", file=sys.stderr)
        sys.exit(2)
    data, args.work = args.bundle.resolve() / "data", args.work.resolve()
    missing = [name for _, name in PAPER_PRESETS.values()
               if not (data / name / "dataset.json").is_file()]
    if missing:
        print(f"error: {data} lacks {', '.join(sorted(set(missing)))}: make the bundle first "
              f"(benchmarks/gpu_bundle.sh)", file=sys.stderr)
        sys.exit(2)
    batch = args.batch if args.batch is not None or args.device == "cuda" else 1
    name = torch.cuda.get_device_name(0) if args.device == "cuda" else cpu_name()
    print(f"GPU check on {name} ({args.device}), torch {torch.__version__}, CUDA "
          f"{torch.version.cuda}: {args.steps} steps per paper preset on the bundle's data; "
          f"{RANDOM_WEIGHTS_NOTE}\n", flush=True)
    memory = "peak GPU MiB" if args.device == "cuda" else "peak RSS MiB"
    print(f"{'model':<9} {'batch':>5} {'size':>5} {'s/step':>7} {'img/s':>7} {memory:>12} "
          f"{'loss':>7} {'test':>6} {'ms/img':>7}  test metric", flush=True)
    rows = []
    for model in args.models:
        r = train_one(model, data / PAPER_PRESETS[model][1], args.work / "runs" / model,
                      args.steps, batch, args.device)
        rows.append(r)
        value = "n/a" if r["test_value"] is None else f"{r['test_value']:.3f}"
        infer = "" if r["infer_ms"] is None else f"{r['infer_ms']:.1f}"
        print(f"{model:<9} {r['batch']:>5} {r['input_size']:>5} {r['s_per_step']:>7.3f} "
              f"{r['images_per_s']:>7.1f} {r['train_peak_mib']:>12.0f} {r['final_loss']:>7.3f} "
              f"{value:>6} {infer:>7}  {r['test_metric']}", flush=True)
    fps_json = args.work / "infer_fps.json"
    timed = ["--iters", "50", "--warmup", "5"] if args.device == "cuda" else \
        ["--iters", "2", "--warmup", "1"]
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "infer_fps.py"), "--device",
                    args.device, "--sizes", "550", *timed, "--json", str(fps_json)],
                   check=True, cwd=REPO)
    ddp = ddp_smoke(args.device, data / "cucumbers", args.work / "runs" / "ddp", args.steps)
    if ddp["ran"]:
        ok = ddp["returncode"] == 0 and ddp.get("world_size") == 2
        print(f"DDP ({ddp['backend']}, 2 processes): {'ok' if ok else 'FAILED'} in "
              f"{ddp['seconds']:.1f} s" + ("" if ok else f"\n{ddp['tail']}"), flush=True)
    else:
        print(f"DDP ({ddp['backend']}, 2 processes): skipped: {ddp['why']}", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "device": name, "device_type": args.device, "torch": torch.__version__,
            "cuda": torch.version.cuda, "weights": RANDOM_WEIGHTS_NOTE, "train": rows,
            "infer_fps": json.loads(fps_json.read_text()), "ddp": ddp}, indent=1) + "\n")
    if ddp["ran"] and (ddp["returncode"] != 0 or ddp.get("world_size") != 2):
        sys.exit(1)


if __name__ == "__main__":
    main()
