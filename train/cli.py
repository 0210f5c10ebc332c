"""Commands of clutterkit.train: ``clutterkit train <model>`` and ``clutterkit predict``.

``clutterkit train <model> -d D -o R [-c F] [--set k=v] [--input fused] [--device auto]
[--seed 0] [--resume | --overwrite]`` exists for every model in
:data:`clutterkit.train.models.MODELS`. Under ``torchrun --nproc_per_node=N -m
clutterkit.cli train ...`` the same command trains with DistributedDataParallel.

Precedence of training settings, highest last: the config's defaults, ``--config FILE``,
``--set key=value``, then the typed flags a user gave (``--input``, ``--device``, ``--seed``,
``--workers``), passed on as typed values. A resumed run starts from its own
``R/config.yaml`` and keeps its seed.
"""

from __future__ import annotations

import math
from pathlib import Path

import typer

from clutterkit.errors import UserError, handle_user_errors
from clutterkit.inputs import InputKind
from clutterkit.options import (
    CONFIG,
    DEVICE,
    OVERWRITE,
    QUIET,
    RESUME,
    SEED,
    SET,
    Device,
    data_option,
    out_option,
)
from clutterkit.train.model_list import GRASP_MODELS, MODEL_HELP

train_app = typer.Typer(no_args_is_help=True,
                        help="Train a segmentation model on a clutterkit dataset.")

def _given(ctx: typer.Context, name: str) -> bool:
    """True when the user typed option ``name`` (not its default). By the source's name:
    typer may bring its own copy of click's ``ParameterSource`` enum."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP")


def train_config(model_name: str, *, out: Path, config: Path | None, sets: list[str],
                 flags: dict, resume: bool):
    """The resolved TrainConfig of a ``train`` command (see the module doc for precedence).

    ``flags``: the typed flags the user gave (``input``, ``device``, ``seed``, ``workers``).
    """
    from clutterkit.config import build, load_config, to_dict  # start-up: defers yaml

    # start-up: defers numpy, torch, cv2, pycocotools
    from clutterkit.train.data import input_channels

    # start-up: defers numpy, torch, cv2, pycocotools
    from clutterkit.train.engine import train_config_class

    cls = train_config_class(model_name)
    if "input" in flags:
        input_channels(flags["input"])  # a clear "--input X" error before the config's
    if resume and config is None and (out / "config.yaml").is_file():
        config = out / "config.yaml"  # a resumed run continues with its own config
    cfg = load_config(cls, config, list(sets))
    if resume and "seed" in flags and flags["seed"] != cfg.seed:
        raise UserError(f"--seed {flags['seed']}: the run in {out} was trained with seed "
                        f"{cfg.seed}; a resumed run keeps its seed (drop --seed)")
    if flags:
        cfg = build(cls, {**to_dict(cfg), **flags})
    return cfg


def _train(ctx: typer.Context, model_name: str, *, data: Path, out: Path, config: Path | None,
           sets: list[str], input_kind: str | None, device: str, weights: Path | None,
           seed: int, workers: int | None, resume: bool, overwrite: bool, quiet: bool) -> None:
    # start-up: defers numpy, torch, cv2, pycocotools
    from clutterkit.train.engine import run_training

    flags: dict = {}
    if input_kind is not None:
        flags["input"] = input_kind
    if workers is not None:
        flags["workers"] = workers
    if _given(ctx, "device"):
        flags["device"] = device
    if _given(ctx, "seed"):
        flags["seed"] = seed
    cfg = train_config(model_name, out=out, config=config, sets=sets, flags=flags,
                       resume=resume)
    if weights is not None:
        cfg.model.weights = str(weights)
    summary = run_training(model_name, data, out, cfg, resume=resume, overwrite=overwrite,
                           progress=not quiet)
    best = summary["best_mAP"]
    what = ("rectangle accuracy (IoU > 0.25, angle < 30°)" if model_name in GRASP_MODELS
            else "mask mAP")
    best_text = f", best val {what} {best:.4f}" if best is not None else ""
    skipped = summary["skipped_annotations"]
    skipped_text = ""
    if skipped["train"] or skipped["val"]:
        skipped_text = (f"; skipped {skipped['train'] + skipped['val']} annotations of "
                        f"categories that are not thing categories of the dataset (train "
                        f"{skipped['train']}, val {skipped['val']})")
    typer.echo(f"trained {model_name} for {summary['step']} steps in {summary['seconds']:.0f} s "
               f"on {summary['world_size']} process(es): final loss {summary['loss']:.4f}"
               f"{best_text}{skipped_text}; run: {out}")


def _add_train_command(model_name: str) -> None:
    @handle_user_errors
    def command(
        ctx: typer.Context,
        data: Path = data_option("Dataset folder (train split; val_split for validation)."),
        out: Path = out_option("Run folder to write."),
        config: Path | None = CONFIG,
        set_: list[str] = SET,
        input_kind: InputKind | None = typer.Option(None, "--input", help="Input channels "
                                                    "(default: the config's, rgb)."),
        device: Device = DEVICE,
        weights: Path | None = typer.Option(None, "--weights", help="Start from a torchvision/"
                                            "COCO checkpoint (class heads re-initialised)."),
        seed: int = SEED,
        workers: int | None = typer.Option(None, "--workers", "-j", help="DataLoader "
                                           "processes per training process, 0 = load in the "
                                           "main process (default: the config's, 2)."),
        resume: bool = RESUME,
        overwrite: bool = OVERWRITE,
        quiet: bool = QUIET,
    ) -> None:
        _train(ctx, model_name, data=data, out=out, config=config, sets=set_,
               input_kind=input_kind, device=device, weights=weights, seed=seed,
               workers=workers, resume=resume, overwrite=overwrite, quiet=quiet)

    command.__name__ = f"train_{model_name}"
    command.__doc__ = MODEL_HELP.get(model_name, f"Train {model_name}.")
    train_app.command(model_name, help=command.__doc__)(command)


@handle_user_errors
def predict_command(
    run: Path = typer.Argument(..., help="Run folder written by `clutterkit train`, or an "
                               "ONNX file of `clutterkit export onnx` (M.onnx: run with "
                               "onnxruntime; it holds one checkpoint, so no --checkpoint)."),
    data: Path | None = data_option("Dataset (default: the one the run trained on).",
                                    required=False),
    split: str = typer.Option("test", "--split", help="Split to predict."),
    out: Path = out_option("Prediction folder to write."),
    checkpoint: str = typer.Option("auto", "--checkpoint", help="best|last|auto|FILE (auto = "
                                   "best when present, else last)."),
    score_threshold: float | None = typer.Option(
        None, "--score-threshold", help="Keep detections scoring at least this. "
        "Default: the run's score_threshold, the one its validation scored with (0: every "
        "detection the model returns after its own candidate threshold, e.g. Mask R-CNN's "
        "model.box_score_thresh 0.05), so a model with a non-zero validation AP never predicts "
        "nothing and --ap reproduces the AP that train logged."),
    panoptic_threshold: float | None = typer.Option(None, "--panoptic-threshold",
                                                    help="Score a detection needs to enter "
                                                    "panoptic/ (default: the model's, 0.5; "
                                                    "AdaptIS 0)."),
    device: Device = DEVICE,
    num: int = typer.Option(0, "--num", "-n", "--max-images", help="Predict at most "
                            "this many images, the first by image id (0 = the whole split)."),
    overwrite: bool = OVERWRITE,
    ap: bool = typer.Option(False, "--ap", help="Also print the COCO mask AP table of the "
                            "split (AP per IoU 0.50:0.95 and per class) and the box AP."),
    quiet: bool = QUIET,
) -> None:
    """Predict a split: COCO results.json, panoptic/ + panoptic.json, timing.json. For a
    GR-ConvNet run: grasps.json (top-1 rectangle per labelled instance) and metrics.json
    (the rectangle metric)."""
    from clutterkit.train.grconv import is_grasp_run  # start-up: defers numpy, cv2

    # start-up: defers numpy, torch, cv2, pycocotools
    from clutterkit.train.predict import predict_run

    onnx_file = None
    if run.suffix.lower() == ".onnx":
        if checkpoint != "auto":
            raise UserError(f"--checkpoint {checkpoint}: {run} is an ONNX file, which holds one "
                            "set of weights (export another checkpoint with `clutterkit export "
                            "onnx RUN --checkpoint …`)")
        # start-up: defers numpy, torch, onnxruntime
        from clutterkit.train.onnx_predict import open_onnx

        onnx_file = open_onnx(run, device)
    grasps = onnx_file.task == "grasp" if onnx_file is not None else is_grasp_run(run)
    if grasps:
        _predict_grasps(run, data, split, out, checkpoint, device, num, overwrite, onnx_file)
        return

    for flag, value in (("--score-threshold", score_threshold),
                        ("--panoptic-threshold", panoptic_threshold)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise UserError(f"{flag} {value}: expected a finite number ≥ 0")
    if num < 0:
        raise UserError(f"--num {num}: expected ≥ 0 (0 = the whole split)")
    if onnx_file is not None:
        # start-up: defers numpy, torch, onnxruntime
        from clutterkit.train.onnx_predict import predict_onnx

        summary = predict_onnx(onnx_file, data, split, out, score_threshold=score_threshold,
                               panoptic_threshold=panoptic_threshold, overwrite=overwrite,
                               max_images=num, progress=not quiet, ap=ap)
    else:
        summary = predict_run(run, data, split, out, checkpoint=checkpoint,
                              score_threshold=score_threshold,
                              panoptic_threshold=panoptic_threshold, device=device,
                              overwrite=overwrite, max_images=num, progress=not quiet, ap=ap)
    timing = summary["timing"]
    fps = f"{timing['fps']:.1f} FPS" if timing["fps"] else "no images"
    where = timing["device"] + (f", {timing['runtime']}" if "runtime" in timing else "")
    typer.echo(f"predicted {summary['images']} images, {summary['detections']} detections "
               f"(score ≥ {summary['score_threshold']:g}; {fps} on {where}); "
               f"results: {out / 'results.json'}")
    if ap:
        # start-up: defers numpy, cv2, pycocotools
        from clutterkit.evaluate.coco import format_ap_table

        metrics = summary["metrics"]
        typer.echo(format_ap_table(metrics["segm"]))
        box = metrics["bbox"]
        if box["mAP"] is not None:
            typer.echo(f"bbox AP {box['mAP']:.4f}  AP50 {box['AP50']:.4f}  "
                       f"AP75 {box['AP75']:.4f}")


def _predict_grasps(run: Path, data: Path | None, split: str, out: Path, checkpoint: str,
                    device: str, num: int, overwrite: bool, onnx_file=None) -> None:
    """``clutterkit predict`` of a GR-ConvNet run (:func:`clutterkit.train.grconv.evaluate_run`)
    or of its exported ONNX file ``onnx_file`` (an opened
    :class:`clutterkit.train.onnx_predict.OnnxModelFile`)."""
    from clutterkit.evaluate.grasps import grid_markdown  # start-up: defers numpy, cv2
    from clutterkit.train.grconv import evaluate_run  # start-up: defers numpy, cv2

    if num < 0:
        raise UserError(f"--num {num}: expected ≥ 0 (0 = the whole split)")
    if onnx_file is not None:
        # start-up: defers numpy, torch, onnxruntime
        from clutterkit.train.onnx_predict import evaluate_onnx_grasps

        result = evaluate_onnx_grasps(onnx_file, data, split, max_images=num, out=out,
                                      overwrite=overwrite)
    else:
        result = evaluate_run(run, data, split, checkpoint, device, max_images=num, out=out,
                              overwrite=overwrite)
    accuracy = result["rectangle_accuracy"]
    text = "n/a (no labelled instance)" if accuracy is None else f"{accuracy:.1%}"
    typer.echo(f"rectangle metric (IoU > 0.25, angle < 30°, top-1) on "
               f"{result['grid']['num_instances']} labelled instances of {result['images']} "
               f"{split} images: {text}; predictions: {out / 'grasps.json'}")
    typer.echo(grid_markdown(result["grid"], reference=None))


def register(app: typer.Typer) -> None:
    """Add ``clutterkit train <model>`` (one per model) and ``clutterkit predict``.

    The model names come from :mod:`clutterkit.train.model_list`, not from
    ``clutterkit.train.models`` (which is built from the same table): that imports torch, and
    registering runs for every ``clutterkit`` command (``--help``,
    ``synth plants``…), so it must stay cheap. Keep the two in step.
    """
    for name in MODEL_HELP:
        _add_train_command(name)
    app.add_typer(train_app, name="train")
    app.command("predict")(predict_command)
