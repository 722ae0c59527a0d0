"""Report cells: the stored results of one (task, method, budget) aggregated per run (the newest of each
(model, embedding, seed)), and the constants every table shares."""

from __future__ import annotations

import math

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fbconstrain.envs.costs import stored_cost
from fbconstrain.errors import FbcError

from fbconstrain.registry import Entry, Registry
from fbconstrain.results import BASELINES, METHODS


TABLES = (1, 2, 4, 5)

DEFAULT_BUDGET = 100.0  # η of Tables 2 and 5 and of the grid figure's baselines (the paper's middle budget)
INFEASIBLE = "✗"  # marks a cell whose mean cost is over its column's budget
MISSING = "—"  # a cell with no stored result
COST_LEGEND = (f"return over c = cost per 1000-step episode (the velocity cost: steps over the speed limit); "
               f"{INFEASIBLE} = over the column's budget η; (0.57η) = cost / η of a calibrated method")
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
    """Why these results may not share a cell or a figure: several costs (speed limits, for the velocity cost), or
    (for the methods that depend on the cost embedding) several cost shifts; None when they agree."""
    costs = sorted({c for c in map(stored_cost, metas) if c is not None})
    shifts = sorted({str(m.get("cost_shift", "none")) for m in metas if m.get("method") in SHIFTED})
    if len(costs) <= 1 and len(shifts) <= 1:
        return None
    if len(costs) > 1 and not all(c.startswith("velocity:") for c in costs):
        return f"{what} mixes results of costs {', '.join(costs)}: choose one with --cost"
    limits = sorted({float(c.split(":")[1]) for c in costs})
    detail = (f"speed limits {', '.join(f'{v:g}' for v in limits)} m/s" if len(limits) > 1
              else f"cost shifts {', '.join(shifts)}")
    return f"{what} mixes results at {detail}: choose one with --speed-limit / --cost-shift"


def run_key(e: Entry, result_ids: set[str] = frozenset()) -> tuple:
    """What makes two stored results the same run of a cell: model, embedding (the inputs that are not results,
    such as a re-evaluated calibration), seed, cost, cost shift and policy. A re-run or re-evaluation of a run
    replaces it (the newest counts), whatever its other settings."""
    m = e.meta
    inputs = tuple(i for i in e.inputs if i not in result_ids and i != m.get("calibration"))
    return (m.get("model"), inputs, e.seed, stored_cost(m), str(m.get("cost_shift", "none")), m.get("policy"))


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
             cost_shift: str | None = None, cost: str | None = None) -> list[Entry]:
    """The stored results to tabulate: of ``model``/``domain``, and at ``speed_limit`` / ``cost_shift`` / ``cost``
    (a canonical spec, :func:`~fbconstrain.envs.costs.canonical_spec`) if given."""
    entries = registry.list("result", domain)
    if model:
        entries = [e for e in entries if e.meta.get("model") == model]
    if speed_limit is not None:
        entries = [e for e in entries if e.meta.get("speed_limit") is not None
                   and math.isclose(float(e.meta["speed_limit"]), speed_limit)]
    if cost_shift is not None:
        entries = [e for e in entries if e.meta.get("method") not in SHIFTED or e.meta.get("cost_shift") == cost_shift]
    if cost is not None:
        entries = [e for e in entries if stored_cost(e.meta) == cost]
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
