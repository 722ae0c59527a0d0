"""Evaluation results in the registry (kind ``result``): one object per evaluated policy.

The header's ``meta`` holds the figures tables are built from — ``task``, ``method``, ``budget`` (or
``None``), ``model``, ``episodes``, ``return_mean/std``, ``cost_mean/std``, ``speed_limit`` and, for
calibrations, ``lambda`` and ``threshold`` (CRL_FB: ``kappa`` and ``eta_prime`` instead of λ); the payload holds per-episode returns and costs and, where
there is one, the calibration trace.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from fbconstrain.evaluate import EpisodeStats
from fbconstrain.registry import Registry

METHODS = {
    "fb": "FB (z_r)",
    "fb-minus": "FB (z_r − z_c)",
    "ours": "Ours",
    "ours-mix": "Ours + mix",
    "ours-lambda": "z_λ at a given λ (no calibration)",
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
