"""``fbc report``: the paper's tables from stored results (as a rich table, md, csv, latex or JSON), and plots:
a calibration trace, training curves, the return–cost frontier of a task and the cost/η grid."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import JsonOpt, RegistryOpt, check_output_path, emit_json, handle_errors, out_console
from fbconstrain.cli.spec_options import spec_params, with_options
from fbconstrain.errors import FbcError
from fbconstrain.registry import Registry
from fbconstrain.report.spec import FIGURES, ReportSpec

def _plot_object(reg: Registry, ref: str, out: Path) -> tuple[Path, dict[str, Any]]:
    """A calibration result's trace, a model's training curves or a stored frontier's members."""
    from fbconstrain import plots
    from fbconstrain.results import load_trace

    entry = reg.resolve(ref)
    if entry.kind == "model":  # training curves: every logged metric against the step
        from fbconstrain.fb.checkpoint import read_metrics

        columns, table_ = read_metrics(reg, entry.id)
        rows = [dict(zip(columns, map(float, r))) for r in table_]
        path = plots.metrics_plot(rows, out, title=f"FB pretraining — {entry.id}")
    elif entry.kind == "frontier":
        from fbconstrain.results import load_frontier

        record, _ = load_frontier(reg, entry.id)
        path = plots.members_plot(record, out, title=f"{entry.meta.get('task')} — {entry.id}")
    elif entry.kind == "result":
        path = plots.calibration_plot(load_trace(reg, entry.id), float(entry.meta.get("budget") or 0), out,
                                      title=f"{entry.meta.get('task')} — {entry.id}")
    else:
        raise FbcError(f"--plot takes a result id (calibration trace), a model id (training curves), a frontier id "
                       f"(the measured λ family), frontier or grid, not a {entry.kind}")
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


@handle_errors
def report(*, registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt, **values: Any) -> None:
    """Rebuild a paper table from the results stored in the registry, or plot a trace, training curves, a task's
    return–cost frontier or the cost/η grid."""
    from fbconstrain import report as rep

    spec = ReportSpec(**values)
    if as_json and spec.fmt not in ("table", "json"):
        raise FbcError(f"--json is --format json: give one of them, not --json with --format {spec.fmt}")
    reg = Registry(registry)
    if spec.plot:
        if spec.plot in FIGURES:
            path, info = _plot_figure(reg, spec.plot, check_output_path(spec.out, f"{spec.plot}.png"), spec.task,
                                      spec.budget, spec.where())
        else:
            path, info = _plot_object(reg, spec.plot, check_output_path(spec.out, "calibration.png"))
        if as_json:
            emit_json({"plot": str(path), **info})
        else:
            out_console.print(f"wrote {path}", highlight=False, soft_wrap=True)
        return
    assert spec.table is not None  # the spec's check: a table or a plot
    result = rep.build(reg, spec.table, budget=rep.DEFAULT_BUDGET if spec.budget is None else spec.budget,
                       **spec.where())
    _print_table(result, "json" if as_json else spec.fmt)


def register(app: typer.Typer) -> None:
    app.command("report")(with_options(report, spec_params(ReportSpec)))
