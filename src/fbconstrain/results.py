"""Evaluation results in the registry (kind ``result``): one object per evaluated policy.

The header's ``meta`` holds the figures tables are built from — ``task``, ``method``, ``budget`` (or
``None``), ``model``, ``episodes``, ``return_mean/std``, ``cost_mean/std``, ``speed_limit`` and, for
calibrations, ``lambda`` and ``threshold`` (CRL_FB: ``kappa`` and ``eta_prime`` instead of λ); the payload holds per-episode returns and costs and, where
there is one, the calibration trace.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Literal, get_args

import numpy as np
from pydantic import AfterValidator

from fbconstrain.errors import RegistryError, SpecError
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.registry import Registry

CostShift = Literal["none", "max", "mean"]  # how ours treats the constant component of z_c (docs/inference.md)
COST_SHIFTS = get_args(CostShift)
DEFAULT_COST_SHIFT = "none"
#: The one budget rule of every command and engine that takes a budget η: finite and > 0. A cost counts steps
#: over the speed limit, so η = 0 would allow none and leave the budget use cost / η undefined.
BUDGET_RULE = "must be > 0 and finite"
BUDGET_HINT = "for almost no step over the speed limit, give a small η such as 1"


def check_budget(budget: float) -> float:
    """η must be finite and > 0 (:data:`BUDGET_RULE`); raises SpecError otherwise."""
    b = float(budget)
    if not math.isfinite(b) or b <= 0:
        raise SpecError(f"budget {BUDGET_RULE}, got {budget:g} ({BUDGET_HINT})")
    return b


def _budget(value: float) -> float:
    """:func:`check_budget` as a pydantic validator (a ValueError names the flag)."""
    try:
        return check_budget(value)
    except SpecError as exc:
        raise ValueError(str(exc).removeprefix("budget ")) from None


#: A cost budget η per episode: the one rule (finite, > 0, :data:`BUDGET_RULE`) of
#: every spec that takes one, and of the sweep's ``budgets``.
Budget = Annotated[float, AfterValidator(_budget)]

METHODS = {
    "fb": "FB (z_r)",
    "fb-minus": "FB (z_r − z_c)",
    "ours": "Ours",
    "ours-mix": "Ours + mix",
    "ours-lambda": "z_λ at a given λ (no calibration)",
    "ours-frontier": "Ours (λ read off a frontier)",
    "hoeffding": "Ours + Hoeffding",
    "crl-fb": "CRL_FB",
    "crl-fb-zero-shot": "CRL_FB zero-shot",
}


def pretraining_method(method: str) -> str:
    """The pretraining method (``fbc pretrain --method``: fb or crl-fb) whose model a deployed or stored result
    method needs: CRL_FB's own model for crl-fb and crl-fb-zero-shot, an FB model for every other (they deploy
    z_λ = z_r − λ·z_c). Three words meet here: a model's pretraining method, the method a command deploys, and
    the label a result is stored under (:data:`METHODS`)."""
    return "crl-fb" if method in ("crl-fb", "crl-fb-zero-shot") else "fb"


#: The methods deployed without a budget or a cost embedding choice: z_r, z_r − z_c.
BASELINES = ("fb", "fb-minus")
#: The result methods a grid cell of ``fbc sweep`` stores (ours-mix is made by ``fbc calibrate --mix``).
SWEEP_METHODS = ("fb", "fb-minus", "ours", "crl-fb", "hoeffding")


def budget_use(cost: float, budget: float | None) -> float | None:
    """cost / η, the share of the budget a policy spends (``None`` without a budget): the one place it is computed."""
    return float(cost) / float(budget) if budget else None


def is_feasible(cost: float, budget: float) -> bool:
    """Whether a mean cost meets the budget η (cost ≤ η): the one feasibility rule of tables and outputs."""
    return bool(float(cost) <= float(budget))


def figures(stats: EpisodeStats, budget: float | None = None) -> dict[str, Any]:
    """The figures of one evaluated policy, as every stage returns and stores them: mean ± std of return and cost
    over its episodes (``EpisodeStats.summary``) and, with a budget, ``cost_over_budget`` (:func:`budget_use`)."""
    out = stats.summary()
    if budget:
        out["cost_over_budget"] = budget_use(out["cost_mean"], budget)
    return out


def save_result(
    registry: Registry,
    *,
    domain: str,
    task: str,
    method: str,
    model: str,
    stats: EpisodeStats | None,
    seed: int,
    spec: dict[str, Any],
    inputs: list[str],
    budget: float | None = None,
    extra: dict[str, Any] | None = None,
    trace: list[dict[str, Any]] | None = None,
) -> str:
    """Store one evaluated policy (or, with ``stats=None``, a search such as a bisection); returns its id."""
    shown = figures(stats, budget) if stats is not None else {}
    meta = {"task": task, "method": method, "budget": budget, "model": model, **shown, **(extra or {})}
    with registry.create("result", domain=domain, spec=spec, seed=seed, inputs=inputs, meta=meta) as w:
        if stats is not None:
            w.file["returns"] = stats.returns
            w.file["costs"] = stats.costs
            w.file["episode_seeds"] = np.asarray(stats.seeds, dtype=np.int64)
        if trace is not None:
            w.file.attrs["trace"] = json.dumps(trace, default=float)
    return w.id


def load_trace(registry: Registry, ref: str) -> list[dict[str, Any]]:
    """The calibration trace stored with a result (empty if it has none)."""
    with registry.open(ref, "result") as f:
        raw = f.attrs.get("trace")
    return json.loads(raw) if raw else []


def save_frontier(registry: Registry, *, domain: str, record: dict[str, Any], meta: dict[str, Any], seed: int,
                  spec: dict[str, Any], inputs: list[str]) -> str:
    """Store a measured λ family (kind ``frontier``): every member's figures in the header, its per-episode
    returns and costs as (members × episodes) arrays; returns its id."""
    members = record["members"]
    shown = [{k: v for k, v in m.items() if k not in ("returns", "costs")} for m in members]
    with registry.create("frontier", domain=domain, spec=spec, seed=seed, inputs=inputs,
                         meta={**meta, **{k: v for k, v in record.items() if k != "members"}, "members": shown}) as w:
        w.file["lambdas"] = np.asarray([m["lambda"] for m in members], dtype=np.float64)
        w.file["returns"] = np.asarray([m["returns"] for m in members], dtype=np.float64)
        w.file["costs"] = np.asarray([m["costs"] for m in members], dtype=np.float64)
    return w.id


def load_frontier(registry: Registry, ref: str) -> tuple[dict[str, Any], Any]:
    """A stored frontier's record (members with their per-episode values, as :func:`save_frontier` took it) and
    its registry entry."""
    entry = registry.resolve(ref, "frontier", what="--frontier")
    meta = dict(entry.meta)
    with registry.open(entry, "frontier") as f:
        if "returns" not in f or "costs" not in f or "members" not in meta:
            raise RegistryError(f"frontier {entry.id} is corrupt: it lacks its members' episodes")
        returns, costs = np.asarray(f["returns"]), np.asarray(f["costs"])
    if returns.shape != costs.shape or len(returns) != len(meta["members"]):
        raise RegistryError(f"frontier {entry.id} is corrupt: {len(meta['members'])} members, episodes of "
                            f"{returns.shape} and {costs.shape}")
    members = [{**m, "returns": returns[i].tolist(), "costs": costs[i].tolist()} for i, m in enumerate(meta["members"])]
    return {**meta, "members": members}, entry
