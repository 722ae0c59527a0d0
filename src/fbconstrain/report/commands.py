"""The commands a report prints for its missing cells: `fbc sweep`, `fbc calibrate --mix`, and the
`fbc pretrain` a cell needs first."""

from __future__ import annotations

import shlex

from collections import defaultdict

from typing import Any

from fbconstrain.envs import get_domain, get_task

from fbconstrain.fb.status import is_finished, model_method
from fbconstrain.registry import Registry, default_root
from fbconstrain.results import SWEEP_METHODS, pretraining_method
from fbconstrain.report.cells import _number, _seed_text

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


def _sweep_flags(registry: Registry, model: str | None, cost: str | None = None) -> str:
    """What a fill command adds: ``--models M`` for a table of one model, ``--cost C`` for a table of one cost,
    ``--registry PATH`` unless the table's registry is the default one (so the printed command fills this table)."""
    return ((f" --models {shlex.quote(model)}" if model else "") + _cost_flag(cost) + _registry_flag(registry))


def _cost_flag(cost: str | None) -> str:
    return f" --cost {shlex.quote(cost)}" if cost else ""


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




def _pretrain_commands(registry: Registry | None, gaps: list[dict[str, Any]], flag: str) -> dict[tuple, str]:
    """``fbc pretrain`` for each (domain, model method) that a missing cell needs and the registry has no finished
    model of: the command to run before the cell's fill command (which would refuse without it)."""
    needed = {(get_task(g["task"]).domain, pretraining_method(g["method"])) for g in gaps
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
                   registry: Registry | None = None, model: str | None = None,
                   cost: str | None = None) -> list[dict[str, Any]]:
    """The missing cells, each with the command that fills it (``fbc sweep``; ``fbc calibrate --mix`` for ours +
    mix, and for ours where both are missing; None where no command can) and, when the registry lacks the model
    it needs, the ``fbc pretrain`` to run first (``requires``)."""
    keys = [(g["task"], g["method"], g["budget"]) for g in gaps]
    flag = _registry_flag(registry)
    mix = mix_commands(keys, seeds, (f" --model {shlex.quote(model)}" if model else "") + _cost_flag(cost) + flag)
    # `fbc calibrate --mix` stores ours beside the mixture: a task missing both gets the one command
    both = {(t, "ours", b): c for (t, _, b), c in mix.items() if (t, "ours", b) in keys}
    commands = sweep_commands([k for k in keys if k not in both], seeds, flags)
    commands.update(mix)
    commands.update(both)
    pretrain = {} if model else _pretrain_commands(registry, gaps, flag)  # a named model exists
    out = []
    for g, k in zip(gaps, keys):
        cell = {**g, "command": commands.get(k)}
        need = pretrain.get((get_task(g["task"]).domain, pretraining_method(g["method"])))
        if need and cell["command"]:
            cell["requires"] = need
        out.append(cell)
    return out
