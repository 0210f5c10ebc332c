"""The ``clutterkit`` command: one typer app; each package registers its own commands.

``synth/cli.py``, ``train/cli.py``, ``evaluate/cli.py`` and ``grasp/cli.py`` each expose
``register(app)``, which adds that package's sub-app (``add_typer``) or top-level commands.
``register`` must stay cheap: a package's heavy imports (numpy, OpenCV, torch) belong inside
its commands, so ``clutterkit --help`` and ``clutterkit synth plants --help`` start in a
fraction of a second and generating plants never imports torch.

One error convention for every command: bad input, whether caught by click (an unknown
option, ``--seed -1``) or by a command (:class:`clutterkit.errors.UserError`), prints one
line ``error: …`` on stderr and exits with code 2; ``--debug`` adds the traceback of a
``UserError``. Help is plain text (no Rich markup, so ``[seed, i]`` stays as written).
"""

from __future__ import annotations

import os

# OpenCV logs "[ WARN:0@…] … can't open/read file" on stderr before our own error line;
# it reads this variable when it first logs, so setting it here, before any cv2 import,
# keeps only its errors. A user's own setting wins.
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")

import typer  # noqa: E402  (after the environment above)
from typer.core import TyperGroup  # noqa: E402

from clutterkit import __version__  # noqa: E402
from clutterkit.errors import DEBUG_KEY, click_exceptions, print_error  # noqa: E402
from clutterkit.evaluate.cli import register as register_evaluate
from clutterkit.experiment.cli import register as register_experiment
from clutterkit.grasp.cli import register as register_grasp
from clutterkit.sim.cli import register as register_sim
from clutterkit.synth.cli import register as register_synth
from clutterkit.synth.export_cli import register_export as register_dataset_export
from clutterkit.train.cli import register as register_train
from clutterkit.train.export_cli import register_export as register_model_export


def _usage_error_exit(err: click_exceptions.ClickException) -> typer.Exit:
    """Print a click error as one ``error:`` line; the exit (code 2) to raise."""
    ctx = getattr(err, "ctx", None)
    where = f"{ctx.command_path}: " if ctx is not None else ""
    hint = " (see --help)" if isinstance(err, click_exceptions.UsageError) else ""
    print_error(f"{where}{err.format_message().rstrip('.')}{hint}")
    return typer.Exit(2)


class OneLineErrorGroup(TyperGroup):
    """The root command group: every click error, at any depth, as one line and exit 2.

    Parsing happens in ``make_context`` (the root's options) and in ``invoke`` (resolving
    and parsing each sub-command), so both are wrapped. A missing sub-command still prints
    the group's help (click's ``no_args_is_help``).
    """

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click_exceptions.NoArgsIsHelpError:
            raise
        except click_exceptions.ClickException as err:
            raise _usage_error_exit(err) from None

    def invoke(self, ctx: typer.Context):
        try:
            return super().invoke(ctx)
        except click_exceptions.NoArgsIsHelpError:
            raise
        except click_exceptions.ClickException as err:
            raise _usage_error_exit(err) from None


app = typer.Typer(name="clutterkit", cls=OneLineErrorGroup, no_args_is_help=True,
                  add_completion=True, rich_markup_mode=None, pretty_exceptions_enable=False,
                  help="Synthesize cluttered-scene datasets, train segmentation models on them, "
                       "and evaluate them the way the source works do.")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"clutterkit {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks for errors."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    ctx.meta[DEBUG_KEY] = debug


def _plain_help(typer_app: typer.Typer) -> None:
    """Plain-text help for ``typer_app`` and every sub-app mounted on it (one look for all
    commands; Rich markup would swallow bracketed text such as ``[seed, i]``)."""
    typer_app.rich_markup_mode = None
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _plain_help(group.typer_instance)


export_app = typer.Typer(no_args_is_help=True,
                         help="Hand a dataset or a trained model on to other tools: ultralytics "
                              "YOLO, LabelMe, ONNX (onnxruntime).")


def _register_all() -> None:
    for register in (register_synth, register_train, register_evaluate, register_grasp,
                     register_experiment, register_sim):
        register(app)
    # ``clutterkit export``: the dataset formats come from synth, the model file from train.
    register_dataset_export(export_app)
    register_model_export(export_app)
    app.add_typer(export_app, name="export")
    _plain_help(app)


_register_all()


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
