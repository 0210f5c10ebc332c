"""``clutterkit export onnx``: a trained run as an ONNX file (issue 29). The work is
:mod:`clutterkit.train.onnx_export` (check → claim → write); this module imports only typer
and the shared options, so registering it stays cheap (no torch, no onnx)."""

from __future__ import annotations

from pathlib import Path

import typer

from clutterkit.errors import handle_user_errors
from clutterkit.options import OVERWRITE, QUIET, out_option


@handle_user_errors
def onnx_command(
    run: Path = typer.Argument(..., metavar="RUN", help="Run folder written by `clutterkit "
                               "train` (maskrcnn, yolact without DCN, grconvnet)."),
    out: Path = out_option("ONNX file to write (M.onnx)."),
    checkpoint: str = typer.Option("auto", "--checkpoint", help="best|last|auto|FILE (auto = "
                                   "best when present, else last)."),
    input_size: int | None = typer.Option(
        None, "--input-size", min=0, help="Square side in pixels that `clutterkit predict "
        "M.onnx` resizes images to before the graph, recorded in the file's metadata "
        "(default: the run's input_size; 0 = images at their stored size; GR-ConvNet always "
        "takes whole images). The graph itself takes any H × W."),
    overwrite: bool = OVERWRITE,
    quiet: bool = QUIET,
) -> None:
    """The run's model as one ONNX graph for onnxruntime and other runtimes: input image
    float32 (1, C, H, W) in [0, 1] (normalised inside the graph), outputs boxes, labels,
    scores, masks (GR-ConvNet: its quality, cos, sin, width maps); the input spec (channels,
    mean, std, size) and the category list in its metadata. Run it with `clutterkit predict M.onnx --data D
    --out P`. Needs `pip install 'clutterkit[onnx]'`."""
    # start-up: defers numpy, torch, torchvision, onnx
    from clutterkit.train.onnx_export import export_run

    summary = export_run(run, out, checkpoint=checkpoint, input_size=input_size,
                         overwrite=overwrite, progress=not quiet)
    size = summary["input_size"]
    fed = f"{size}×{size} px" if size else "stored size"
    typer.echo(f"exported {summary['model']} (step {summary['step']}) to {summary['out']}: "
               f"{summary['bytes'] / 2**20:.1f} MiB, opset {summary['opset']}, images fed at "
               f"{fed}; run it with `clutterkit predict {summary['out']} --data D --out P`")


def register_export(export_app: typer.Typer) -> None:
    """Add ``clutterkit export onnx`` to the ``clutterkit export`` group."""
    export_app.command("onnx")(onnx_command)
