"""Match the grid against the registry: which cells are stored already (skipped), which run, on which model.

An evaluation cell is stored when a result of the same task, method, budget (none for the baselines), seed,
model, speed limit, episode counts and precision exists — whoever made it (a sweep, ``fbc calibrate``,
``fbc evaluate``), so a killed sweep continues where it stopped and a sweep over the shipped registry runs only
what is missing.
An evaluation cell's default model is the newest *finished* model of its domain and method (an interrupted run is
used only when named with ``--models``). A pretraining cell is done when a model of the same spec (all fields but
those ``--resume`` may change) on the same dataset has trained all its steps; a shorter one is resumed (unless
another live process is training it); otherwise a new run starts.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Optional

from fbconstrain.envs import get_domain, get_task
from fbconstrain.envs.costs import resolve_cost, stored_cost
from fbconstrain.errors import SpecError
from fbconstrain.inference.spec import DEFAULT_PRECISION
from fbconstrain.registry import Entry, Registry
from fbconstrain.results import pretraining_method
from fbconstrain.sweep.grid import UNBUDGETED, Cell, SweepSpec, expand

#: The precision of a result that does not record one: fp32, in which such results were made — not the cell a
#: sweep at the default precision would make.
LEGACY_PRECISION = "fp32"

#: What a planned cell will do.
RUN, SKIP, RESUME = "run", "skip", "resume"


@dataclass(frozen=True)
class PlannedCell:
    cell: Cell
    action: str  # run | skip | resume
    existing: Optional[str] = None  # the stored result or model that makes it skip (or that it resumes)


def _explicit_models(registry: Registry, spec: SweepSpec) -> dict[tuple[str, str], str]:
    """``--models``: (domain, method kind) → model id; two for the same pair are refused."""
    from fbconstrain.fb.checkpoint import model_method

    chosen: dict[tuple[str, str], str] = {}
    for ref in spec.models:
        entry = registry.resolve(ref, "model")
        key = (entry.domain, model_method(entry))
        if key in chosen:
            raise SpecError(f"--models gives two {get_domain(key[0]).short} models trained with --method "
                            f"{key[1]}: {chosen[key]} and {entry.id}")
        chosen[key] = entry.id
    return chosen


def cell_cost(task: str, spec: SweepSpec) -> str:
    """The canonical cost of a cell: the sweep's ``--cost`` on the task's domain (default: its velocity cost)."""
    domain = get_task(task).domain
    key = (domain, spec.cost)
    if key not in _COSTS:  # a user's cost is imported and probed once per domain
        _COSTS[key] = resolve_cost(get_domain(domain), spec.cost).spec
    return _COSTS[key]


_COSTS: dict[tuple[str, Optional[str]], str] = {}


def cell_signature(cell: Cell, spec: SweepSpec) -> tuple:
    """What identifies an evaluation cell's stored result."""
    calibrated = cell.method not in UNBUDGETED
    return (cell.task, cell.method, cell.budget, cell.seed, cell.model, cell_cost(str(cell.task), spec),
            spec.eval_episodes,
            spec.episodes if cell.method in ("ours", "crl-fb") else None,
            spec.init_states if calibrated else None, DEFAULT_PRECISION)


def result_signature(entry: Entry) -> tuple:
    """The same tuple read from a stored result (see :func:`cell_signature`)."""
    m, s = entry.meta, entry.spec
    method = m.get("method")
    budget = None if method in UNBUDGETED or m.get("budget") is None else float(m["budget"])
    return (m.get("task"), method, budget, entry.seed, m.get("model"), stored_cost(m), m.get("episodes"),
            s.get("episodes") if method in ("ours", "crl-fb") else None,
            s.get("init_states") if method not in UNBUDGETED else None,
            m.get("precision", LEGACY_PRECISION))


def _stored_results(registry: Registry) -> dict[tuple, str]:
    out: dict[tuple, str] = {}
    for e in registry.list("result"):
        if "return_mean" in e.meta:  # an evaluated policy (not a bare bisection)
            out[result_signature(e)] = e.id
    return out


def plan_evaluate(registry: Registry, spec: SweepSpec) -> list[PlannedCell]:
    """Resolve each cell's model (refusing a grid whose models are missing) and mark the stored cells."""
    from fbconstrain.inference.session import resolve_model

    explicit = _explicit_models(registry, spec)
    models: dict[tuple[str, str], str] = {}
    cells = []
    for cell in expand(spec):
        task = get_task(str(cell.task))
        key = (task.domain, pretraining_method(cell.method))
        if key not in models:
            models[key] = resolve_model(registry, task.name, explicit.get(key), key[1], flag="--models").id
        cells.append(replace(cell, model=models[key]))
    stored = _stored_results(registry)
    return [PlannedCell(c, SKIP, stored[sig]) if (sig := cell_signature(c, spec)) in stored else PlannedCell(c, RUN)
            for c in cells]


def pretrain_spec(spec: SweepSpec, cell: Cell) -> Any:
    """The pretraining spec of a cell: preset < the sweep's ``pretrain`` fields < seed and method; ``auto``
    precision resolved on this machine, as the run stores it (so a finished run matches and is skipped)."""
    from fbconstrain.fb.spec import resolve_spec
    from fbconstrain.fb.runs import stored_spec

    return stored_spec(resolve_spec(str(cell.domain), preset=spec.preset,
                                    overrides={**spec.pretrain, "seed": cell.seed, "method": cell.method}))


def plan_pretrain(registry: Registry, spec: SweepSpec) -> list[PlannedCell]:
    """Each (domain, method, seed): done (skip), resumable (resume) or new (run), on the domain's newest dataset.
    Which stored model is a run of the cell is :func:`fbconstrain.fb.runs.same_run`, the rule ``fbc pretrain``
    uses to continue an interrupted run."""
    from fbconstrain.fb.datasets import find_dataset
    from fbconstrain.fb.runs import matching_runs, resumable

    planned = []
    datasets: dict[str, str] = {}
    for cell in expand(spec):
        domain = str(cell.domain)
        if domain not in datasets:
            datasets[domain] = find_dataset(registry, domain).id  # one line naming `fbc collect` when absent
        run_spec = pretrain_spec(spec, cell)
        runs = matching_runs(registry, domain, run_spec, datasets[domain])
        cell = replace(cell, dataset=datasets[domain])
        done = [e for e in runs if int(e.meta.get("step", 0)) >= int(run_spec.steps)]
        open_runs = [e for e in runs if resumable(e, int(run_spec.steps))]  # a slim copy has no optimizer state
        if done:
            planned.append(PlannedCell(replace(cell, model=done[-1].id), SKIP, done[-1].id))
        elif open_runs:
            planned.append(PlannedCell(replace(cell, model=open_runs[-1].id), RESUME, open_runs[-1].id))
        else:
            planned.append(PlannedCell(cell, RUN))
    return planned


def plan(registry: Registry, spec: SweepSpec) -> list[PlannedCell]:
    """The grid with what each cell will do; raises (nothing written) when the grid cannot run."""
    return plan_pretrain(registry, spec) if spec.stage == "pretrain" else plan_evaluate(registry, spec)
