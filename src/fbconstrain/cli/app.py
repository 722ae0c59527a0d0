"""The Typer application: each command module under ``fbconstrain.cli`` contributes its commands here."""

from __future__ import annotations

import importlib

import typer

from fbconstrain import __version__

app = typer.Typer(
    name="fbc",
    help=(
        "fbconstrain — zero-shot constrained RL with forward-backward representations.\n\n"
        "Pretrain one reward-free FB model, then get a policy for any reward and any cost budget "
        "without retraining: z_λ = z_r − λ·z_c with λ found by bisection and a calibrated surrogate threshold."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)

# Command modules, in the order of the method; each defines ``register(app)``.
COMMAND_MODULES = [
    "fbconstrain.cli.demo_cmd",
    "fbconstrain.cli.tasks_cmd",
    "fbconstrain.cli.collect_cmd",
    "fbconstrain.cli.exorl_cmd",
    "fbconstrain.cli.pretrain_cmd",
    "fbconstrain.cli.evaluate_cmd",
    "fbconstrain.cli.inference_cmd",
    "fbconstrain.cli.registry_cmd",
    "fbconstrain.cli.report_cmd",
    "fbconstrain.cli.sweep_cmd",
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"fbconstrain {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Show the version and exit."),
) -> None:
    """fbconstrain command line."""


for _name in COMMAND_MODULES:
    importlib.import_module(_name).register(app)


def main() -> None:
    app()
