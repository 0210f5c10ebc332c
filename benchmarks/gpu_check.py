"""GPU check (issue 15): CUDA + AMP training of each model's paper preset, inference FPS, memory.

On one CUDA device, in one run:

1. generates a cucumber-pile set (``--num`` piles at the seed's 640×480, seed 0) unless
   ``--work`` already holds it;
2. trains each model's *paper* preset for ``--steps`` optimizer steps with float16 autocast +
   GradScaler (``amp=true``, ``device=cuda``) from random weights: Mask R-CNN
   (``configs/train/maskrcnn.yaml``, ResNet-50-FPN, 640 px), YOLACT++
   (``configs/train/yolact_plus_r50.yaml``, DCN on, 550 px) and the AdaptIS-like model
   (``configs/train/adaptis_r50.yaml``, 640 px), and prints seconds per step, images per second
   and peak GPU memory (``torch.cuda.max_memory_allocated``, MiB) of each;
3. predicts the test split with each trained run (test mask AP50 after these few steps only
   proves the CUDA path end to end; it is not a learning figure);
4. runs ``benchmarks/infer_fps.py --device cuda --sizes 550`` (YOLACT++ vs Mask R-CNN).

Prints one table and, with ``--json``, writes the figures. Sized for ≤ 8 min on an H100-class
GPU at the defaults (``--steps 200``). Exits 2 with one line when no CUDA device is present.

    .venv/bin/python benchmarks/gpu_check.py --work /tmp/gpu --json gpu_check.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

PAPER_PRESETS = {
    "maskrcnn": "configs/train/maskrcnn.yaml",
    "yolact": "configs/train/yolact_plus_r50.yaml",
    "adaptis": "configs/train/adaptis_r50.yaml",
}
"""Model → its paper preset (the seeds' backbones and input sizes)."""


def train_one(model: str, data: Path, out: Path, steps: int, batch: int | None) -> dict:
    """Train ``model``'s paper preset ``steps`` steps on CUDA with AMP; its speed and memory."""
    import torch

    from clutterkit.config import load_config
    from clutterkit.train.engine import run_training, train_config_class
    from clutterkit.train.predict import predict_run

    sets = [f"max_steps={steps}", "device=cuda", "amp=true", "val_every=0", f"ckpt_every={steps}",
            f"log_every={max(steps // 10, 1)}", "warmup_steps=20"]
    if batch is not None:
        sets.append(f"batch_size={batch}")
    cfg = load_config(train_config_class(model), REPO / PAPER_PRESETS[model], sets)
    torch.cuda.reset_peak_memory_stats()
    started = time.perf_counter()
    summary = run_training(model, data, out, cfg, overwrite=out.exists(), progress=False)
    seconds = time.perf_counter() - started
    train_peak = torch.cuda.max_memory_allocated() / 2**20
    pred = out.parent / f"{out.name}_pred"
    result = predict_run(out, data, "test", pred, checkpoint="last", device="cuda",
                         overwrite=pred.exists(), ap=True)
    return {"model": model, "preset": PAPER_PRESETS[model], "steps": steps,
            "batch": cfg.batch_size, "input_size": cfg.input_size, "train_s": seconds,
            "s_per_step": seconds / steps, "images_per_s": steps * cfg.batch_size / seconds,
            "final_loss": summary["loss"], "train_peak_mib": train_peak,
            "test_mask_AP50": result["metrics"]["segm"]["AP50"],
            "infer_ms": result["timing"]["mean_ms"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="folder for data and runs")
    parser.add_argument("--steps", type=int, default=200, help="training steps per model")
    parser.add_argument("--num", type=int, default=120, help="cucumber piles to generate")
    parser.add_argument("--batch", type=int, default=None,
                        help="batch size for every model (default: each preset's)")
    parser.add_argument("--models", nargs="+", default=list(PAPER_PRESETS),
                        choices=list(PAPER_PRESETS))
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    import torch

    if not torch.cuda.is_available():
        print("error: no CUDA device (torch.cuda.is_available() is False)", file=sys.stderr)
        sys.exit(2)
    name = torch.cuda.get_device_name(0)
    data = args.work / "cucumbers"
    if not (data / "dataset.json").is_file():
        subprocess.run([sys.executable, "-m", "clutterkit.cli", "synth", "cucumbers", "--out",
                        str(data), "--num", str(args.num), "--seed", "0", "--workers", "8",
                        "--quiet"], check=True, cwd=REPO)
    print(f"GPU check on {name}, torch {torch.__version__}, CUDA {torch.version.cuda}: "
          f"{args.steps} AMP steps per paper preset on {args.num} cucumber piles\n", flush=True)
    print(f"{'model':<9} {'batch':>5} {'size':>5} {'s/step':>7} {'img/s':>7} "
          f"{'peak MiB':>9} {'loss':>7} {'AP50':>6} {'ms/img':>7}", flush=True)
    rows = []
    for model in args.models:
        r = train_one(model, data, args.work / "runs" / model, args.steps, args.batch)
        rows.append(r)
        print(f"{model:<9} {r['batch']:>5} {r['input_size']:>5} {r['s_per_step']:>7.3f} "
              f"{r['images_per_s']:>7.1f} {r['train_peak_mib']:>9.0f} {r['final_loss']:>7.3f} "
              f"{r['test_mask_AP50']:>6.3f} {r['infer_ms']:>7.1f}", flush=True)
    fps_json = args.work / "infer_fps.json"
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "infer_fps.py"), "--device",
                    "cuda", "--sizes", "550", "--iters", "50", "--warmup", "5", "--json",
                    str(fps_json)], check=True, cwd=REPO)
    if args.json:
        args.json.write_text(json.dumps({"device": name, "torch": torch.__version__,
                                         "train": rows,
                                         "infer_fps": json.loads(fps_json.read_text())},
                                        indent=1) + "\n")


if __name__ == "__main__":
    main()
