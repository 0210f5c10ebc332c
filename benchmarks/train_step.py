"""Training-step benchmark: data-wait share of our engine, and our step vs a bare torchvision loop.

Both loops train the same Mask R-CNN (same seed, same initial weights) on the same batches in
one run: first the bare loop (batches prepared in memory beforehand, then forward, backward,
clip, SGD step), then :func:`clutterkit.train.engine.fit` with its DataLoader workers. Per
step we report the engine's wait for data (``data_time``) as a share of its step time, and
the ratio of the two mean step times. The first ``--skip`` steps of each loop are warm-up and
not counted. Targets (issue 5): data wait < 5 %, ours ≤ 1.05× bare.

    python benchmarks/train_step.py                    # tiny.yaml model, synthetic set, CPU
    python benchmarks/train_step.py --data D --device cuda --amp --size 448 --batch 4 \
        --config configs/train/maskrcnn_thesis.yaml --backbone resnet50

Without ``--data`` a small dataset of coloured shapes on noise is written to a temp folder.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]


def synthetic_dataset(root: Path, num: int, size: int) -> Path:
    """Write ``num`` train + 2 val images of ``size`` px: noise and 2–5 coloured shapes."""
    import cv2

    from clutterkit.dataset import (
        Instance,
        Sample,
        make_manifest,
        write_annotations,
        write_sample,
    )

    cats = [{"id": 1, "name": "box", "supercategory": "shape", "isthing": 1},
            {"id": 2, "name": "disc", "supercategory": "shape", "isthing": 1}]
    parts = []
    for index in range(num + 2):
        rng = np.random.default_rng([0, index])
        image = rng.integers(0, 60, (size, size, 3)).astype(np.uint8)
        taken = np.zeros((size, size), bool)
        instances = []
        for _ in range(int(rng.integers(2, 6))):
            mask = np.zeros((size, size), np.uint8)
            cat = int(rng.integers(1, 3))
            cx, cy = (int(v) for v in rng.integers(size // 5, size - size // 5, 2))
            w, h = (int(v) for v in rng.integers(size // 16, size // 6, 2))
            if cat == 1:
                cv2.rectangle(mask, (cx - w, cy - h), (cx + w, cy + h), 1, -1)
            else:
                cv2.ellipse(mask, (cx, cy), (w, h), 0, 0, 360, 1, -1)
            visible = mask.astype(bool) & ~taken
            if visible.sum() < 20:
                continue
            taken |= visible
            image[visible] = (230, 40, 40) if cat == 1 else (40, 200, 230)
            instances.append(Instance(category_id=cat, visible=visible))
        split = "train" if index < num else "val"
        parts.append(write_sample(root, index, split, Sample(image=image, instances=instances)))
    manifest = make_manifest("bench-shapes", None, 0, cats, {"train": num, "val": 2})
    write_annotations(root, manifest, parts)
    return root


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="dataset folder (default: synthetic)")
    parser.add_argument("--config", type=Path, default=REPO / "configs/train/tiny.yaml",
                        help="training config the model and schedule come from")
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--skip", type=int, default=2, help="warm-up steps not counted")
    parser.add_argument("--size", type=int, default=128, help="input side in pixels")
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--backbone", default="resnet18")
    parser.add_argument("--amp", action="store_true", help="float16 autocast (CUDA only)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0 = default)")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    from clutterkit.config import load_config
    from clutterkit.train.data import SegmentationDataset
    from clutterkit.train.engine import (
        StepBatchSampler,
        fit,
        read_log,
        to_device,
        train_config_class,
    )
    from clutterkit.train.models import BUILDERS

    tmp = Path(tempfile.mkdtemp(prefix="clutterkit-bench-"))
    data = args.data or synthetic_dataset(tmp / "data", 16, max(args.size, 96))
    sets = [f"max_steps={args.steps}", f"batch_size={args.batch}", f"workers={args.workers}",
            "lr=0.01", "warmup_steps=0", f"input_size={args.size}", "log_every=1", "val_every=0",
            f"ckpt_every={10**9}", f"device={args.device}", f"amp={str(args.amp).lower()}",
            f"model.backbone={args.backbone}"]
    cfg = load_config(train_config_class("maskrcnn"), args.config, sets)
    device = torch.device(args.device)
    amp = args.amp and device.type == "cuda"
    train = SegmentationDataset(data, "train", input_size=args.size)

    # --- bare torchvision loop on the same batches, prepared in memory first
    sampler = StepBatchSampler(len(train), args.batch, seed=cfg.seed, start_step=0,
                               max_steps=args.steps)
    batches = [([train[i]["image"] for _, i in keys], [train[i]["target"] for _, i in keys])
               for keys in sampler]
    torch.manual_seed(cfg.seed)
    model = BUILDERS["maskrcnn"](train.num_classes, train.channels, cfg.model).to(device)
    optimizer = torch.optim.SGD(model.parameters(), lr=cfg.lr, momentum=cfg.momentum,
                                weight_decay=cfg.weight_decay)
    scaler = torch.amp.GradScaler("cuda", enabled=amp)
    bare = []
    model.train()
    for images, targets in batches:
        start = time.perf_counter()
        images, targets = to_device(images, targets, device)
        with torch.autocast(device.type, dtype=torch.float16, enabled=amp):
            loss = sum(model(images, targets).values())
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.unscale_(optimizer)
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip_grad_norm)
        scaler.step(optimizer)
        scaler.update()
        if device.type == "cuda":
            torch.cuda.synchronize()
        bare.append(time.perf_counter() - start)
    del model, optimizer

    # --- our engine (DataLoader workers, logging, per-step seeding, scheduler)
    torch.manual_seed(cfg.seed)
    model = BUILDERS["maskrcnn"](train.num_classes, train.channels, cfg.model)
    fit(model, train, None, cfg, tmp / "run")
    log = [r for r in read_log(tmp / "run" / "log.jsonl") if r["kind"] == "train"]
    ours = [r["step_time"] for r in log][args.skip:]
    wait = [r["data_time"] for r in log][args.skip:]
    bare = bare[args.skip:]

    name = torch.cuda.get_device_name(0) if device.type == "cuda" else "cpu"
    figures = {
        "device": name, "amp": amp, "input_size": args.size, "batch": args.batch,
        "workers": args.workers, "backbone": args.backbone, "steps_counted": len(ours),
        "threads": torch.get_num_threads(),
        "ours_step_ms": 1000 * statistics.mean(ours), "bare_step_ms": 1000 * statistics.mean(bare),
        "ours_over_bare": statistics.mean(ours) / statistics.mean(bare),
        "ours_median_over_bare_median": statistics.median(ours) / statistics.median(bare),
        "data_wait_share": sum(wait) / sum(ours), "ours_it_s": len(ours) / sum(ours),
        "bare_it_s": len(bare) / sum(bare),
    }
    print(f"device {name} (amp {amp}), input {args.size}², batch {args.batch}, "
          f"workers {args.workers}, {args.backbone}, {len(ours)} steps counted")
    print(f"our step    {figures['ours_step_ms']:.1f} ms  ({figures['ours_it_s']:.2f} it/s)")
    print(f"bare step   {figures['bare_step_ms']:.1f} ms  ({figures['bare_it_s']:.2f} it/s)")
    print(f"ours / bare {figures['ours_over_bare']:.3f} (mean), "
          f"{figures['ours_median_over_bare_median']:.3f} (median)   target ≤ 1.05")
    print(f"data wait   {100 * figures['data_wait_share']:.2f} % of our step time   target < 5 %")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
