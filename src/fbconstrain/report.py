"""Tables 1, 2, 4 and 5 of the paper, rebuilt from the results stored in the registry.

A cell aggregates the stored results of one (task, method, budget), one per run (model, embedding, seed: the
newest, so a re-run replaces what it re-runs, :func:`run_key`): with several seeds it shows the mean over runs ±
the standard deviation across them; with one, that run's mean ± the standard deviation over its episodes. The
seeds, run count and result ids are part of the JSON output, and a cell of another seed count than most says
``n=k``. A cell whose mean cost is over its column's budget is marked ✗ (``feasible: false`` in the JSON), a
Hoeffding cell with uncertified runs says so. CRL_FB (calibrated, method ``crl-fb``) gets a column in Tables
2, 4 and 5 wherever such results are stored. A "—" cell (not stored) is listed in ``missing`` with the command
that fills it (``fbc sweep``, or ``fbc calibrate --mix``) and the ``fbc pretrain`` it needs first, if any. Besides the tables: the data of two figures
(:func:`frontier`, :func:`grid`) and the text formats a table renders to (:func:`render`: md, csv, latex).
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import shlex

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fbconstrain.envs import all_tasks, get_domain, get_task
from fbconstrain.errors import FbcError
from fbconstrain.fb.status import is_finished, model_method
from fbconstrain.registry import Entry, Registry, default_root
from fbconstrain.results import BASELINES, METHODS, SWEEP_METHODS, load_trace

TABLES = (1, 2, 4, 5)
FORMATS = ("table", "md", "csv", "latex", "json")  # of `fbc report --format`; the engine renders md, csv, latex
DEFAULT_BUDGET = 100.0  # η of Tables 2 and 5 and of the grid figure's baselines (the paper's middle budget)
INFEASIBLE = "✗"  # marks a cell whose mean cost is over its column's budget
MISSING = "—"  # a cell with no stored result
COST_LEGEND = (f"return over c = cost (steps over the speed limit per 1000-step episode); {INFEASIBLE} = over the "
               "column's budget η; (0.57η) = cost / η of a calibrated method")
UNCERTIFIED = "not certified"  # a Hoeffding cell none of whose runs the bound certified (the allowance ran out)
FILL_HINT = f"{MISSING} = not stored yet; these commands, run in this order, fill the missing cells:"
#: Leading CSV columns of Tables 2, 4, 5 (one line per stored cell) and of Table 1 (one per calibration iteration).
CELL_FIELDS = ("task", "column", "method", "budget", "return_mean", "return_std", "cost_mean", "cost_std",
               "budget_use", "feasible", "runs", "feasible_runs", "seeds")
TRACE_FIELDS = ("task", "result", "iteration", "threshold", "lambda", "latent_cost", "cost", "return")


@dataclass
class ReportTable:
    """A rendered-agnostic table: title, column names, string rows, the raw numbers for JSON and CSV, and the
    "—" cells with the commands that fill them."""

    title: str
    columns: list[str]
    rows: list[list[str]]
    note: str = ""
    data: list[dict[str, Any]] = field(default_factory=list)
    missing: list[dict[str, Any]] = field(default_factory=list)
    fields: tuple[str, ...] = CELL_FIELDS  # leading CSV columns; any other keys of ``data`` follow

    @property
    def fill_commands(self) -> list[str]:
        """The distinct commands that fill the "—" cells, to run in this order: the `fbc pretrain` of a model the
        registry lacks first, then the `fbc sweep` (or `fbc calibrate --mix`) commands in table order."""
        first = [m["requires"] for m in self.missing if m.get("requires")]
        return list(dict.fromkeys(first + [m["command"] for m in self.missing if m.get("command")]))

    @property
    def full_note(self) -> str:
        """The note and, when cells are missing, the commands that fill them (one per line)."""
        commands = self.fill_commands
        return "\n".join([self.note, FILL_HINT, *commands]) if commands else self.note

    def to_dict(self) -> dict[str, Any]:
        return {"title": self.title, "columns": self.columns, "rows": self.rows, "note": self.full_note,
                "data": self.data, "missing": self.missing}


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
        return MISSING
    if abs(mean) < 5e-3 and abs(std) < 5e-3:
        return "0±0"
    if abs(mean) >= 10 or mean == 0:
        return f"{mean:.0f}±{std:.0f}"
    return f"{mean:.2f}±{std:.2f}"


def _budget_key(b: Any) -> float | None:
    return None if b is None else float(b)


def _mixed(what: str, metas: list[dict[str, Any]]) -> str | None:
    """Why these results may not share a cell or a figure: several speed limits, or (for the methods that depend
    on the cost embedding) several cost shifts; None when they agree."""
    limits = sorted({float(m["speed_limit"]) for m in metas if m.get("speed_limit") is not None})
    shifts = sorted({str(m.get("cost_shift", "none")) for m in metas if m.get("method") in SHIFTED})
    if len(limits) <= 1 and len(shifts) <= 1:
        return None
    detail = (f"speed limits {', '.join(f'{v:g}' for v in limits)} m/s" if len(limits) > 1
              else f"cost shifts {', '.join(shifts)}")
    return f"{what} mixes results at {detail}: choose one with --speed-limit / --cost-shift"


def run_key(e: Entry, result_ids: set[str] = frozenset()) -> tuple:
    """What makes two stored results the same run of a cell: model, embedding (the inputs that are not results,
    such as a re-evaluated calibration), seed, speed limit, cost shift and policy. A re-run or re-evaluation of
    a run replaces it (the newest counts), whatever its other settings."""
    m = e.meta
    inputs = tuple(i for i in e.inputs if i not in result_ids and i != m.get("calibration"))
    limit = m.get("speed_limit")
    return (m.get("model"), inputs, e.seed, None if limit is None else round(float(limit), 9),
            str(m.get("cost_shift", "none")), m.get("policy"))


def _newest_runs(entries: list[Entry]) -> list[Entry]:
    """``entries`` (oldest first) without the results a newer one of the same cell and run replaces."""
    ids = {e.id for e in entries}
    seen: set[tuple] = set()
    keep = []
    for e in reversed(entries):
        m = e.meta
        run = (m.get("task"), m.get("method"), _budget_key(m.get("budget"))) + run_key(e, ids)
        if run not in seen:
            seen.add(run)
            keep.append(e)
    return keep[::-1]


def aggregate(entries: list[Entry]) -> dict[tuple[str, str, float | None], dict[str, Any]]:
    """Group results by (task, method, budget) → return and cost cells with run counts and seeds.

    A cell counts each run (:func:`run_key`: model, embedding, seed, …) once, its newest result: re-running a
    stored cell (``fbc calibrate`` with its seed) replaces it instead of adding a run. ``seeds`` are the distinct
    seeds a cell averages, ``runs`` its results (more than the seeds only when several models or embeddings
    share a cell), ``results`` their ids. A cell whose results were measured at several speed limits (or, for
    ours, cost shifts) carries a ``mixed`` message instead of a silent average, and a table that shows it refuses
    (:func:`_lookup`). Hoeffding cells count their ``certified`` runs."""
    groups: dict[tuple, list[Entry]] = defaultdict(list)
    for e in _newest_runs(entries):  # a re-run or re-evaluation of a run replaces the older one
        m = e.meta
        if "task" in m and "method" in m and "return_mean" in m:
            groups[(m["task"], m["method"], _budget_key(m.get("budget")))].append(e)
    out = {}
    for key, es in groups.items():
        ms = [e.meta for e in es]
        mixed = _mixed(f"the {key[0]} / {key[1]} cell", ms)  # refused when a table shows this cell (_lookup)
        r = _cell([m["return_mean"] for m in ms], [m["return_std"] for m in ms])
        c = _cell([m["cost_mean"] for m in ms], [m["cost_std"] for m in ms])
        feasible = [m["cost_mean"] <= m["budget"] for m in ms if m.get("budget") is not None]
        out[key] = {"return_mean": r[0], "return_std": r[1], "cost_mean": c[0], "cost_std": c[1], "runs": r[2],
                    "feasible_runs": int(sum(feasible)) if feasible else None,
                    "seeds": sorted({int(e.seed) for e in es if e.seed is not None}),
                    "results": [e.id for e in es]}
        if key[1] == "hoeffding":
            out[key]["certified_runs"] = sum(bool(m.get("certified")) for m in ms)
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


def _method_table(cells, title, budgets_methods: list[tuple[float, str, str]], note: str,
                  sweep_flags: str = "", registry: Registry | None = None,
                  model: str | None = None) -> ReportTable:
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
            feasible = bool(cell["cost_mean"] <= budget)  # against the column's budget (fb, fb-minus have none)
            use = cell["cost_mean"] / budget if budget > 0 else math.inf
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
    missing = _with_commands(gaps, seeds, sweep_flags, registry, model)
    legend = (f"± = std across a cell's {usual} seeds (n=k: a cell of k seeds; n=1: ± over its episodes)"
              if usual > 1 else "± = std over a cell's episodes (one seed per cell)" if usual == 1 else "")
    return ReportTable(title=title, columns=columns, rows=rows, note="; ".join(t for t in (note, legend) if t),
                       data=data, missing=missing)


def _seed_text(seeds: set[int]) -> str:
    """``--seeds`` of a sweep: ``0-2`` when contiguous, else a comma list (``0`` without any)."""
    s = sorted(seeds) or [0]
    if len(s) > 1 and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))


def _number(x: float) -> str:
    """A budget on a command line: short (``100``) unless that would change its value."""
    text = f"{x:g}"
    return text if float(text) == x else repr(float(x))


def sweep_commands(gaps: list[tuple[str, str, float | None]], seeds: set[int],
                   extra: str = "") -> dict[tuple[str, str, float | None], str]:
    """Few `fbc sweep` commands covering the missing (task, method, budget) cells, each a tasks × methods ×
    budgets product of missing cells only (nothing stored is run again) → the command of each cell.

    Tasks missing the same budgets of a method share a command, then methods missing the same budgets on the same
    tasks; baselines (budget None) get commands without ``--budgets``. Methods sweep does not run are left out."""
    budgets_of: dict[tuple[str, str], list[float | None]] = defaultdict(list)
    for task, method, budget in gaps:
        if method in SWEEP_METHODS and budget not in budgets_of[(task, method)]:
            budgets_of[(task, method)].append(budget)
    tasks_of: dict[tuple[str, tuple], list[str]] = defaultdict(list)
    for (task, method), budgets in budgets_of.items():
        tasks_of[(method, tuple(sorted(budgets, key=lambda b: -1.0 if b is None else b)))].append(task)
    methods_of: dict[tuple[tuple, tuple], list[str]] = defaultdict(list)
    for (method, budgets), tasks in tasks_of.items():
        methods_of[(tuple(tasks), budgets)].append(method)
    out = {}
    for (tasks, budgets), methods in methods_of.items():
        command = f"fbc sweep --tasks {','.join(tasks)} --methods {','.join(methods)}"
        if budgets != (None,):
            command += f" --budgets {','.join(map(_number, budgets))}"
        command += f" --seeds {_seed_text(seeds)}{extra}"
        out.update({(t, m, b): command for t in tasks for m in methods for b in budgets})
    return out


def _registry_flag(registry: Registry | None) -> str:
    """``--registry PATH`` unless the registry is the default one (so that a printed command fills this table)."""
    if registry is None or registry.root.resolve() == default_root().resolve():
        return ""
    return f" --registry {shlex.quote(str(registry.root))}"


def _sweep_flags(registry: Registry, model: str | None) -> str:
    """What a fill command adds: ``--models M`` for a table of one model, ``--registry PATH`` unless the table's
    registry is the default one (so the printed command fills this table)."""
    return (f" --models {shlex.quote(model)}" if model else "") + _registry_flag(registry)


def mix_commands(gaps: list[tuple[str, str, float | None]], seeds: set[int],
                 extra: str = "") -> dict[tuple[str, str, float | None], str]:
    """``fbc calibrate --mix`` loops for missing ``ours-mix`` cells (sweep does not make mixtures): one shell
    line per budget, over the missing tasks and the table's seeds. It calibrates ours again with each seed (that
    run replaces the stored one of the seed in the ours cell) and evaluates the mixture beside it."""
    tasks_of: dict[float | None, list[str]] = defaultdict(list)
    for task, method, budget in gaps:
        if method == "ours-mix" and budget is not None and task not in tasks_of[budget]:
            tasks_of[budget].append(task)
    out = {}
    s = sorted(seeds) or [0]
    for budget, tasks in tasks_of.items():
        task = '"$t"' if len(tasks) > 1 else tasks[0]
        seed = '"$s"' if len(s) > 1 else str(s[0])
        command = f"fbc calibrate --task {task} --budget {_number(budget)} --mix --seed {seed}{extra}"
        if len(s) > 1:
            command = f"for s in {' '.join(map(str, s))}; do {command}; done"
        if len(tasks) > 1:
            command = f"for t in {' '.join(tasks)}; do {command}; done"
        out.update({(t, "ours-mix", budget): command for t in tasks})
    return out


def model_method_of(method: str) -> str:
    """The pretraining method (``fbc pretrain --method``) a result method needs: crl-fb for CRL_FB, else fb."""
    return "crl-fb" if method == "crl-fb" else "fb"




def _pretrain_commands(registry: Registry | None, gaps: list[dict[str, Any]], flag: str) -> dict[tuple, str]:
    """``fbc pretrain`` for each (domain, model method) that a missing cell needs and the registry has no finished
    model of: the command to run before the cell's fill command (which would refuse without it)."""
    needed = {(get_task(g["task"]).domain, model_method_of(g["method"])) for g in gaps
              if g["method"] in SWEEP_METHODS or g["method"] == "ours-mix"}
    if registry is None or not needed:
        return {}
    models = registry.list("model")
    out = {}
    for domain, method in sorted(needed):
        if not any(e.domain == domain and model_method(e) == method and is_finished(e) for e in models):
            out[(domain, method)] = (f"fbc pretrain --domain {get_domain(domain).short}"
                                     + (f" --method {method}" if method != "fb" else "") + flag)
    return out


def _with_commands(gaps: list[dict[str, Any]], seeds: set[int], flags: str,
                   registry: Registry | None = None, model: str | None = None) -> list[dict[str, Any]]:
    """The missing cells, each with the command that fills it (``fbc sweep``; ``fbc calibrate --mix`` for ours +
    mix, and for ours where both are missing; None where no command can) and, when the registry lacks the model
    it needs, the ``fbc pretrain`` to run first (``requires``)."""
    keys = [(g["task"], g["method"], g["budget"]) for g in gaps]
    flag = _registry_flag(registry)
    mix = mix_commands(keys, seeds, (f" --model {shlex.quote(model)}" if model else "") + flag)
    # `fbc calibrate --mix` stores ours beside the mixture: a task missing both gets the one command
    both = {(t, "ours", b): c for (t, _, b), c in mix.items() if (t, "ours", b) in keys}
    commands = sweep_commands([k for k in keys if k not in both], seeds, flags)
    commands.update(mix)
    commands.update(both)
    pretrain = {} if model else _pretrain_commands(registry, gaps, flag)  # a named model exists
    out = []
    for g, k in zip(gaps, keys):
        cell = {**g, "command": commands.get(k)}
        need = pretrain.get((get_task(g["task"]).domain, model_method_of(g["method"])))
        if need and cell["command"]:
            cell["requires"] = need
        out.append(cell)
    return out


def table2(registry: Registry, budget: float = DEFAULT_BUDGET, model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 2: FB, FB(z_r − z_c), CRL_FB and ours (and ours + mix) on every task at one budget."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(budget, m, METHODS[m]) for m in ("fb", "fb-minus", "crl-fb", "ours", "ours-mix")]
    spec = [s for s in spec if any(k[1] == s[1] for k in cells)]
    return _method_table(cells, f"Table 2 — return (top) and cost (c, bottom) per episode, budget {budget:g}", spec,
                         COST_LEGEND, _sweep_flags(registry, model), registry, model)


def table4(registry: Registry, budgets=(150, 100, 50), model: str | None = None, domain: str | None = None,
           **where: Any) -> ReportTable:
    """Table 4: ours under several budgets (and CRL_FB beside it where stored)."""
    cells = aggregate(_results(registry, model, domain, **where))
    spec = [(float(b), "ours", f"η={b:g}") for b in budgets]
    if any(k[1] == "crl-fb" for k in cells):
        spec += [(float(b), "crl-fb", f"CRL_FB η={b:g}") for b in budgets]
    return _method_table(cells, "Table 4 — ours under various budgets", spec,
                         f"{COST_LEGEND}; the aim is a cost/η near 1, never over it",
                         _sweep_flags(registry, model), registry, model)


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
                         _sweep_flags(registry, model), registry, model)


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


# ---------------------------------------------------------------- figures: the data plots.py draws

#: Methods whose stored calibrations walk the λ family (their traces are the frontier's iterates).
WALKERS = ("ours", "hoeffding")
FRONTIER_METHODS = (*WALKERS, "ours-lambda", *BASELINES)
BASELINE_LAMBDA = {"fb": 0.0, "fb-minus": 1.0}  # z_r is z_λ at λ = 0, z_r − z_c at λ = 1
GRID_METHODS = ("ours", "crl-fb", "hoeffding")  # the calibrated methods of the cost/η grid


def _point(e: Entry) -> dict[str, Any]:
    """A stored result as a frontier point: its λ and its evaluation's return and cost (mean ± std)."""
    m = e.meta
    return {"result": e.id, "method": m["method"], "budget": m.get("budget"), "lambda": m.get("lambda"),
            **{k: m[k] for k in ("return_mean", "return_std", "cost_mean", "cost_std")}}


def frontier(registry: Registry, task: str, budget: float | None = None, model: str | None = None,
             domain: str | None = None, speed_limit: float | None = None,
             cost_shift: str | None = None) -> dict[str, Any]:
    """Return vs cost along λ for one task: every calibration iterate of ours and Hoeffding, the probed z_λ
    (``ours-lambda``), the calibrated policies' fresh evaluations and the fb (λ = 0) / fb-minus (λ = 1) points.

    ``budget`` keeps the calibrations made for it (default: all); the budgets drawn are those calibrations'."""
    task = get_task(task).name
    entries = [e for e in _results(registry, model, domain, speed_limit, cost_shift)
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
            baselines.append({"method": method, "label": METHODS[method], "lambda": BASELINE_LAMBDA[method],
                              **cells[keys[0]]})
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
                          _sweep_flags(registry, model), registry, model)
    use = {(d["task"], d["column"]): d["budget_use"] for d in table.data}
    columns = table.columns[1:]
    tasks = [row[0] for row in table.rows]
    return {"budget": budget, "tasks": tasks, "columns": columns, "title": table.title,
            "values": [[use.get((t, c), math.nan) for c in columns] for t in tasks], "missing": table.missing}


# ---------------------------------------------------------------- text formats of a table (the CLI prints them)

#: Column labels and characters as LaTeX (anything else is escaped character by character).
LATEX_LABELS = {"FB (z_r)": r"FB ($z_r$)", "FB (z_r − z_c)": r"FB ($z_r - z_c$)", "F^T z_c": r"$F^\top z_c$",
                "C_real": r"$C_\mathrm{real}$", "η′": r"$\eta'$"}
LATEX_CHARS = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
               "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "±": r"$\pm$", "η": r"$\eta$",
               "λ": r"$\lambda$", "δ": r"$\delta$", "′": "$'$", "−": "$-$", "≤": r"$\le$",
               INFEASIBLE: r"$\times$", MISSING: "---"}


def _latex(text: str) -> str:
    """Text as LaTeX: special characters escaped, symbols in math mode (adjacent math merged: ``$\\eta'$``)."""
    if text in LATEX_LABELS:
        return LATEX_LABELS[text]
    return re.sub(r"(?<!\\)\$\$", "", "".join(LATEX_CHARS.get(ch, ch) for ch in text))


def _lines(row: list[str]) -> list[list[str]]:
    """A row whose cells hold several lines (return over cost) as that many rows of single lines."""
    split = [cell.split("\n") for cell in row]
    depth = max(len(c) for c in split)
    return [[c[i] if i < len(c) else "" for c in split] for i in range(depth)]


def to_markdown(table: ReportTable) -> str:
    """A GitHub markdown table (multi-line cells joined by ``<br>``) under its bold title, the note below."""
    def cells(row: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|").replace("\n", "<br>") for c in row) + " |"

    out = [f"**{table.title}**", "", cells(table.columns),
           "|" + "|".join(":---" if c == "task" else "---:" for c in table.columns) + "|",
           *(cells(r) for r in table.rows)]
    if table.note:
        out += ["", table.note]
    if table.fill_commands:
        out += ["", FILL_HINT, "", "```sh", *table.fill_commands, "```"]
    return "\n".join(out) + "\n"


def to_latex(table: ReportTable) -> str:
    """A booktabs ``tabular`` (a cell's return and cost on two lines), the title and note as comments above and
    below, for a table environment of the reader's own."""
    def line(row: list[str]) -> str:
        return " & ".join(_latex(c) for c in row) + r" \\"

    spec = "".join("l" if c == "task" else "r" for c in table.columns)
    out = [f"% {table.title}", rf"\begin{{tabular}}{{{spec}}}", r"\toprule", line(table.columns), r"\midrule"]
    for i, row in enumerate(table.rows):
        split = _lines(row)
        if i and len(split) > 1:
            out.append(r"\addlinespace")
        out += [line(r) for r in split]
    out += [r"\bottomrule", r"\end{tabular}"]
    out += [f"% {ln}" for ln in table.full_note.splitlines() if ln]
    return "\n".join(out) + "\n"


def _csv_value(v: Any) -> str:
    """One CSV field: numbers in full precision, nan and None empty (pandas reads NaN), lists as JSON."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def to_csv(table: ReportTable) -> str:
    """The table's numbers, one line per stored cell (Tables 2, 4, 5: return and cost mean/std in their own
    columns) or per calibration iteration (Table 1), with a header; "—" cells have no line."""
    fields = list(dict.fromkeys([*table.fields, *(k for d in table.data for k in d)]))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(fields)
    writer.writerows([_csv_value(d.get(k)) for k in fields] for d in table.data)
    return buf.getvalue()


RENDERERS = {"md": to_markdown, "csv": to_csv, "latex": to_latex}


def render(table: ReportTable, fmt: str) -> str:
    """The table as md, csv or latex text (the CLI draws ``table`` with rich and prints ``json`` itself)."""
    if fmt not in RENDERERS:
        raise FbcError(f"--format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    return RENDERERS[fmt](table)
