"""``fbc sweep``: a grid of experiments (tasks × methods × budgets × seeds, or pretraining jobs) on local cores
or a Ray cluster, resumable (stored cells are skipped)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, emit_json, err_console, handle_errors, out_console, progress_bar,
)
from fbconstrain.cli.spec_options import spec_params, with_options
from fbconstrain.records import knob_of
from fbconstrain.registry import Registry
from fbconstrain.sweep.grid import SweepSpec


def _flags(values: dict[str, Any], steps: Optional[int]) -> dict[str, Any]:
    """The options the user gave (``None`` = not given: the spec file's or the spec's default)."""
    out = {k: v for k, v in values.items() if v is not None}
    if steps is not None:
        out["pretrain"] = {"steps": steps}
    return out


def _fmt(v: Any, digits: int = 1) -> str:
    return "—" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))


def _render(report: Any) -> None:
    d = report.to_dict()
    if report.dry_run:
        t = Table(title=f"fbc sweep --dry-run: {d['cells']} cells, {d['to_run']} to run, {d['skipped']} stored",
                  caption="action — run: not stored yet; skip: stored already (as the id shown); resume: a shorter "
                  "stored training run continued to the steps asked", caption_justify="left")
        for col in ("cell", "action", "model", "stored as"):
            t.add_column(col)
        for p in d["plan"]:
            t.add_row(p["cell"], p["action"], _fmt(p["model"]), _fmt(p["existing"] if p["action"] == "skip" else None))
        out_console.print(t)
        return
    t = Table(title=f"fbc sweep ({d['backend']}): {d['ran']} run, {d['skipped']} already stored, "
              f"{d['failed']} failed, {d['wall_s']:.0f} s", caption_justify="left",
              caption=("model = the id trained; steps = from → to; s = seconds" if d["stage"] == "pretrain" else
                       "result = the stored id; λ / κ = the calibrated cost weight of z_λ = z_r − λ·z_c (CRL_FB: "
                       "its tightness κ); return, cost = means over the fresh evaluation episodes; s = seconds"))
    pretrain = d["stage"] == "pretrain"
    columns = (("model", "steps", "updates/s", "s") if pretrain else ("result", "λ / κ", "return", "cost", "s"))
    t.add_column("cell")
    for col in columns:
        t.add_column(col, justify="left" if col in ("model", "result") else "right")
    for o in d["outcomes"]:
        if not o.get("ok"):
            continue
        if pretrain:
            cells = [f"{o.get('start_step', 0)} → {o.get('steps')}", _fmt(o.get("updates_per_s"))]
        else:
            knob = knob_of(o)[1]
            cells = ["—" if knob is None else f"{knob:.4g}", _fmt(o.get("return_mean")), _fmt(o.get("cost_mean"))]
        t.add_row(o["label"], _fmt(o.get("id")), *cells, f"{o.get('seconds', 0):.0f}")
    if d["ran"] > len(report.failed):
        out_console.print(t)
    else:
        out_console.print(t.title)
    for o in report.failed:
        err_console.print(f"[bold red]failed:[/] {o['label']}: {o['error']}", highlight=False, soft_wrap=True)


@handle_errors
def sweep_cmd(
    *,
    steps: Optional[int] = typer.Option(None, "--steps", min=1, show_default=False, help="Pretrain: updates per job "
                                        "(default: the preset's). A stored shorter run is resumed to it."),
    spec_file: Optional[Path] = typer.Option(None, "--spec", show_default=False, help="TOML (flat or under [sweep]) "
                                             "or JSON file of sweep fields: the options above without dashes "
                                             "(stage, tasks, …, gpus_per_job) and pretrain (a table of pretrain "
                                             "spec fields). Flags override it."),
    dry_run: bool = typer.Option(False, "--dry-run", help="List every cell and whether it would run, resume or be "
                                 "skipped as already stored; run nothing, write nothing."),
    registry: Optional[Path] = RegistryOpt,
    as_json: bool = JsonOpt,
    **values: Any,
) -> None:
    """Run a grid of experiments; cells already stored in the registry are skipped, so a killed sweep continues
    where it stopped. Exit code 1 if any cell failed (each failure listed with its error line)."""
    from fbconstrain.sweep.grid import SweepSpec, load_spec_file
    from fbconstrain.sweep.runner import run_sweep

    stored = load_spec_file(spec_file) if spec_file is not None else {}
    flags = _flags(values, steps)
    if "pretrain" in flags and isinstance(stored.get("pretrain"), dict):
        flags["pretrain"] = {**stored["pretrain"], **flags["pretrain"]}
    spec = SweepSpec(**{**stored, **flags})
    kinds = ("dataset", "model") if spec.stage == "pretrain" else ("embedding", "result")
    reg = Registry(registry) if dry_run else Registry(registry).check_writable(*kinds)  # refused before any cell
    with progress_bar(f"sweep ({spec.stage}, {spec.backend})", enabled=not dry_run) as bar:
        report = run_sweep(reg, spec, dry_run=dry_run, progress=bar)
    if as_json:
        emit_json(report.to_dict())
    else:
        _render(report)
    if report.failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("sweep")(with_options(sweep_cmd, spec_params(SweepSpec, skip=("pretrain",), unset=True),
                                      before="steps"))
