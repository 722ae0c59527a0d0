"""Shared CLI plumbing: error handling (one line, exit 2), ``--json`` output, progress bars on stderr.

Only the CLI prints. Engine functions report progress through a callback ``progress(done, total, info)``;
:func:`progress_bar` builds one that drives a rich progress bar on stderr.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import sys
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from fbconstrain.errors import FbcError, validation_message
from fbconstrain.registry import Registry
from fbconstrain.progress import ProgressFn

err_console = Console(stderr=True)
out_console = Console()

# ---------------------------------------------------------------- common options (Annotated-free for brevity)
RegistryOpt = typer.Option(
    None,
    "--registry",
    help="Registry root folder (default: $FBC_HOME, else ./checkpoints).",
    show_default=False,
)
JsonOpt = typer.Option(False, "--json", help="Print exactly one JSON object on stdout (ids and figures); logs go to stderr.")
SeedOpt = typer.Option(0, "--seed", min=0, help="Seed for numpy, torch and the environment (same seed → same numbers).")
DeviceOpt = typer.Option("auto", "--device", help="Torch device: auto (CUDA when present), cpu or cuda.")


def registry_from(path: Optional[Path]) -> Registry:
    return Registry(path)


def fail(message: str, code: int = 2) -> None:
    """Print one red error line on stderr and exit."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def flag_name(field: str) -> str:
    """The option of a spec field: ``episodes_per_iter`` → ``--episodes-per-iter`` (the specs and flags share names)."""
    return "--" + field.replace("_", "-")


def handle_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn engine errors into one line + exit 2, unexpected ones into one line + exit 1 (FBC_DEBUG=1: traceback)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except typer.BadParameter as exc:  # raised by a command's own checks: bad input like any other
            fail(exc.format_message().splitlines()[0], 2)
        except FbcError as exc:
            fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__, 2)
        except KeyboardInterrupt:
            fail("interrupted", 130)
        except Exception as exc:  # noqa: BLE001 - the one place that catches everything
            if type(exc).__name__ == "ValidationError":
                fail(validation_message(exc, "input", flag_name), 2)
            if os.environ.get("FBC_DEBUG"):
                raise
            msg = str(exc).splitlines()[0] if str(exc) else ""
            fail(f"unexpected {type(exc).__name__}: {msg} (set FBC_DEBUG=1 for a traceback)", 1)

    return wrapper


def emit_json(obj: dict[str, Any]) -> None:
    """Write the command's single JSON object to stdout."""
    sys.stdout.write(json.dumps(obj, default=_default, sort_keys=False) + "\n")
    sys.stdout.flush()


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


@contextlib.contextmanager
def progress_bar(description: str, enabled: bool = True) -> Iterator[ProgressFn]:
    """A rich progress bar on stderr, exposed as an engine progress callback.

    The bar appears only at the first update, so a command that fails on its input prints its one error
    line and no bar; if an error ends the run after that, the bar is hidden before the error line.
    """
    if not enabled or os.environ.get("FBC_NO_PROGRESS"):
        yield lambda done, total, info: None
        return
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    state: dict[str, Any] = {}
    with contextlib.ExitStack() as stack:

        def update(done: int, total: int, info: dict) -> None:
            if "bar" not in state:
                state["bar"] = stack.enter_context(Progress(*columns, console=err_console, transient=False))
                state["task"] = state["bar"].add_task(description, total=None, info="")
            text = "  ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in info.items())
            state["bar"].update(state["task"], completed=done, total=total, info=text)

        try:
            yield update
        except BaseException:
            if "bar" in state:  # an error ends the run with its one line, not a stale bar
                state["bar"].update(state["task"], visible=False)
            raise
