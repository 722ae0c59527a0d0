"""``fbc registry list|show|rm``: inspect and tidy the HDF5 registry."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, emit_json, err_console, handle_errors, id_callback, out_console,
)
from fbconstrain.errors import FbcError, SpecError
from fbconstrain.registry import KINDS, Entry, Registry

registry_app = typer.Typer(help="Inspect the registry of datasets, models, embeddings and results.",
                           no_args_is_help=True)


def _human(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def progress_text(entry: Entry) -> str:
    """A model's training progress: ``30000/30000``, or ``12000/30000 unfinished`` (the rule of
    :func:`~fbconstrain.fb.checkpoint.is_finished`, which also keeps it from being a default); — where the model
    records no training steps."""
    from fbconstrain.fb.checkpoint import is_finished

    step, steps = entry.meta.get("step"), entry.meta.get("steps")
    if step is None:
        return "—"
    text = f"{int(step)}/{int(steps)}" if steps is not None else f"step {int(step)}"
    return text if is_finished(entry) else text + " unfinished"


def _about(e: Entry) -> str:
    """What an object is, in words that wrap at spaces (a task name or an id is never cut)."""
    m, dom = e.meta, _short_domain(e.domain)
    if e.kind == "dataset":
        parts = [dom, f"{m['episodes']} episodes" if "episodes" in m else "", str(m.get("agent") or m.get("source") or "")]
    elif e.kind == "model":
        from fbconstrain.fb.checkpoint import model_method

        parts = [dom, model_method(e)]
    elif e.kind == "embedding":
        parts = [str(m.get("task") or dom), str(m.get("model") or (e.inputs or [""])[0])]
    elif e.kind == "frontier":
        parts = [str(m.get("task") or dom), f"{len(m.get('members', []))} λ × {m.get('episodes')} episodes",
                 "η=" + ",".join(f"{float(b):g}" for b in m.get("budgets", [])), f"seed={e.seed}"]
    else:
        budget = m.get("budget")
        parts = [str(m.get("task") or dom), str(m.get("method") or ""),
                 f"η={float(budget):g}" if isinstance(budget, (int, float)) else "",
                 f"seed={e.seed}" if e.seed is not None else ""]
    return " ".join(p for p in parts if p)


def _short_domain(domain: str) -> str:
    from fbconstrain.envs import get_domain

    try:
        return get_domain(domain).short
    except FbcError:  # a foreign file's domain: shown as it is
        return domain


#: The third column of each kind's table (results and embeddings have none: their size is in `registry show`).
_THIRD = {"dataset": "size", "model": "progress"}


def _listing(kind: str, entries: list[Entry]) -> Table:
    """One kind's table, narrow enough for 80 columns: id (never cut), creation time (UTC, to the minute), a
    dataset's size or a model's training progress, and what it is (wrapping at spaces)."""
    table = Table(title=f"{kind}s ({len(entries)})", box=box.SIMPLE_HEAD, pad_edge=False, title_justify="left")
    table.add_column("id", no_wrap=True, min_width=max(len(e.id) for e in entries))
    table.add_column("created", no_wrap=True)
    third = _THIRD.get(kind)
    if third:
        table.add_column(third, no_wrap=True, justify="right")
    table.add_column("about", min_width=len("about"))
    for e in entries:
        cells = [e.id, e.created.replace("T", " ")[5:16]]
        if third == "progress":
            cells.append(progress_text(e))
        elif third == "size":
            cells.append(_human(e.size_bytes))
        table.add_row(*cells, _about(e))
    return table


@registry_app.command("list")
@handle_errors
def list_cmd(
    kind: Optional[str] = typer.Option(None, "--kind", help=f"Only one kind: {', '.join(KINDS)}."),
    domain: Optional[str] = typer.Option(None, "--domain", help="Only one domain (walker, quadruped, maze)."),
    registry: Optional[Path] = RegistryOpt,
    as_json: bool = JsonOpt,
) -> None:
    """List stored objects by kind, oldest first (models with their training progress: an interrupted run reads
    "unfinished"); refused (foreign, corrupt, newer-schema) files are reported."""
    from fbconstrain.envs import get_domain

    reg = Registry(registry)
    if kind is not None:
        reg.folder(kind)  # validates the kind
    entries, problems = reg.scan(kind)
    if domain:
        dom = get_domain(domain).name
        entries = [e for e in entries if e.domain == dom]
    if as_json:
        emit_json({"registry": str(reg.root), "objects": [e.header() for e in entries],
                   "refused": [{"path": str(p), "reason": r} for p, r in problems]})
        return
    out_console.print(f"{len(entries)} object(s) in registry {reg.root}, oldest first (times UTC)", highlight=False)
    for k in [kind] if kind else KINDS:
        group = [e for e in entries if e.kind == k]
        if group:
            out_console.print(_listing(k, group))
    for path, reason in problems:
        err_console.print(f"[yellow]refused:[/] {escape(reason)}", highlight=False, soft_wrap=True)
    stale = reg.stale_temporaries()
    if stale:
        err_console.print(f"{len(stale)} temporary file(s) of interrupted writes are ignored; "
                          "`fbc registry clean` removes them.", highlight=False)


@registry_app.command("show")
@handle_errors
def show_cmd(
    ref: str = typer.Argument(..., callback=id_callback, help="Object id (a name, never a path)."),
    registry: Optional[Path] = RegistryOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Show an object's metadata, provenance and size (for a dataset also its per-task summary)."""
    reg = Registry(registry)
    entry = reg.resolve(ref)
    header = entry.header()
    with reg.open(ref) as f:
        header["arrays"] = {k: list(f[k].shape) for k in f.keys() if hasattr(f[k], "shape")}
    if as_json:
        emit_json(header)
        return
    table = Table(show_header=False, title=f"{entry.kind} {entry.id}")
    table.add_column("field", style="bold")
    table.add_column("value", overflow="fold")
    for key in ("kind", "domain", "created", "package_version", "schema_version", "seed", "path"):
        table.add_row(key, str(header[key]))
    table.add_row("size", _human(header["size_bytes"]))
    table.add_row("inputs", ", ".join(entry.inputs) or "—")
    table.add_row("arrays", ", ".join(f"{k} {tuple(v)}" for k, v in header["arrays"].items()) or "—")
    for key, value in entry.meta.items():
        if key != "summary":
            table.add_row(key, str(value))
    out_console.print(table)
    summary = entry.meta.get("summary")
    if isinstance(summary, dict) and summary.get("tasks"):
        t = Table(title=f"{summary.get('transitions', '?')} transitions: per-task labels")
        t.add_column("task")
        t.add_column("reward > 0", justify="right")
        t.add_column("cost = 1", justify="right")
        for name, row in summary["tasks"].items():
            t.add_row(name, f"{row['reward_positive']:.2%}", f"{row['cost_one']:.2%}")
        out_console.print(t)
        rooms = summary.get("rooms")
        if rooms:
            out_console.print("rooms: " + ", ".join(f"{k} {v:.1%}" for k, v in rooms.items()))
    if entry.spec:
        out_console.print("spec: " + ", ".join(f"{k}={v}" for k, v in entry.spec.items()), highlight=False)


@registry_app.command("rm")
@handle_errors
def rm_cmd(
    ref: str = typer.Argument(..., callback=id_callback, help="Object id to delete (its side files go too)."),
    registry: Optional[Path] = RegistryOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Delete an object from the registry."""
    entry = Registry(registry).rm(ref)
    if as_json:
        emit_json({"removed": entry.id, "kind": entry.kind})
    else:
        out_console.print(f"removed {entry.kind} {entry.id}")


@registry_app.command("cp")
@handle_errors
def cp_cmd(
    ref: str = typer.Argument(..., callback=id_callback, help="Object id to copy."),
    new_id: str = typer.Argument(..., callback=id_callback, help="Id of the copy (letters, digits, '-', '_', '.')."),
    to: Optional[Path] = typer.Option(None, "--to", help="Registry root to copy into (default: the same registry)."),
    slim: bool = typer.Option(False, "--slim", help="Models: leave out the optimizer, target networks and RNG "
                              "state (a release that evaluates and calibrates but cannot be resumed)."),
    sample_rows: Optional[int] = typer.Option(None, "--sample-rows", min=1, help="With --slim: keep a seeded "
                                              "subset of this many rows of the model's reward-inference sample "
                                              "(default: all it has; the embeddings average over at most "
                                              "--samples of them)."),
    registry: Optional[Path] = RegistryOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Copy an object under a new id, e.g. to publish a model into another registry; provenance is kept."""
    reg, dest = Registry(registry), Registry(to) if to else None
    if sample_rows is not None and not slim:
        raise SpecError("--sample-rows needs --slim (a full copy is byte for byte)")
    if slim:
        from fbconstrain.fb.checkpoint import export_model

        entry = export_model(reg, ref, new_id=new_id, target=dest, sample_rows=sample_rows)
    else:
        entry = reg.copy(ref, new_id, dest)
    if as_json:
        emit_json({"id": entry.id, "kind": entry.kind, "path": str(entry.path), "copied_from": ref})
    else:
        out_console.print(f"copied {entry.kind} {ref} → {entry.id} ({entry.path})")


@registry_app.command("clean")
@handle_errors
def clean_cmd(registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt) -> None:
    """Remove temporary files left by interrupted writes (stored objects are never touched)."""
    stale = Registry(registry).stale_temporaries()
    for path in stale:
        path.unlink(missing_ok=True)
    if as_json:
        emit_json({"removed": [str(p) for p in stale]})
    else:
        out_console.print(f"removed {len(stale)} temporary file(s)")


def register(app: typer.Typer) -> None:
    app.add_typer(registry_app, name="registry")
