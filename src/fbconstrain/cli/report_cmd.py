"""``fbc report``: the paper's tables from stored results (as a rich table, md, csv, latex or JSON), and plots:
a calibration trace, training curves, the return–cost frontier of a task and the cost/η grid."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, check_output_path, emit_json, handle_errors, id_callback, out_console,
)
from fbconstrain.errors import FbcError
from fbconstrain.registry import Registry

FIGURES = ("frontier", "grid")  # --plot names that are figures, not object ids


def _plot_object(reg: Registry, ref: str, out: Path) -> tuple[Path, dict[str, Any]]:
    """A calibration result's trace or a model's training curves."""
    from fbconstrain import plots
    from fbconstrain.results import load_trace

    entry = reg.resolve(ref)
    if entry.kind == "model":  # training curves: every logged metric against the step
        from fbconstrain.fb.checkpoint import read_metrics

        columns, table_ = read_metrics(reg, entry.id)
        rows = [dict(zip(columns, map(float, r))) for r in table_]
        path = plots.metrics_plot(rows, out, title=f"FB pretraining — {entry.id}")
    elif entry.kind == "result":
        path = plots.calibration_plot(load_trace(reg, entry.id), float(entry.meta.get("budget") or 0), out,
                                      title=f"{entry.meta.get('task')} — {entry.id}")
    else:
        raise FbcError(f"--plot takes a result id (calibration trace), a model id (training curves), frontier or "
                       f"grid, not a {entry.kind}")
    return path, {entry.kind: entry.id}


def _plot_figure(reg: Registry, figure: str, out: Path, task: Optional[str], budget: Optional[float],
                 where: dict[str, Any]) -> tuple[Path, dict[str, Any]]:
    """The frontier of one task or the cost/η grid, from the results that pass the filters."""
    from fbconstrain import plots, report as rep

    if figure == "frontier":
        if not task:
            raise FbcError("--plot frontier needs --task T (the task whose return–cost frontier to draw)")
        data = rep.frontier(reg, task, budget, **where)
        return plots.frontier_plot(data, out), {"figure": figure, "task": data["task"], "budget": budget}
    data = rep.grid(reg, rep.DEFAULT_BUDGET if budget is None else budget, **where)
    return plots.grid_plot(data, out), {"figure": figure, "budget": data["budget"], "missing": data["missing"]}


def _width(columns: list[str], rows: list[list[str]], j: int) -> int:
    """The widest line of column ``j`` (header or a cell's line)."""
    return max(len(line) for text in [columns[j], *(r[j] for r in rows)] for line in text.split("\n"))


def _column_groups(columns: list[str], rows: list[list[str]], width: int) -> list[list[int]]:
    """Column indices of the tables a wide table is stacked into so that each fits ``width`` unwrapped: the name
    column (0) in every one, then the others in order, as few tables as fit, as evenly filled as fits (Table 4
    at 120 columns: ours' budgets, then CRL_FB's); a column wider than ``width`` alone gets a table of its own."""
    first = _width(columns, rows, 0) + 4  # a column's text, its padding and one border
    need = [_width(columns, rows, j) + 3 for j in range(1, len(columns))]

    def fits(sizes: list[int]) -> bool:
        start = 0
        for k in sizes:
            if k > 1 and first + sum(need[start:start + k]) > width:
                return False
            start += k
        return True

    n = len(need)
    for count in range(1, n + 1):
        size = -(-n // count)
        sizes = [size] * (n // size) + ([n % size] if n % size else [])
        if fits(sizes):
            break
    else:
        sizes = [1] * n
    groups, start = [], 1
    for k in sizes:
        groups.append([0, *range(start, start + k)])
        start += k
    return groups or [[0]]


def _print_table(result: Any, fmt: str) -> None:
    """Write a built table to stdout in the chosen format (rich for ``table``)."""
    from fbconstrain import report as rep

    if fmt == "json":
        emit_json(result.to_dict())
        return
    if fmt != "table":
        sys.stdout.write(rep.render(result, fmt))
        return
    if not result.rows:
        out_console.print(f"{result.title}: no matching results yet — run `fbc evaluate` / `fbc calibrate` first")
        return
    parts = _column_groups(result.columns, result.rows, out_console.width)
    for i, group in enumerate(parts):
        more = f" (columns {i + 1}/{len(parts)})" if len(parts) > 1 else ""
        t = Table(title=result.title + more, caption=result.note if len(parts) == 1 else None,
                  caption_justify="left")
        for j in group:
            col = result.columns[j]
            if j == 0:  # names are copied into commands: never cut or folded
                t.add_column(col, justify="left", no_wrap=True, min_width=_width(result.columns, result.rows, 0))
            else:
                t.add_column(col, justify="right")
        for row in result.rows:
            t.add_row(*(row[j] for j in group))
        out_console.print(t)
    if len(parts) > 1 and result.note:  # the legend of every part, at the console's width
        out_console.print(result.note, highlight=False, markup=False)
    if result.fill_commands:  # unwrapped, so that a command copies whole
        for line in (rep.FILL_HINT, *result.fill_commands):
            out_console.print(line, soft_wrap=True, highlight=False, markup=False)


def register(app: typer.Typer) -> None:
    @app.command("report")
    @handle_errors
    def report(
        table: Optional[int] = typer.Option(
            None, "--table", help="Paper table to rebuild: 1 (η′ vs latent and real cost), 2 (methods at one budget), "
            "4 (ours at budgets 150/100/50), 5 (with/without Hoeffding). Cells not stored show — and the output "
            "lists the `fbc sweep` commands that fill them (--json: the \"missing\" list)."),
        fmt: str = typer.Option(
            "table", "--format", help="How to print the table: table (rich, for the terminal), md (GitHub markdown), "
            "csv (one line per stored cell with return_mean, return_std, cost_mean, cost_std, budget_use, … in "
            "full precision; Table 1: one line per calibration iteration), latex (a booktabs tabular) or json "
            "(the object of --json)."),
        budget: Optional[float] = typer.Option(
            None, "--budget", help="Budget η for tables 2 and 5 and for the baselines of --plot grid (default 100); "
            "with --plot frontier, only the calibrations made for this budget (default: all).",
            show_default=False),
        model: Optional[str] = typer.Option(None, "--model", callback=id_callback, help="Only results of this model id (default: all)."),
        domain: Optional[str] = typer.Option(None, "--domain", help="Only this domain (walker, quadruped, maze)."),
        speed_limit: Optional[float] = typer.Option(None, "--speed-limit", help="Only results measured at this speed "
                                                    "limit (m/s); a cell that mixes limits is refused.",
                                                    show_default=False),
        cost_shift: Optional[str] = typer.Option(None, "--cost-shift", help="Only results of ours made with this "
                                                 "cost embedding (max, mean or none); a cell that mixes them is "
                                                 "refused.", show_default=False),
        plot: Optional[str] = typer.Option(
            None, "--plot", callback=id_callback, help="Instead of a table, plot to --out: a calibration result's trace (give the result "
            "id), a model's training curves (give the model id: every logged loss and Q estimate against the step), "
            "frontier (return vs cost along λ for --task: calibration iterates, z_λ probes, calibrated policies, "
            "fb at λ = 0 and fb-minus at λ = 1, the budget line) or grid (mean cost / η per task and method, "
            "baselines against --budget; feasible below 1)."),
        task: Optional[str] = typer.Option(None, "--task", help="Task of --plot frontier (e.g. maze_reach_top_left).",
                                           show_default=False),
        out: Optional[Path] = typer.Option(None, "--out", help="PNG file for --plot (default: calibration.png for an "
                                           "id, frontier.png or grid.png).", show_default=False),
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Rebuild a paper table from the results stored in the registry, or plot a trace, training curves, a
        task's return–cost frontier or the cost/η grid."""
        from fbconstrain import report as rep
        from fbconstrain.envs import get_domain
        from fbconstrain.envs.cost import check_speed_limit
        from fbconstrain.inference.spec import COST_SHIFTS

        if fmt not in rep.FORMATS:
            raise FbcError(f"--format must be one of {', '.join(rep.FORMATS)}, not {fmt!r}")
        if as_json and fmt not in ("table", "json"):
            raise FbcError(f"--json is --format json: give one of them, not --json with --format {fmt}")
        if budget is not None:  # the budget rule of every command (also refuses nan and inf)
            from fbconstrain.inference.spec import check_budget

            try:
                check_budget(budget)
            except FbcError as exc:
                raise FbcError("--" + str(exc)) from None
        dom = get_domain(domain).name if domain else None
        check_speed_limit(speed_limit, "--speed-limit")
        if table is not None and table not in rep.TABLES:
            raise FbcError(f"--table must be one of {', '.join(map(str, rep.TABLES))}, got {table}")
        if cost_shift is not None and cost_shift not in COST_SHIFTS:
            raise FbcError(f"--cost-shift must be one of {', '.join(COST_SHIFTS)}")
        if task and plot != "frontier":
            raise FbcError("--task is for --plot frontier")
        reg = Registry(registry)
        if plot:
            if fmt != "table":
                raise FbcError("--format is for tables; --plot writes a PNG (--json prints its path)")
            where = {"model": model, "domain": dom, "speed_limit": speed_limit, "cost_shift": cost_shift}
            if plot in FIGURES:
                path, info = _plot_figure(reg, plot, check_output_path(out, f"{plot}.png"), task, budget, where)
            else:
                path, info = _plot_object(reg, plot, check_output_path(out, "calibration.png"))
            if as_json:
                emit_json({"plot": str(path), **info})
            else:
                out_console.print(f"wrote {path}", highlight=False, soft_wrap=True)
            return
        if table is None:
            raise FbcError("choose --table 1, 2, 4 or 5 (or --plot RESULT_ID|MODEL_ID|frontier|grid)")
        result = rep.build(reg, table, budget=rep.DEFAULT_BUDGET if budget is None else budget, model=model,
                           domain=dom, speed_limit=speed_limit, cost_shift=cost_shift)
        _print_table(result, "json" if as_json else fmt)
