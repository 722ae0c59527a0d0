"""The Typer application: each command module under ``fbconstrain.cli`` contributes its commands here."""

from __future__ import annotations

import importlib
import signal
import sys
from typing import Any, Optional, Sequence

import typer
from typer.core import TyperGroup

try:  # Typer ≥ 0.24 parses with its own copy of Click; its errors are these classes, not the click package's
    from typer._click import exceptions as click
except ImportError:  # pragma: no cover - an older Typer on the click package
    from click import exceptions as click

from fbconstrain import __version__


class OneLineErrors(TyperGroup):
    """The root command: Click's usage errors (a bad or missing option, an unknown command) become one red line
    on stderr and exit code 2, like every other error (with ``--json`` also one JSON error object on stdout);
    ``--help`` and the help of a bare group are unchanged."""

    def main(self, args: Optional[Sequence[str]] = None, prog_name: Optional[str] = None,
             complete_var: Optional[str] = None, standalone_mode: bool = True, **extra: Any) -> Any:
        from fbconstrain.cli.common import fail, json_errors

        argv = list(sys.argv[1:] if args is None else args)
        try:
            rv = super().main(args=argv, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                              **extra)
        except click.NoArgsIsHelpError as exc:  # `fbc registry` alone: the group's help
            exc.show()
            rv = exc.exit_code
        except click.ClickException as exc:
            json_errors("--json" in argv)
            try:
                fail(usage_line(exc), 2 if isinstance(exc, click.UsageError) else exc.exit_code)
            except typer.Exit as stop:
                rv = stop.exit_code
        except typer.Abort:
            rv = 1
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)


def usage_line(exc: click.ClickException) -> str:
    """One line for a Click error: its message (lines joined), then where the options are listed."""
    text = " ".join(line.strip() for line in exc.format_message().splitlines() if line.strip())
    text = text[:1].lower() + text[1:] if text[:2] != text[:2].upper() else text
    ctx = getattr(exc, "ctx", None)
    if ctx is not None and isinstance(exc, click.UsageError):
        text = text.rstrip(".") + f" (see {ctx.command_path} --help)"
    return text


app = typer.Typer(
    name="fbc",
    cls=OneLineErrors,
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
    "fbconstrain.cli.frontier_cmd",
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
    """Entry point of ``fbc``. A write past ``ulimit -f`` then fails with EFBIG, reported as one line, instead of
    SIGXFSZ killing the process mid-write (HDF5 left half-closed, temporary files behind)."""
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    app()
