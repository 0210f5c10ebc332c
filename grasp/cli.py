"""Commands of clutterkit.grasp (registered on the root app by ``register``).

``clutterkit grasp plants --data D [--split test] [--pred P] --out G`` runs the CIP stem
grasp detector (:mod:`clutterkit.grasp.cip`, seed 002 §3.4) on the masks of the grasping
classes, Target Cutting and Singularized Cutting (as the seed does): on the ground-truth
masks of ``D``'s split, or with ``--pred P`` on a model's masks in ``P/results.json`` (COCO
results: ``image_id``, ``category_id``, ``segmentation`` as compressed RLE, ``score``;
``clutterkit predict`` writes it). ``clutterkit evaluate`` scores the output with the
rectangle metric grid (:mod:`clutterkit.evaluate.grasps`). What it writes, and the check →
claim → write sequence, are :func:`clutterkit.grasp.plants.grasp_plants`'s.
"""

from __future__ import annotations

from pathlib import Path

import typer

from clutterkit import options
from clutterkit.errors import handle_user_errors
from clutterkit.grasp.cip_config import CIPConfig

# the library (numpy, yaml, the mask helpers) is imported in the command: the root CLI imports
# this module to list its commands, and `clutterkit --help` should not pay for it.

grasp_app = typer.Typer(no_args_is_help=True, help="Grasps from masks (plant-cutting stems).")


@grasp_app.command("plants")
@handle_user_errors
def plants_command(
    data: Path = options.data_option("Plant dataset folder."),
    out: Path = options.out_option("Folder for grasps.json, timing.json and config.yaml."),
    split: str = typer.Option("test", "--split", help="Split to run on."),
    pred: Path | None = typer.Option(None, "--pred", help="Predictions folder (results.json); "
                                     "default: the dataset's ground-truth masks."),
    config: Path | None = options.CONFIG,
    set_: list[str] = options.set_option("stem_width_range_px=[2,8]"),
    match_iou: float = typer.Option(0.5, "--match-iou", min=0.0, max=1.0, help="Mask IoU a "
                                    "prediction needs to be matched to a GT cutting (with "
                                    "--pred)."),
    overwrite: bool = options.OVERWRITE,
    quiet: bool = options.QUIET,
) -> None:
    """Detect stem grasps of Target and Singularized cuttings (CIP, seed 002 §3.4)."""
    from clutterkit.config import load_config  # start-up: defers yaml
    from clutterkit.grasp.plants import grasp_plants  # start-up: defers numpy, cv2, pycocotools

    cip_config = load_config(CIPConfig, config, list(set_))
    done = grasp_plants(data, out, split=split, pred=pred, cip_config=cip_config,
                        match_iou=match_iou, overwrite=overwrite, progress=not quiet)
    records, timing = done["records"], done["timing"]
    found = sum(r["rect"] is not None for r in records)
    per_image = "n/a" if timing["ms_per_image"] is None else f"{timing['ms_per_image']:.1f} ms"
    typer.echo(f"grasps: {found}/{len(records)} masks with a grasp on {timing['images']} "
               f"{split} images ({'predicted' if pred else 'GT'} masks), CIP {per_image}/image "
               f"→ {Path(out) / 'grasps.json'}")


def register(app: typer.Typer) -> None:
    """Add this package's commands to the root ``clutterkit`` app (``clutterkit grasp``)."""
    app.add_typer(grasp_app, name="grasp")
