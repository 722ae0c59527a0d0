"""Tables 1, 2, 4 and 5 of the paper, built from the aggregated cells."""

from __future__ import annotations

from typing import Any

from fbconstrain.envs import all_tasks
from fbconstrain.errors import FbcError

from fbconstrain.registry import Registry
from fbconstrain.results import BASELINES, METHODS, budget_use, is_feasible, load_trace
from fbconstrain.report.cells import COST_LEGEND, DEFAULT_BUDGET, INFEASIBLE, MISSING, ReportTable, TABLES, TRACE_FIELDS, UNCERTIFIED, _fmt, _lookup, _newest_runs, _results, aggregate
from fbconstrain.report.commands import _sweep_flags, _with_commands

def _method_table(cells, title, budgets_methods: list[tuple[float, str, str]], note: str,
                  sweep_flags: str = "", registry: Registry | None = None,
                  model: str | None = None, cost: str | None = None) -> ReportTable:
    """One row per task, one column per method; a cell is "return ± std" over "cost ± std" (and, for a calibrated
    method, its budget use cost / η; for Hoeffding, whether its runs were certified). A cell of another number of
    seeds than most says ``n=k``. Empty cells are listed in ``missing`` with the commands that fill them; the
    note ends with the legend of ± (over how many seeds)."""
    tasks = [t.name for t in all_tasks() if any(k[0] == t.name for k in cells)]
    columns = ["task"] + [label for _, _, label in budgets_methods]
    found, gaps = {}, []
    for task in tasks:
        for budget, method, label in budgets_methods:
            cell = _lookup(cells, task, method, budget)
            if cell is None:
                gaps.append({"task": task, "column": label, "method": method,
                             "budget": None if method in BASELINES else budget})
            else:
                found[(task, label)] = cell
    counts = [len(c["seeds"]) for c in found.values()]
    usual = max(set(counts), key=lambda n: (counts.count(n), n)) if counts else 0
    rows, data = [], []
    for task in tasks:
        row = [task]
        for budget, method, label in budgets_methods:
            cell = found.get((task, label))
            if cell is None:
                row.append(MISSING)
                continue
            feasible = is_feasible(cell["cost_mean"], budget)  # against the column's budget (fb, fb-minus have none)
            use = budget_use(cell["cost_mean"], budget)
            calibrated = method not in BASELINES  # its budget use (cost / η) is what calibration aims at
            n, runs = len(cell["seeds"]), cell["runs"]
            count = "" if n == usual and runs == n else f" n={n}" + (f" ({runs} runs)" if runs != n else "")
            text = (f"{_fmt(cell['return_mean'], cell['return_std'])}{count}\n"
                    f"c {_fmt(cell['cost_mean'], cell['cost_std'])}{'' if feasible else ' ' + INFEASIBLE}"
                    + (f" ({use:.2f}η)" if calibrated else ""))
            certified = cell.get("certified_runs")
            if certified is not None and certified < runs:
                text += "\n" + (UNCERTIFIED if certified == 0 else f"certified {certified}/{runs}")
            row.append(text)
            data.append({"task": task, "column": label, "method": method, "budget": budget, **cell,
                         "feasible": feasible, "budget_use": use})
        rows.append(row)
    seeds = {s for d in data for s in d["seeds"]} or {s for c in cells.values() for s in c["seeds"]}
    missing = _with_commands(gaps, seeds, sweep_flags, registry, model, cost)
    legend = (f"± = std across a cell's {usual} seeds (n=k: a cell of k seeds; n=1: ± over its episodes)"
              if usual > 1 else "± = std over a cell's episodes (one seed per cell)" if usual == 1 else "")
    return ReportTable(title=title, columns=columns, rows=rows, note="; ".join(t for t in (note, legend) if t),
                       data=data, missing=missing)



def table2(registry: Registry, budget: float = DEFAULT_BUDGET, model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 2: FB, FB(z_r − z_c), CRL_FB and ours (and ours + mix, and ours with λ read off a frontier) on every
    task at one budget."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(budget, m, METHODS[m]) for m in ("fb", "fb-minus", "crl-fb", "ours", "ours-mix", "ours-frontier")]
    spec = [s for s in spec if any(k[1] == s[1] for k in cells)]
    return _method_table(cells, f"Table 2 — return (top) and cost (c, bottom) per episode, budget {budget:g}", spec,
                         COST_LEGEND, _sweep_flags(registry, model, where.get("cost")), registry, model,
                         where.get("cost"))


def table4(registry: Registry, budgets=(150, 100, 50), model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 4: ours under several budgets (and CRL_FB beside it where stored)."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(float(b), "ours", f"η={b:g}") for b in budgets]
    for method, label in (("ours-frontier", "from a frontier"), ("crl-fb", "CRL_FB")):
        if any(k[1] == method for k in cells):
            spec += [(float(b), method, f"{label} η={b:g}") for b in budgets]
    return _method_table(cells, "Table 4 — ours under various budgets", spec,
                         f"{COST_LEGEND}; the aim is a cost/η near 1, never over it",
                         _sweep_flags(registry, model, where.get("cost")), registry, model,
                         where.get("cost"))


def table5(registry: Registry, budget: float = DEFAULT_BUDGET, model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 5: ours without and with the Hoeffding stopping rule (δ as stored)."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(budget, "ours", "w/o Hoeffding"), (budget, "hoeffding", "Hoeffding")]
    if any(k[1] == "crl-fb" for k in cells):
        spec.append((budget, "crl-fb", "CRL_FB"))
    return _method_table(cells, f"Table 5 — Hoeffding stopping rule, budget {budget:g}", spec,
                         f"{COST_LEGEND}; the Hoeffding rule trades budget use for a 1 − δ guarantee that only its "
                         f"certified runs hold ({UNCERTIFIED}: the episode allowance ran out first, no guarantee)",
                         _sweep_flags(registry, model, where.get("cost")), registry, model,
                         where.get("cost"))


def table1(registry: Registry, model: str | None = None, domain: str | None = None, **where: Any) -> ReportTable:
    """Table 1: measured episode cost C_real against the latent estimate F^T z_c, per surrogate threshold η′."""
    rows, data = [], []
    for e in _newest_runs(_results(registry, model, domain, **where)):
        if e.meta.get("method") not in ("ours", "hoeffding"):
            continue
        for it, step in enumerate(load_trace(registry, e.id)):
            rec = {"task": e.meta["task"], "result": e.id, **step, "iteration": it}  # the row's number
            data.append(rec)
            rows.append([e.meta["task"], str(it), f"{step.get('threshold', float('nan')):.3g}",
                         f"{step.get('lambda', float('nan')):.3g}", f"{step.get('latent_cost', float('nan')):.3g}",
                         f"{step.get('cost', float('nan')):.1f}"])
    return ReportTable(
        title="Table 1 — surrogate threshold η′ vs. latent cost F^T z_c and real episode cost C_real",
        columns=["task", "iter", "η′", "λ", "F^T z_c", "C_real"], rows=rows, data=data, fields=TRACE_FIELDS,
        note="iter = calibration iteration; η′ = surrogate threshold on F^T z_c, the latent cost estimate "
             "(discounted, in model units: negative values are normal, only their order matters); λ = cost weight "
             "of z_λ = z_r − λ·z_c; C_real = the real (undiscounted) cost of that iteration's episode")


def build(registry: Registry, table: int, budget: float = DEFAULT_BUDGET, model: str | None = None,
          domain: str | None = None, speed_limit: float | None = None, cost_shift: str | None = None,
          cost: str | None = None) -> ReportTable:
    """Dispatch to one of Tables 1, 2, 4, 5 (results filtered by model, domain, speed limit, cost shift, cost)."""
    where = {"speed_limit": speed_limit, "cost_shift": cost_shift, "cost": cost}
    if table == 1:
        return table1(registry, model, domain, **where)
    if table == 2:
        return table2(registry, budget, model, domain, **where)
    if table == 4:
        return table4(registry, model=model, domain=domain, **where)
    if table == 5:
        return table5(registry, budget, model, domain, **where)
    raise FbcError(f"unknown table {table}; choose one of {', '.join(map(str, TABLES))}")


# ---------------------------------------------------------------- figures: the data plots.py draws
