"""``fbc report``: the paper's tables from stored results, and plots of calibration traces."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import JsonOpt, RegistryOpt, emit_json, handle_errors, out_console
from fbconstrain.errors import FbcError
from fbconstrain.registry import Registry


def register(app: typer.Typer) -> None:
    @app.command("report")
    @handle_errors
    def report(
        table: Optional[int] = typer.Option(
            None, "--table", help="Paper table to rebuild: 1 (η′ vs latent and real cost), 2 (methods at one budget), "
            "4 (ours at budgets 150/100/50), 5 (with/without Hoeffding)."),
        budget: float = typer.Option(100.0, "--budget", help="Budget η for tables 2 and 5 (steps over the limit per episode)."),
        model: Optional[str] = typer.Option(None, "--model", help="Only results of this model id (default: all)."),
        domain: Optional[str] = typer.Option(None, "--domain", help="Only this domain (walker, quadruped, maze)."),
        speed_limit: Optional[float] = typer.Option(None, "--speed-limit", help="Only results measured at this speed "
                                                    "limit (m/s); a cell that mixes limits is refused.",
                                                    show_default=False),
        cost_shift: Optional[str] = typer.Option(None, "--cost-shift", help="Only results of ours made with this "
                                                 "cost embedding (max, mean or none); a cell that mixes them is "
                                                 "refused.", show_default=False),
        plot: Optional[str] = typer.Option(None, "--plot", help="Instead of a table, plot to --out: a calibration "
                                           "result's trace (give the result id) or a model's training curves (give "
                                           "the model id: every logged loss and Q estimate against the step)."),
        out: Path = typer.Option(Path("calibration.png"), "--out", help="PNG file for --plot."),
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Rebuild a paper table from the results stored in the registry (or plot a calibration trace)."""
        from fbconstrain import plots, report as rep
        from fbconstrain.envs import get_domain
        from fbconstrain.envs.cost import check_speed_limit
        from fbconstrain.inference.spec import COST_SHIFTS
        from fbconstrain.results import load_trace

        reg = Registry(registry)
        if plot:
            entry = reg.resolve(plot)
            if entry.kind == "model":  # training curves: every logged metric against the step
                from fbconstrain.fb.checkpoint import read_metrics

                columns, table_ = read_metrics(reg, entry.id)
                rows = [dict(zip(columns, map(float, r))) for r in table_]
                path = plots.metrics_plot(rows, out, title=f"FB pretraining — {entry.id}")
            elif entry.kind == "result":
                path = plots.calibration_plot(load_trace(reg, entry.id), float(entry.meta.get("budget") or 0), out,
                                              title=f"{entry.meta.get('task')} — {entry.id}")
            else:
                raise FbcError(f"--plot takes a result id (calibration trace) or a model id (training curves), "
                               f"not a {entry.kind}")
            if as_json:
                emit_json({"plot": str(path), entry.kind: entry.id})
            else:
                out_console.print(f"wrote {path}")
            return
        if table is None:
            raise FbcError("choose --table 1, 2, 4 or 5 (or --plot RESULT_ID)")
        if not (0 <= budget < float("inf")):  # also refuses nan
            raise FbcError("--budget must be a finite number ≥ 0")
        dom = get_domain(domain).name if domain else None
        check_speed_limit(speed_limit)
        if cost_shift is not None and cost_shift not in COST_SHIFTS:
            raise FbcError(f"--cost-shift must be one of {', '.join(COST_SHIFTS)}")
        result = rep.build(reg, table, budget=budget, model=model, domain=dom, speed_limit=speed_limit,
                           cost_shift=cost_shift)
        if as_json:
            emit_json(result.to_dict())
            return
        if not result.rows:
            out_console.print(f"{result.title}: no matching results yet — run `fbc evaluate` / `fbc calibrate` first")
            return
        t = Table(title=result.title, caption=result.note)
        for col in result.columns:
            t.add_column(col, justify="left" if col in ("task",) else "right")
        for row in result.rows:
            t.add_row(*row)
        out_console.print(t)
