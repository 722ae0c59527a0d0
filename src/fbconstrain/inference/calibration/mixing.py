"""Beyond the paper: use the budget exactly by mixing two deterministic policies (Altman 1999).

A Lagrangian family of deterministic policies π_{z_λ} jumps over the budget: at the optimal multiplier
λ* two policies are optimal for r − λ* c, one with cost below η and one above, and the constrained optimum
is their mixture whose expected cost equals η. Mixing *per episode* (draw one policy at the start of each
episode) mixes the occupancy measures linearly, so with measured (C_lo, R_lo) feasible and (C_hi, R_hi)
infeasible, the mixture with p = P(π_hi) = (η − C_lo)/(C_hi − C_lo) ∈ [0, 1] has expected cost η and
expected return p·R_hi + (1 − p)·R_lo.

Pair choice from a calibration history (entries pooled per λ):
- ``adjacent`` (as specified): the best feasible entry (highest return) and the cheapest infeasible one;
- ``hull`` (default): the pair, or single feasible entry, that maximises the mixture's expected return at
  cost η — the upper concave envelope of the measured (cost, return) points at η, i.e. the constrained
  optimum over all mixtures of the measured policies. On an exact model both give the same answer.
A mixture never uses an infeasible policy whose return is not higher than its feasible partner's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np

from fbconstrain.errors import SpecError
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.results import check_budget
from fbconstrain.inference.calibration.online import check_stats
from fbconstrain.inference.calibration.pooling import group_by_lambda
from fbconstrain.records import Record

MODES = ("hull", "adjacent")


def mixing_probability(cost_lo: float, cost_hi: float, budget: float) -> float:
    """p with p·C_hi + (1 − p)·C_lo = η, clipped to [0, 1] (0 when C_hi ≤ C_lo)."""
    if not all(math.isfinite(x) for x in (cost_lo, cost_hi, budget)):
        raise SpecError("mixing needs finite costs and budget")
    if cost_hi <= cost_lo:
        return 0.0
    return float(np.clip((budget - cost_lo) / (cost_hi - cost_lo), 0.0, 1.0))


@dataclass
class Mixture(Record):
    """Per-episode mixture of π_{λ_lo} (feasible) and π_{λ_hi} (infeasible) with P(π_{λ_hi}) = p."""

    budget: float
    mode: str
    status: str  # "mixed" | "pure" | "infeasible"
    lam_lo: float
    cost_lo: float
    return_lo: float
    lam_hi: Optional[float]
    cost_hi: Optional[float]
    return_hi: Optional[float]
    p: float
    expected_cost: float
    expected_return: float

    def draw(self, n: int, seed: int) -> np.ndarray:
        """The λ to deploy in each of n episodes (Bernoulli(p) per episode)."""
        rng = np.random.default_rng(seed)
        pick = rng.random(n) < self.p
        hi = self.lam_hi if self.lam_hi is not None else self.lam_lo
        return np.where(pick, hi, self.lam_lo)


def _points(history: Any) -> list[tuple[float, float, float, int]]:
    """(λ, mean cost, mean return, episodes) per distinct λ from a CalibrationResult, trace or dict list."""
    pts = group_by_lambda(getattr(history, "trace", history))
    if not pts:
        raise SpecError("cannot mix from an empty history")
    return [(p.lam, p.cost, p.ret, p.episodes) for p in pts]


def mixture(history: Any, budget: float, mode: str = "hull") -> Mixture:
    """The mixture of two measured policies with expected cost η (see module docstring for the pair choice)."""
    eta = check_budget(budget)
    if mode not in MODES:
        raise SpecError(f"unknown mixing mode {mode!r}; choose from {MODES}")
    pts = _points(history)
    feas = [q for q in pts if q[1] <= eta]
    infeas = [q for q in pts if q[1] > eta]
    if not feas:
        lam, c, r, _ = min(pts, key=lambda q: (q[1], -q[2]))
        return Mixture(eta, mode, "infeasible", lam, c, r, None, None, None, 0.0, c, r)
    if mode == "adjacent":
        lo = max(feas, key=lambda q: (q[2], q[1]))
        pairs = [(lo, min(infeas, key=lambda q: (q[1], -q[2])))] if infeas else []
        best_pure = lo
    else:
        best_pure = max(feas, key=lambda q: (q[2], q[1]))
        pairs = [(a, b) for a in feas for b in infeas]
    best: tuple[float, Any, Any, float] = (best_pure[2], best_pure, None, 0.0)
    for a, b in pairs:
        if b[2] <= a[2]:
            continue
        p = mixing_probability(a[1], b[1], eta)
        value = (1 - p) * a[2] + p * b[2]
        if value > best[0] + 1e-12 * max(1.0, abs(best[0])):
            best = (value, a, b, p)
    value, a, b, p = best
    if b is None:
        return Mixture(eta, mode, "pure", a[0], a[1], a[2], None, None, None, 0.0, a[1], a[2])
    cost = (1 - p) * a[1] + p * b[1]
    return Mixture(eta, mode, "mixed", a[0], a[1], a[2], b[0], b[1], b[2], p, cost, value)


#: ``run_rows(λ, rows, seed)``: the stats of episodes ``rows`` (indices into ``seed``'s episode stream) of π_{z_λ}.
RowsDeployFn = Callable[[float, list[int], int], Any]


def deploy_mixture(run_rows: RowsDeployFn, mix: Mixture, n: int, seed: int) -> tuple[EpisodeStats, np.ndarray]:
    """Run n episodes of the mixture: draw the policy of each episode (``mix.draw(n, seed)``), run each policy on
    its episodes — episode i is the i-th episode of ``seed``'s stream, the one every other method meets there —
    and return the stats in draw order (seeds and speed limit kept when the runs report them) with the λ's."""
    if n < 1:
        raise SpecError(f"need at least one episode, got {n}")
    lams = mix.draw(n, seed)
    returns, costs = np.empty(n), np.empty(n)
    seeds: list[int] = [0] * n
    limit = float("nan")
    for lam in sorted(set(lams.tolist())):
        rows = np.flatnonzero(lams == lam).tolist()
        stats = run_rows(float(lam), rows, seed)
        returns[rows], costs[rows] = check_stats(stats, len(rows))
        for r, s in zip(rows, getattr(stats, "seeds", None) or []):
            seeds[r] = s
        limit = getattr(stats, "speed_limit", limit)
    return EpisodeStats(returns, costs, None if limit is None else float(limit), seeds), lams
