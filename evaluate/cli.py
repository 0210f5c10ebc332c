"""``clutterkit evaluate``: metrics and reports (registered on the root app by ``register``).

Four documented forms::

    clutterkit evaluate P --data D [--split test] --out E        # all metrics that apply
    clutterkit evaluate compare E1 E2 ... --names A,B,... --out E  # side by side
    clutterkit evaluate run R --out E                            # training curves
    clutterkit evaluate show P --data D --out panel.png          # predictions beside the GT

``evaluate`` is a command group with the subcommands ``predictions``, ``compare``, ``run``
and ``show``; a first word that is none of them is taken as the prediction folder, i.e.
``clutterkit evaluate P ...`` is ``clutterkit evaluate predictions P ...`` (a prediction
folder literally named like a subcommand needs the long form or a path such as ``./run``).

Why a click group class and not plain typer: click parses a group's own parameters before
it looks up the subcommand, so a group cannot take ``P`` as an argument and still offer
``compare``/``run``/``show``. :class:`EvaluateGroup` uses click's documented extension
point for a default command, ``resolve_command``, and leaves the arguments as typed.

Every writing command checks its inputs and claims its output through
:mod:`clutterkit.outdir` (kind ``evaluation``) before any work: an ``--out`` that is, or
holds, the predictions, the dataset, the run or a compared evaluation is refused, and
``--overwrite`` replaces only an evaluation folder holding nothing but what an evaluation
wrote.
"""

from __future__ import annotations

from pathlib import Path

import typer
from typer.core import TyperGroup

from clutterkit import options
from clutterkit.errors import UserError, handle_user_errors
from clutterkit.outdir import atomic_write_bytes, claim_file
from clutterkit.progress import ProgressBar


class EvaluateGroup(TyperGroup):
    """A group whose first argument may be a prediction folder instead of a subcommand."""

    def resolve_command(self, ctx, args: list[str]):
        """``(name, command, args)`` for ``args``: a subcommand named by ``args[0]``, else
        ``predictions`` with every argument (``evaluate P --data D`` = ``evaluate
        predictions P --data D``)."""
        if args and args[0] in self.commands:
            return super().resolve_command(ctx, args)
        return "predictions", self.commands["predictions"], args


evaluate_app = typer.Typer(
    name="evaluate", cls=EvaluateGroup, no_args_is_help=True, add_completion=False,
    context_settings={"ignore_unknown_options": True},
    help="Score predictions the way the source works do (metrics.json, report.md, report.html). "
         "`clutterkit evaluate P --data D --out E` is short for `evaluate predictions P ...`.")


@evaluate_app.command("predictions")
@handle_user_errors
def predictions_command(
    pred_dir: Path = typer.Argument(..., metavar="P", help="Prediction folder P from "
                                    "`clutterkit predict` "
                                    "(results.json, panoptic/, panoptic.json, timing.json)."),
    data: Path = options.data_option("Dataset folder D the predictions are for."),
    out: Path = options.out_option("Evaluation folder E to write."),
    split: str = typer.Option("test", "--split", help="Dataset split: train, val or test."),
    grasps: Path | None = typer.Option(None, "--grasps", help="Grasps file G/grasps.json (or "
                                       "G) for the rectangle metric grid."),
    run: Path | None = typer.Option(None, "--run", help="Training run R whose config.yaml the "
                                    "report shows."),
    config: Path | None = options.CONFIG,
    sets: list[str] = options.set_option("quality.score_threshold=0.3"),
    overwrite: bool = options.OVERWRITE,
    quiet: bool = options.QUIET,
) -> None:
    """All metrics that apply: AP tables, mask quality, a predictions panel, grab lines, PQ,
    grasps, OoS."""
    from clutterkit.config import load_config  # start-up: defers yaml
    from clutterkit.evaluate.report import (  # start-up: defers numpy, cv2, pycocotools
        STAGES,
        EvaluateConfig,
        check_inputs,
        evaluate_predictions,
    )

    def make_report():
        cfg = load_config(EvaluateConfig, config, sets)
        check_inputs(pred_dir, data, split)
        with ProgressBar("evaluating", len(STAGES), enabled=not quiet) as bar:
            return evaluate_predictions(pred_dir, data, split, cfg, run_dir=run, grasps=grasps,
                                        progress=lambda stage: bar.advance())

    from clutterkit.evaluate.render import report_into  # start-up: defers numpy

    inputs = [p for p in (pred_dir, data, run, grasps) if p is not None]
    report = report_into(out, inputs, overwrite, make_report)
    segm = report.metrics["ap"].get("segm", {}).get("overall", {})
    pq = report.metrics["panoptic"]
    pq_text = (f", PQ(things) {100 * pq['overall']['things']['pq']:.1f}"
               if pq.get("applicable") and pq["overall"]["things"]["pq"] is not None else "")
    ap_text = "-" if segm.get("mean_050") is None else f"{segm['mean_050']:.4f}"
    typer.echo(f"evaluated {report.metrics['inputs']['num_images']} images: mask AP "
               f"{ap_text}{pq_text} → {Path(out) / 'report.html'}")


@evaluate_app.command("compare")
@handle_user_errors
def compare_command(
    dirs: list[Path] = typer.Argument(..., metavar="E1 E2 ...", help="Evaluation folders "
                                      "(metrics.json)."),
    out: Path = options.out_option("Folder to write the comparison to."),
    names: str | None = typer.Option(None, "--names", help="Comma-separated row names, one per "
                                     "folder, e.g. YRGBD,YRGB,MRGBD,MRGB."),
    overwrite: bool = options.OVERWRITE,
) -> None:
    """Several evaluations side by side, in the seeds' table layouts."""
    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.evaluate.compare import compare_evaluations
    from clutterkit.evaluate.render import report_into  # start-up: defers numpy

    labels = [n.strip() for n in names.split(",")] if names else None
    report_into(out, list(dirs), overwrite, lambda: compare_evaluations(dirs, labels))
    typer.echo(f"compared {len(dirs)} evaluations → {Path(out) / 'report.html'}")


@evaluate_app.command("run")
@handle_user_errors
def run_command(
    run_dir: Path = typer.Argument(..., metavar="R", help="Training run folder R (log.jsonl, "
                                   "config.yaml)."),
    out: Path = options.out_option("Folder to write the report to."),
    overwrite: bool = options.OVERWRITE,
) -> None:
    """Training curves (val mask AP and losses against iteration, seed 000 Fig. 7a)."""
    from clutterkit.evaluate.render import report_into  # start-up: defers numpy

    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.evaluate.training import training_report

    report = report_into(out, [run_dir], overwrite, lambda: training_report(run_dir))
    typer.echo(f"{report.metrics['curves']['num_records']} log records → "
               f"{Path(out) / 'report.html'}")


@evaluate_app.command("show")
@handle_user_errors
def show_command(
    pred_dir: Path = typer.Argument(..., metavar="P", help="Prediction folder P "
                                    "(results.json)."),
    data: Path = options.data_option("Dataset folder D the predictions are for."),
    out: Path = options.out_option("PNG file to write, e.g. panel.png."),
    split: str = typer.Option("test", "--split", help="Dataset split: train, val or test."),
    num: int = typer.Option(3, "--num", "-n", min=1, max=12, help="Images to show, spread "
                            "over the ranking by mean mask IoU (3: best, median, worst)."),
    score_threshold: float = typer.Option(0.5, "--score-threshold", min=0.0, max=1.0,
                                          help="Draw predictions scoring at least this."),
    dpi: int = typer.Option(100, "--dpi", min=10, max=600, help="Resolution of the PNG."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out "
                                   "file (never one inside a dataset or another output)."),
) -> None:
    """Predicted masks and scores beside the GT for a few images (a PNG)."""
    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.evaluate.panel import draw_panel, image_mean_iou, pick_images

    # start-up: defers numpy, cv2, pycocotools
    from clutterkit.evaluate.quality import QualityConfig, match_predictions
    from clutterkit.evaluate.report import check_inputs  # start-up: defers numpy, cv2, pycocotools
    from clutterkit.results import read_results  # start-up: defers numpy, cv2, pycocotools

    dataset = check_inputs(pred_dir, data, split)
    gt = dataset.load(split)
    results = read_results(Path(pred_dir) / "results.json", gt, need_masks=True)
    quality = QualityConfig(score_threshold=score_threshold)
    matches = match_predictions(gt, results, quality)
    for record in matches:
        record["matched"] = record["iou"] > quality.match_iou
    picks = pick_images(image_mean_iou(matches), num)
    if not picks:
        raise UserError(f"--split {split}: no image of {data} has GT instances to show")
    path = claim_file(out, overwrite=overwrite, inputs=[pred_dir, data])
    atomic_write_bytes(path, draw_panel(dataset, gt, results, matches, picks,
                                        score_threshold=score_threshold, dpi=dpi))
    shown = ", ".join(f"{p.label} {p.image_id} ({p.mean_iou:.2f})" for p in picks)
    typer.echo(f"panel of {len(picks)} images (mean mask IoU: {shown}) → {path}")


def register(app: typer.Typer) -> None:
    """Add ``clutterkit evaluate`` (with its subcommands) to the root ``clutterkit`` app."""
    app.add_typer(evaluate_app, name="evaluate")
