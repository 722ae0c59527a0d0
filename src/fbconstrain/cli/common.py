"""Shared CLI plumbing: error handling (one line, exit 2), ``--json`` output, progress bars on stderr.

Only the CLI prints. Engine functions report progress through a callback ``progress(done, total, info)``;
:func:`progress_bar` builds one that drives a rich progress bar on stderr.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from fbconstrain.errors import FbcError, StorageError, validation_message
from fbconstrain.options import custom_flags
from fbconstrain.registry import Registry, check_id, json_default, storage_cause
from fbconstrain.progress import ProgressFn

err_console = Console(stderr=True)
#: errno values that only a write gives (a full disk, ``ulimit -f``, a quota, a read-only filesystem).
WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS}
out_console = Console()

# ---------------------------------------------------------------- common options (Annotated-free for brevity)
RegistryOpt = typer.Option(
    None,
    "--registry",
    help="Registry root folder (default: $FBC_HOME, else ./checkpoints).",
    show_default=False,
)
JsonOpt = typer.Option(False, "--json", help="Print exactly one JSON object on stdout (ids and figures); logs go to stderr.")


def registry_from(path: Optional[Path], writes: tuple[str, ...] = ()) -> Registry:
    """The registry of ``--registry``; with ``writes`` (kinds the command will store) its folders are checked
    writable now, before any work starts (:meth:`Registry.check_writable`)."""
    reg = Registry(path)
    if writes:
        reg.check_writable(*writes)
    return reg


def id_callback(ctx: Any, param: Any, value: Any) -> Any:
    """Click callback of an option or argument that takes object ids (one, or comma-separated): each must be
    a name, never a path (:func:`fbconstrain.registry.check_id`); refused before the command runs, naming
    the flag."""
    if value is None:
        return value
    for item in value if isinstance(value, (list, tuple)) else [value]:
        refs = [r.strip() for r in str(item).split(",") if r.strip()]
        for ref in refs or [str(item)]:
            try:
                check_id(ref)
            except FbcError as exc:  # Click names the flag: "invalid value for '--model': invalid id …"
                arg = getattr(param, "param_type_name", "") == "argument"
                hint = {"ref": "ID"}.get(param.name, param.name.upper()) if arg else None
                raise typer.BadParameter(str(exc), ctx=ctx, param=param, param_hint=hint) from None
    return value


_JSON_ERRORS = {"on": False}


def json_errors(enabled: bool) -> None:
    """Make :func:`fail` also write one JSON error object on stdout (set by commands run with ``--json``)."""
    _JSON_ERRORS["on"] = bool(enabled)


def fail(message: str, code: int = 2) -> None:
    """Print one red error line on stderr (with ``--json`` also ``{"error": …, "code": …}`` on stdout) and exit."""
    from rich.markup import escape

    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    if _JSON_ERRORS["on"] or (Path(sys.argv[0]).name in ("fbc", "__main__.py") and "--json" in sys.argv[1:]):
        emit_json({"error": message, "code": code})
    raise typer.Exit(code)


@functools.cache
def _custom_flags() -> dict[str, str]:
    """The fields of every command's specs whose flag is not derived from their name (``z`` is ``--safe-z``)."""
    from fbconstrain.data.spec import CollectSpec
    from fbconstrain.data.rnd import RNDConfig
    from fbconstrain.inference.spec import SPECS
    from fbconstrain.report.spec import ReportSpec
    from fbconstrain.sweep.grid import SweepSpec

    return custom_flags(*SPECS, CollectSpec, RNDConfig, SweepSpec, ReportSpec)


def flag_name(field: str) -> str:
    """The option of a spec field: ``episodes_per_iter`` → ``--episodes-per-iter`` (the specs and flags share names,
    but for the fields declared with another flag: ``z`` is ``--safe-z``, ``warmup_steps`` ``--rnd-warmup``)."""
    return _custom_flags().get(field) or "--" + field.replace("_", "-")


def check_output_path(path: Optional[Path], default_name: str, suffix: str = ".png") -> Path:
    """Where a command will write its output file, checked before any work starts: ``path`` (default
    ``default_name``); an existing folder gets ``default_name`` inside it, a name without a suffix gets
    ``suffix``. The folder must exist or be creatable and take a file; else one :class:`StorageError`."""
    import tempfile

    out = Path(default_name) if path is None else Path(path)
    if out.is_dir():
        out = out / default_name
    elif not out.suffix:
        out = out.with_suffix(suffix)
    folder = out.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".fbc-probe-"):
            pass
    except OSError as exc:
        raise StorageError(f"cannot write {out}: {exc.strerror or exc}") from None
    return out


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is (:func:`terminate_as_interrupt`) so its cleanup runs as for Ctrl-C."""


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` in the main thread: the atomic writers remove their
    temporary file and worker pools are stopped, as on Ctrl-C; exit code 143 (:func:`handle_errors`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum: int, frame: Any) -> None:
        raise Terminated()

    before = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def handle_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn engine errors into one line + exit 2, unexpected ones into one line + exit 1 (FBC_DEBUG=1: traceback)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        json_errors(bool(kwargs.get("as_json")) or kwargs.get("fmt") == "json")
        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except typer.BadParameter as exc:  # raised by a command's own checks: bad input like any other
            fail(exc.format_message().splitlines()[0], 2)
        except FbcError as exc:
            fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__, 2)
        except Terminated:
            fail("terminated", 143)
        except KeyboardInterrupt:
            fail("interrupted", 130)
        except Exception as exc:  # noqa: BLE001 - the one place that catches everything
            if type(exc).__name__ == "ValidationError":
                fail(validation_message(exc, "input", flag_name), 2)
            cause = storage_cause(exc)
            if cause is not None and not os.environ.get("FBC_DEBUG"):  # a file outside the registry's writers
                where = getattr(exc, "filename", None)
                verb = "write" if getattr(exc, "errno", None) in WRITE_ERRNOS else "access"
                fail(f"cannot {verb}{' ' + str(where) if where else ''}: {cause}", 2)
            if os.environ.get("FBC_DEBUG"):
                raise
            msg = str(exc).splitlines()[0] if str(exc) else ""
            fail(f"unexpected {type(exc).__name__}: {msg} (set FBC_DEBUG=1 for a traceback)", 1)

    return wrapper


def emit_json(obj: dict[str, Any]) -> None:
    """Write the command's single JSON object to stdout."""
    sys.stdout.write(json.dumps(obj, default=json_default, sort_keys=False) + "\n")
    sys.stdout.flush()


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
