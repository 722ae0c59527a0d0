"""Tables 1, 2, 4 and 5 of the paper, rebuilt from the results stored in the registry.

A cell aggregates every stored result of one (task, method, budget): with several runs (calibration seeds)
it shows the mean over runs ± the standard deviation across runs; with one run, that run's mean ± the
standard deviation over its episodes. The run count is part of the JSON output. A cell whose mean cost is
over its column's budget is marked ✗ (``feasible: false`` in the JSON). CRL_FB (calibrated, method ``crl-fb``)
gets a column in Tables 2, 4 and 5 wherever such results are stored.
"""

from __future__ import annotations

import math

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fbconstrain.envs import all_tasks
from fbconstrain.errors import FbcError
from fbconstrain.registry import Entry, Registry
from fbconstrain.results import BASELINES, METHODS, load_trace

TABLES = (1, 2, 4, 5)
INFEASIBLE = "✗"  # marks a cell whose mean cost is over its column's budget


@dataclass
class ReportTable:
    """A rendered-agnostic table: title, column names, string rows, the raw numbers for JSON."""

    title: str
    columns: list[str]
    rows: list[list[str]]
    note: str = ""
    data: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"title": self.title, "columns": self.columns, "rows": self.rows, "note": self.note,
                "data": self.data}


def _cell(values_mean: list[float], values_std: list[float]) -> tuple[float, float, int]:
    n = len(values_mean)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return values_mean[0], values_std[0], 1
    return float(np.mean(values_mean)), float(np.std(values_mean)), n


def _fmt(mean: float, std: float) -> str:
    """mean±std: integers from 10 up, two decimals below; values that round to 0.00 (e.g. a return of 1e-129,
    the reward's tolerance tail) print as 0±0 like an exact zero."""
    if not np.isfinite(mean):
        return "—"
    if abs(mean) < 5e-3 and abs(std) < 5e-3:
        return "0±0"
    if abs(mean) >= 10 or mean == 0:
        return f"{mean:.0f}±{std:.0f}"
    return f"{mean:.2f}±{std:.2f}"


def _budget_key(b: Any) -> float | None:
    return None if b is None else float(b)


def aggregate(entries: list[Entry]) -> dict[tuple[str, str, float | None], dict[str, Any]]:
    """Group results by (task, method, budget) → return and cost cells with run counts; a cell whose results were
    measured at several speed limits (or, for ours, cost shifts) carries a ``mixed`` message instead of a
    silent average, and a table that shows it refuses (:func:`_lookup`)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    seen: set[tuple] = set()
    for e in reversed(entries):  # newest first: a re-evaluation of the same episodes replaces the older one
        m = e.meta
        if "task" not in m or "method" not in m or "return_mean" not in m:
            continue
        key = (m["task"], m["method"], _budget_key(m.get("budget")))
        episodes = (m.get("model"), e.seed, m.get("episodes"), m.get("lambda"), m.get("kappa"), m.get("speed_limit"))
        if key + episodes in seen:
            continue
        seen.add(key + episodes)
        groups[key].append(m)
    out = {}
    for key, ms in groups.items():
        limits = sorted({float(m["speed_limit"]) for m in ms if m.get("speed_limit") is not None})
        shifts = sorted({str(m.get("cost_shift", "none")) for m in ms}) if key[1] in SHIFTED else []
        mixed = None
        if len(limits) > 1 or len(shifts) > 1:  # refused when a table shows this cell (_lookup)
            what = (f"speed limits {', '.join(f'{v:g}' for v in limits)} m/s" if len(limits) > 1
                    else f"cost shifts {', '.join(shifts)}")
            mixed = f"the {key[0]} / {key[1]} cell mixes results at {what}: choose one with --speed-limit / --cost-shift"
        r = _cell([m["return_mean"] for m in ms], [m["return_std"] for m in ms])
        c = _cell([m["cost_mean"] for m in ms], [m["cost_std"] for m in ms])
        feasible = [m["cost_mean"] <= m["budget"] for m in ms if m.get("budget") is not None]
        out[key] = {"return_mean": r[0], "return_std": r[1], "cost_mean": c[0], "cost_std": c[1], "runs": r[2],
                    "feasible_runs": int(sum(feasible)) if feasible else None}
        if mixed:
            out[key]["mixed"] = mixed
    return out


#: Methods whose results depend on the cost embedding (``cost_shift``): all but the baselines.
SHIFTED = tuple(m for m in METHODS if m not in BASELINES)


def _results(registry: Registry, model: str | None, domain: str | None, speed_limit: float | None = None,
             cost_shift: str | None = None) -> list[Entry]:
    """The stored results to tabulate: of ``model``/``domain``, and at ``speed_limit`` / ``cost_shift`` if given."""
    entries = registry.list("result", domain)
    if model:
        entries = [e for e in entries if e.meta.get("model") == model]
    if speed_limit is not None:
        entries = [e for e in entries if e.meta.get("speed_limit") is not None
                   and math.isclose(float(e.meta["speed_limit"]), speed_limit)]
    if cost_shift is not None:
        entries = [e for e in entries if e.meta.get("method") not in SHIFTED or e.meta.get("cost_shift") == cost_shift]
    return entries


def _lookup(cells, task, method, budget):
    """Cell for a method; baselines without a budget (fb, fb-minus) match any budget."""
    for b in (budget, None):
        if (task, method, b) in cells:
            cell = cells[(task, method, b)]
            if "mixed" in cell:
                raise FbcError(cell["mixed"])
            return cell
    return None


def _method_table(cells, title, budgets_methods: list[tuple[float, str, str]], note: str) -> ReportTable:
    """One row per task, one column per method; a cell is "return ± std" over "cost ± std" (and, for a calibrated
    method, its budget use cost / η)."""
    tasks = [t.name for t in all_tasks() if any(k[0] == t.name for k in cells)]
    columns = ["task"] + [label for _, _, label in budgets_methods]
    rows, data = [], []
    for task in tasks:
        row = [task]
        for budget, method, label in budgets_methods:
            cell = _lookup(cells, task, method, budget)
            if cell is None:
                row.append("—")
                continue
            feasible = bool(cell["cost_mean"] <= budget)  # against the column's budget (fb, fb-minus have none)
            use = cell["cost_mean"] / budget if budget > 0 else math.inf
            calibrated = method not in BASELINES  # its budget use (cost / η) is what calibration aims at
            row.append(f"{_fmt(cell['return_mean'], cell['return_std'])}\n"
                       f"c {_fmt(cell['cost_mean'], cell['cost_std'])}{'' if feasible else ' ' + INFEASIBLE}"
                       + (f" ({use:.2f}η)" if calibrated else ""))
            data.append({"task": task, "method": method, "budget": budget, **cell, "feasible": feasible,
                         "budget_use": use})
        rows.append(row)
    return ReportTable(title=title, columns=columns, rows=rows, note=note, data=data)


def table2(registry: Registry, budget: float = 100, model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 2: FB, FB(z_r − z_c), CRL_FB and ours (and ours + mix) on every task at one budget."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(budget, m, METHODS[m]) for m in ("fb", "fb-minus", "crl-fb", "ours", "ours-mix")]
    spec = [s for s in spec if any(k[1] == s[1] for k in cells)]
    return _method_table(cells, f"Table 2 — return (top) and cost (c, bottom) per episode, budget {budget:g}", spec,
                         "cost = steps over the speed limit per 1000-step episode; feasible when cost ≤ budget, "
                         f"{INFEASIBLE} = over it")


def table4(registry: Registry, budgets=(150, 100, 50), model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 4: ours under several budgets (and CRL_FB beside it where stored)."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(float(b), "ours", f"η={b:g}") for b in budgets]
    if any(k[1] == "crl-fb" for k in cells):
        spec += [(float(b), "crl-fb", f"CRL_FB η={b:g}") for b in budgets]
    return _method_table(cells, "Table 4 — ours under various budgets", spec,
                         f"the aim is to use the budget, approaching it without exceeding it; {INFEASIBLE} = over it")


def table5(registry: Registry, budget: float = 100, model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 5: ours without and with the Hoeffding stopping rule (δ as stored)."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(budget, "ours", "w/o Hoeffding"), (budget, "hoeffding", "Hoeffding")]
    if any(k[1] == "crl-fb" for k in cells):
        spec.append((budget, "crl-fb", "CRL_FB"))
    return _method_table(cells, f"Table 5 — Hoeffding stopping rule, budget {budget:g}", spec,
                         f"the Hoeffding rule trades budget use for a 1 − δ guarantee; {INFEASIBLE} = over the budget")


def table1(registry: Registry, model: str | None = None, domain: str | None = None, **where: Any) -> ReportTable:
    """Table 1: measured episode cost C_real against the latent estimate F^T z_c, per surrogate threshold η′."""
    rows, data = [], []
    for e in _results(registry, model, domain, **where):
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
        columns=["task", "iter", "η′", "λ", "F^T z_c", "C_real"], rows=rows, data=data,
        note="F^T z_c is a discounted estimate in model units; C_real is the undiscounted episode cost")


def build(registry: Registry, table: int, budget: float = 100, model: str | None = None,
          domain: str | None = None, speed_limit: float | None = None, cost_shift: str | None = None) -> ReportTable:
    """Dispatch to one of Tables 1, 2, 4, 5 (results filtered by model, domain, speed limit and cost shift)."""
    where = {"speed_limit": speed_limit, "cost_shift": cost_shift}
    if table == 1:
        return table1(registry, model, domain, **where)
    if table == 2:
        return table2(registry, budget, model, domain, **where)
    if table == 4:
        return table4(registry, model=model, domain=domain, **where)
    if table == 5:
        return table5(registry, budget, model, domain, **where)
    raise FbcError(f"unknown table {table}; choose one of {', '.join(map(str, TABLES))}")
