"""``clutterkit export yolo`` and ``clutterkit export labelme``: a dataset in other tools'
layouts (issue 29). The work is :mod:`clutterkit.synth.export` (check → claim → write); this
module imports only typer and the shared options, so registering it stays cheap."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import typer

from clutterkit.errors import handle_user_errors
from clutterkit.options import OVERWRITE, QUIET, out_option

ExportInput = Literal["rgb", "fused", "depth"]
"""The images ``export yolo --input`` carries (``synth/export.py``'s ``EXPORT_INPUTS``)."""

DATASET = typer.Argument(..., metavar="DATASET", help="Dataset folder.")


@handle_user_errors
def yolo_command(
    dataset: Path = DATASET,
    out: Path = out_option("Folder to write the ultralytics YOLO segmentation set into."),
    input_kind: ExportInput = typer.Option("rgb", "--input", help="Images to export: rgb "
                                           "(images/), fused (fused/) or depth (depth/, "
                                           "written as 8-bit PNGs: per image, valid readings "
                                           "min..max → 1..255, 0 = no reading)."),
    copy: bool = typer.Option(False, "--copy", help="Copy the images (default: symlinks to "
                              "the dataset's files, absolute paths)."),
    overwrite: bool = OVERWRITE,
    quiet: bool = QUIET,
) -> None:
    """The dataset as an ultralytics YOLO segmentation set: images/{split}/, labels/{split}/
    (class index, then the polygon normalised to [0, 1]; holes are filled, parts joined),
    data.yaml. Train it: yolo segment train data=OUT/data.yaml model=yolo11n-seg.yaml"""
    from clutterkit.synth.export import export_yolo  # start-up: defers numpy, cv2, pycocotools

    counts = export_yolo(dataset, out, input_kind=input_kind, copy=copy, overwrite=overwrite,
                         progress=not quiet)
    typer.echo(counts.line)


@handle_user_errors
def labelme_command(
    dataset: Path = DATASET,
    out: Path = out_option("Folder to write the LabelMe files (and their images) into."),
    split: str | None = typer.Option(None, "--split", help="Export one split (train, val or "
                                     "test; default: every split)."),
    link: bool = typer.Option(False, "--link", help="Symlink the images instead of copying "
                              "them (the folder is then not self-contained)."),
    overwrite: bool = OVERWRITE,
    quiet: bool = QUIET,
) -> None:
    """One LabelMe JSON per image, beside its image: each instance's parts as polygons
    sharing its group_id (holes are filled). Open with `labelme OUT`; read back with
    `clutterkit synth plants --source labelme:OUT`."""
    from clutterkit.synth.export import (  # start-up: defers numpy, cv2, pycocotools
        export_labelme,
    )

    counts = export_labelme(dataset, out, split=split, link=link, overwrite=overwrite,
                            progress=not quiet)
    typer.echo(counts.line)


def register_export(export_app: typer.Typer) -> None:
    """Add the dataset exports (``yolo``, ``labelme``) to the ``clutterkit export`` group."""
    export_app.command("yolo")(yolo_command)
    export_app.command("labelme")(labelme_command)
