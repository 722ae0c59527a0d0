"""The data of the report's figures (plots.py draws them): a task's return–cost frontier and the cost/η grid."""

from __future__ import annotations

import math
from typing import Any

from fbconstrain.envs import get_task
from fbconstrain.errors import FbcError

from fbconstrain.registry import Entry, Registry
from fbconstrain.results import BASELINES, METHODS, load_trace
from fbconstrain.report.cells import DEFAULT_BUDGET, _mixed, _results, aggregate
from fbconstrain.report.commands import _sweep_flags
from fbconstrain.report.tables import _method_table

#: Methods whose stored calibrations walk the λ family (their traces are the frontier's iterates).
WALKERS = ("ours", "hoeffding")
FRONTIER_METHODS = (*WALKERS, "ours-lambda", *BASELINES)
def _baseline_lambda(registry: Registry, method: str, cell: dict[str, Any]) -> float | None:
    """Where a baseline sits in the family z_λ = z_r − λ·z_c: FB at λ = 0, FB(z_r − z_c) at λ₀ = |z_r|/|z_c|
    of its embedding (z_r − λ₀ z_c = |z_r|(ẑ_r − ẑ_c)); None when that embedding is not stored."""
    if method == "fb":
        return 0.0
    for rid in cell["results"][:1]:
        for ref in registry.resolve(rid, "result").inputs or []:
            path = registry.path_for("embedding", ref)
            if path.is_file():
                meta = registry.resolve(ref, "embedding").meta
                if meta.get("norm_c"):
                    return float(meta["norm_r"]) / float(meta["norm_c"])
    return None
GRID_METHODS = ("ours", "crl-fb", "hoeffding")  # the calibrated methods of the cost/η grid


def _point(e: Entry) -> dict[str, Any]:
    """A stored result as a frontier point: its λ and its evaluation's return and cost (mean ± std)."""
    m = e.meta
    return {"result": e.id, "method": m["method"], "budget": m.get("budget"), "lambda": m.get("lambda"),
            **{k: m[k] for k in ("return_mean", "return_std", "cost_mean", "cost_std")}}


def frontier(registry: Registry, task: str, budget: float | None = None, model: str | None = None,
             domain: str | None = None, speed_limit: float | None = None,
             cost_shift: str | None = None, cost: str | None = None) -> dict[str, Any]:
    """Return vs cost along λ for one task: every calibration iterate of ours and Hoeffding, the probed z_λ
    (``ours-lambda``), the calibrated policies' fresh evaluations and the fb (λ = 0) / fb-minus (λ = 1) points.

    ``budget`` keeps the calibrations made for it (default: all); the budgets drawn are those calibrations'."""
    task = get_task(task).name
    entries = [e for e in _results(registry, model, domain, speed_limit, cost_shift, cost)
               if e.meta.get("task") == task and e.meta.get("method") in FRONTIER_METHODS
               and "return_mean" in e.meta]
    if budget is not None:  # a calibration made for another budget walks the family to another point
        entries = [e for e in entries if e.meta["method"] not in WALKERS or
                   (e.meta.get("budget") is not None and math.isclose(float(e.meta["budget"]), budget))]
    if not entries:
        raise FbcError(f"no ours, hoeffding, ours-lambda, fb or fb-minus results stored for {task}"
                       + (f" at budget {budget:g}" if budget is not None else "")
                       + " (with these filters): run `fbc calibrate` / `fbc evaluate` first")
    mixed = _mixed(f"the {task} frontier", [e.meta for e in entries])
    if mixed:
        raise FbcError(mixed)
    walkers = [e for e in entries if e.meta["method"] in WALKERS]
    iterates = [{"result": e.id, "method": e.meta["method"], "iteration": i, "lambda": float(s["lambda"]),
                 "cost": float(s["cost"]), "return": float(s["return"])}
                for e in walkers for i, s in enumerate(load_trace(registry, e.id))
                if all(s.get(k) is not None for k in ("lambda", "cost", "return"))]
    cells = aggregate([e for e in entries if e.meta["method"] in BASELINES])
    baselines = []
    for method in BASELINES:  # the budget-free evaluation first, else the one beside a calibration
        keys = sorted((k for k in cells if k[1] == method), key=lambda k: (k[2] is not None, k[2] != budget))
        if keys:
            cell = cells[keys[0]]
            baselines.append({"method": method, "label": METHODS[method],
                              "lambda": _baseline_lambda(registry, method, cell), **cell})
    budgets = sorted({float(e.meta["budget"]) for e in walkers if e.meta.get("budget") is not None})
    return {"task": task, "budgets": [budget] if budget is not None else budgets, "iterates": iterates,
            "probes": [_point(e) for e in entries if e.meta["method"] == "ours-lambda"],
            "calibrated": [_point(e) for e in walkers], "baselines": baselines}


def grid(registry: Registry, budget: float = DEFAULT_BUDGET, model: str | None = None, domain: str | None = None,
         **where: Any) -> dict[str, Any]:
    """Mean cost / budget per task (rows) and method at a budget (columns): fb and fb-minus against ``budget``,
    ours, CRL_FB and Hoeffding against each budget they were calibrated for (the cells of Tables 2, 4, 5)."""
    if not (0 < budget < math.inf):
        raise FbcError("--budget must be a finite number > 0 for the cost/η grid")
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(budget, m, f"{METHODS[m]} vs η={budget:g}") for m in BASELINES if any(k[1] == m for k in cells)]
    for method in GRID_METHODS:
        stored = sorted({k[2] for k in cells if k[1] == method and k[2] is not None}, reverse=True)
        spec += [(b, method, f"{METHODS[method]} η={b:g}") for b in stored]
    if not spec:
        raise FbcError("no fb, fb-minus, ours, crl-fb or hoeffding results stored (with these filters): "
                       "run `fbc evaluate` / `fbc calibrate` first")
    table = _method_table(cells, f"cost / η across the grid (baselines against η = {budget:g})", spec, "",
                          _sweep_flags(registry, model, where.get("cost")), registry, model,
                          where.get("cost"))
    use = {(d["task"], d["column"]): d["budget_use"] for d in table.data}
    columns = table.columns[1:]
    tasks = [row[0] for row in table.rows]
    return {"budget": budget, "tasks": tasks, "columns": columns, "title": table.title,
            "values": [[use.get((t, c), math.nan) for c in columns] for t in tasks], "missing": table.missing}


# ---------------------------------------------------------------- text formats of a table (the CLI prints them)
