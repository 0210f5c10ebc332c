"""Inference speed: YOLACT++ vs Mask R-CNN, measured side by side in one run.

Both models use a ResNet-50-FPN (random weights: nothing is downloaded), the same square input
(``--sizes``, default 320 and 550) and batch 1; each timed call is ``model([image])`` in eval
mode under ``torch.no_grad`` and includes the model's own post-processing (NMS, mask assembly
or pasting, upsampling to the input size). Warm-up calls are not timed. The models are run in
round-robin order, one call each per round, so load from other processes on a shared machine
hits all of them alike.

Reported per model: mean, median and p90 milliseconds, FPS (1000 / mean), detections per image
(random weights put every model at its cap, ``--detections``, 100 by default, so
post-processing does its full work; Mask R-CNN's mask head runs once per detection, so a
lower cap, as a trained model on a sparse scene gives, narrows the gap), and two FPS ratios
at the same input size and backbone: YOLACT++ without DCN (the CPU preset,
``configs/train/yolact_tiny.yaml``) / Mask R-CNN (issue 15's target ≥ 3×), and the full
YOLACT++ (DCN on, the paper preset) / Mask R-CNN. The seed (``000_ab76e0d81fdef510.txt``,
Table 2) measured 11.62 vs 3.06 FPS = 3.8× on a GTX 1650 Ti. Also the cost of each YOLACT++
part: the same model with DCN off and with re-scoring off.

    .venv/bin/python benchmarks/infer_fps.py --sizes 320 550 --detections 100 20 --iters 5
    .venv/bin/python benchmarks/infer_fps.py --device cuda --sizes 550 --iters 50

``--onnx`` adds onnxruntime against torch eager (needs ``pip install 'clutterkit[onnx]'``):
the same model (YOLACT++ without DCN and Mask R-CNN as above, and GR-ConvNet tiny on 4-channel
RGB-D), exported with :mod:`clutterkit.train.onnx_export` (what ``clutterkit export onnx``
writes), the same input, both on the CPU at ``--threads`` threads (onnxruntime's intra-op
pool set to the same count), timed round-robin. Reported per model: ms per image for each
and the ratio torch ms / onnxruntime ms (> 1: onnxruntime is faster), with the detection
counts of both (they must agree: the same graph). ``--onnx-only`` skips the first table.

    .venv/bin/python benchmarks/infer_fps.py --sizes 128 --backbone resnet18 --onnx-only

``--json FILE`` also writes the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from machine import cpu_name

from clutterkit.train.models import maskrcnn
from clutterkit.train.models.yolact import YolactConfig, build_yolact


def synthetic_image(size: int, seed: int = 0) -> torch.Tensor:
    """A float 3×size×size image in [0, 1]: noise with a few bright rectangles."""
    rng = np.random.default_rng(seed)
    image = rng.uniform(0.0, 0.4, (3, size, size)).astype(np.float32)
    for _ in range(6):
        x, y = rng.integers(0, size * 3 // 4, 2)
        w, h = rng.integers(size // 12, size // 4, 2)
        image[:, y:y + h, x:x + w] = rng.uniform(0.5, 1.0, (3, 1, 1))
    return torch.from_numpy(image)


def build_models(size: int, num_classes: int, backbone: str,
                 detections: int) -> dict[str, torch.nn.Module]:
    """The compared models, eval mode: YOLACT++ (full, DCN off, re-scoring off), Mask R-CNN;
    each returns at most ``detections`` detections per image."""
    anchors = tuple(s * size / 550 for s in (24.0, 48.0, 96.0, 192.0, 384.0))
    base = dict(backbone=backbone, input_size=size, anchor_sizes=anchors,
                max_detections=detections)
    models = {
        "yolact++": build_yolact(num_classes, 3, YolactConfig(**base)),
        "yolact++ no DCN": build_yolact(num_classes, 3, YolactConfig(**base, dcn=False)),
        "yolact++ no re-scoring": build_yolact(num_classes, 3,
                                               YolactConfig(**base, rescoring=False)),
        "mask r-cnn": maskrcnn.build(num_classes, 3, {"backbone": backbone,
                                                      "box_detections_per_img": detections}),
    }
    for model in models.values():
        model.eval()
    return models


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def run(size: int, iters: int, warmup: int, num_classes: int, backbone: str,
        device: torch.device, detections: int) -> dict:
    """Time every model at ``size``²; returns {name: {mean_ms, p50_ms, p90_ms, fps,
    detections, params_M}}."""
    torch.manual_seed(0)
    models = {k: m.to(device)
              for k, m in build_models(size, num_classes, backbone, detections).items()}
    image = synthetic_image(size).to(device)
    times: dict[str, list[float]] = {k: [] for k in models}
    detections: dict[str, list[int]] = {k: [] for k in models}

    def call(model):
        out = model([image])
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return out

    with torch.no_grad():
        for _ in range(warmup):
            for model in models.values():
                call(model)
        for _ in range(iters):
            for name, model in models.items():
                start = time.perf_counter()
                out = call(model)
                times[name].append((time.perf_counter() - start) * 1000.0)
                detections[name].append(len(out[0]["scores"]))
    return {name: {"mean_ms": float(np.mean(t)), "p50_ms": percentile(t, 50),
                   "p90_ms": percentile(t, 90),
                   "fps": 1000.0 / float(np.mean(t)),
                   "detections": float(np.mean(detections[name])),
                   "params_M": sum(p.numel() for p in models[name].parameters()) / 1e6}
            for name, t in times.items()}


def onnx_models(size: int, num_classes: int, backbone: str,
                detections: int) -> dict[str, tuple[str, torch.nn.Module]]:
    """The models onnxruntime runs against torch: name → (model kind, eval-mode model)."""
    from clutterkit.train.models import grconvnet

    models = build_models(size, num_classes, backbone, detections)
    return {"yolact++ no DCN": ("yolact", models["yolact++ no DCN"]),
            "mask r-cnn": ("maskrcnn", models["mask r-cnn"]),
            "gr-convnet tiny (rgbd)": ("grconvnet",
                                       grconvnet.build(1, "rgbd", {"channels": 16}).eval())}


def run_onnx(size: int, iters: int, warmup: int, num_classes: int, backbone: str,
             detections: int, threads: int) -> dict:
    """torch eager vs onnxruntime (CPU) on the same models and ``size``² input; returns
    {name: {torch_ms, onnx_ms, torch_p50_ms, onnx_p50_ms, ratio, torch_dets, onnx_dets}}."""
    import onnxruntime as ort

    from clutterkit.train.onnx_export import export_graph, graph_of

    torch.manual_seed(0)
    rgb = synthetic_image(size)
    depth = rgb.mean(0, keepdim=True)
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.log_severity_level = 3
    runners = {}
    for name, (kind, model) in onnx_models(size, num_classes, backbone, detections).items():
        image = torch.cat([rgb, depth]) if kind == "grconvnet" else rgb
        graph, outputs = graph_of(kind, model)
        session = ort.InferenceSession(export_graph(graph, outputs, image[None]), options,
                                       providers=["CPUExecutionProvider"])
        runners[name] = (model, session, image, outputs[0])
    times = {name: {"torch": [], "onnx": []} for name in runners}
    counts = {name: {"torch": 0, "onnx": 0} for name in runners}
    with torch.no_grad():
        for step in range(warmup + iters):
            for name, (model, session, image, first) in runners.items():
                start = time.perf_counter()
                out = model([image])[0]
                middle = time.perf_counter()
                got = session.run(None, {"image": image[None].numpy()})
                end = time.perf_counter()
                if step >= warmup:
                    times[name]["torch"].append((middle - start) * 1000.0)
                    times[name]["onnx"].append((end - middle) * 1000.0)
                    counts[name]["torch"] = len(out[first]) if first == "boxes" else 1
                    counts[name]["onnx"] = len(got[0]) if first == "boxes" else 1
    report = {}
    for name, t in times.items():
        torch_ms, onnx_ms = float(np.mean(t["torch"])), float(np.mean(t["onnx"]))
        report[name] = {"torch_ms": torch_ms, "onnx_ms": onnx_ms,
                        "torch_p50_ms": percentile(t["torch"], 50),
                        "onnx_p50_ms": percentile(t["onnx"], 50), "ratio": torch_ms / onnx_ms,
                        "torch_dets": counts[name]["torch"], "onnx_dets": counts[name]["onnx"]}
    return report


def print_onnx(size: int, figures: dict) -> None:
    """The torch-vs-onnxruntime table of one size."""
    print(f"\n{size}×{size}: torch eager vs onnxruntime, same model and input, batch 1")
    print(f"  {'model':<24} {'torch ms':>9} {'ort ms':>9} {'torch p50':>10} {'ort p50':>9} "
          f"{'torch/ort':>10} {'dets':>9}")
    for name, f in figures.items():
        print(f"  {name:<24} {f['torch_ms']:>9.1f} {f['onnx_ms']:>9.1f} {f['torch_p50_ms']:>10.1f} "
              f"{f['onnx_p50_ms']:>9.1f} {f['ratio']:>9.2f}× "
              f"{f['torch_dets']:>4}/{f['onnx_dets']:<4}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[320, 550],
                        help="square input sides in pixels")
    parser.add_argument("--iters", type=int, default=10, help="timed calls per model and size")
    parser.add_argument("--warmup", type=int, default=2, help="untimed calls per model first")
    parser.add_argument("--classes", type=int, default=5,
                        help="classes including background (5 = the plant set's 4 things)")
    parser.add_argument("--backbone", default="resnet50", choices=["resnet50", "resnet101",
                                                                   "resnet18"])
    parser.add_argument("--detections", type=int, nargs="+", default=[100],
                        help="detection caps of every model, one table each (Mask R-CNN's "
                        "mask head cost grows with it, YOLACT's mask assembly hardly does)")
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads (1 is steadier on a shared machine)")
    parser.add_argument("--onnx", action="store_true", help="also time onnxruntime against "
                        "torch eager on the same models (needs clutterkit[onnx]; CPU)")
    parser.add_argument("--onnx-only", action="store_true", help="only the onnxruntime table")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    if args.onnx_only:
        args.onnx = True
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    where = (torch.cuda.get_device_name(device) if device.type == "cuda"
             else f"{cpu_name()} CPU, {args.threads} threads")
    print(f"YOLACT++ vs Mask R-CNN inference, {args.backbone}-FPN, batch 1, random weights, "
          f"{args.classes} classes, {args.iters} timed calls after {args.warmup} warm-up, "
          f"on {where} (torch {torch.__version__})")
    report = {"device": where, "backbone": args.backbone, "iters": args.iters, "runs": [],
              "onnx": []}
    for size, cap in [(size, cap) for size in args.sizes for cap in args.detections]:
        if args.onnx_only:
            break
        figures = run(size, args.iters, args.warmup, args.classes, args.backbone, device, cap)
        yolact, rcnn = figures["yolact++"], figures["mask r-cnn"]
        ratio = figures["yolact++ no DCN"]["fps"] / rcnn["fps"]
        ratio_dcn = yolact["fps"] / rcnn["fps"]
        dcn_cost = yolact["mean_ms"] - figures["yolact++ no DCN"]["mean_ms"]
        rescoring_cost = yolact["mean_ms"] - figures["yolact++ no re-scoring"]["mean_ms"]
        print(f"\n{size}×{size}, ≤ {cap} detections")
        print(f"  {'model':<24} {'params':>8} {'mean ms':>9} {'p50 ms':>9} {'p90 ms':>9} "
              f"{'FPS':>7} {'dets':>5}")
        for name, f in figures.items():
            print(f"  {name:<24} {f['params_M']:>7.2f}M {f['mean_ms']:>9.1f} {f['p50_ms']:>9.1f} "
                  f"{f['p90_ms']:>9.1f} {f['fps']:>7.2f} {f['detections']:>5.0f}")
        print(f"  FPS ratio YOLACT++ no DCN (CPU preset) / Mask R-CNN: {ratio:.2f}× "
              f"(target ≥ 3×; same {size}² input, {args.backbone}-FPN)")
        print(f"  FPS ratio YOLACT++ with DCN (paper preset) / Mask R-CNN: {ratio_dcn:.2f}× "
              "(seed 3.8× on a GPU)")
        print(f"  DCN costs {dcn_cost:+.1f} ms ({dcn_cost / yolact['mean_ms']:+.0%} of YOLACT++); "
              f"re-scoring costs {rescoring_cost:+.1f} ms "
              f"({rescoring_cost / yolact['mean_ms']:+.0%})")
        report["runs"].append({"size": size, "max_detections": cap, "models": figures,
                               "fps_ratio_no_dcn": ratio, "fps_ratio_dcn": ratio_dcn,
                               "dcn_cost_ms": dcn_cost,
                               "rescoring_cost_ms": rescoring_cost})
    if args.onnx:
        import onnxruntime

        print(f"\nonnxruntime {onnxruntime.__version__} (CPUExecutionProvider, "
              f"{args.threads} intra-op threads) vs torch {torch.__version__} eager, "
              f"{args.backbone}-FPN detectors, ≤ {args.detections[0]} detections")
        for size in args.sizes:
            figures = run_onnx(size, args.iters, args.warmup, args.classes, args.backbone,
                               args.detections[0], args.threads)
            print_onnx(size, figures)
            report["onnx"].append({"size": size, "max_detections": args.detections[0],
                                   "models": figures})
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
