"""Pooling of a calibration history per λ and the selection of Algorithm 2 line 23 (docs/inference.md §4).

All episodes of one λ are pooled; across λ an isotonic (non-increasing in λ) least-squares fit smooths the
measured cost, since a larger λ should buy a cheaper policy. Selections:

- ``closest``: Alg. 2 line 23 literally — the feasible entry (C̄ ≤ η) with C̄ closest to η;
- ``safe`` (default): the λ whose fit's upper bound fit + z·σ̂/√n_block ≤ η (z = 1.645: a one-sided 95 %
  normal bound; σ̂ the pooled per-episode spread) with the highest fit. With no such λ each λ is judged by
  its own episodes alone (:func:`own_estimates`) and the lowest own bound is returned, flagged infeasible
  unless that bound meets η.
- ``best`` (beyond the paper, for a family whose return is not monotone in its cost — a frontier's cliff): each
  λ judged by its own episodes (:func:`own_estimates`), the highest mean return among the λ whose own bound
  mean + z·σ_pe/√n_λ is ≤ η; with none, the lowest own bound, as ``safe``.

When the measurements contradict monotonicity — some λ_j > λ_i costs more than λ_i by over
:data:`MONOTONE_Z` standard errors of pure replication error — pooling would hide a cheap λ among dearer
ones above it, so the per-λ means and their own bounds are used instead (:func:`cost_increases`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Optional, Sequence, get_args

import numpy as np

from fbconstrain.errors import SpecError
from fbconstrain.inference.spec import SAFE_Z, Selection

SELECTIONS = get_args(Selection)


def isotonic_blocks(y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Weighted least-squares fit non-increasing in index order (pool-adjacent-violators).

    Returns the fit, the total weight of each point's pooled block, and the number of blocks.
    """
    blocks: list[list[float]] = []  # [mean, weight, count]
    for yi, wi in zip(y, w):
        blocks.append([float(yi), float(wi), 1])
        while len(blocks) > 1 and blocks[-2][0] < blocks[-1][0]:
            m2, w2, c2 = blocks.pop()
            m1, w1, c1 = blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2, c1 + c2])
    if not blocks:
        return np.zeros(0), np.zeros(0), 0
    fit = np.concatenate([np.full(int(c), m) for m, _, c in blocks])
    weight = np.concatenate([np.full(int(c), bw) for _, bw, c in blocks])
    return fit, weight, len(blocks)


@dataclass
class PooledPoint:
    """All episodes of one λ: mean cost/return, episode count, the isotonic cost fit and its upper bound
    (fit + z·σ̂/√(episodes of the fit's block)), latent cost, last η′."""

    lam: float
    cost: float
    ret: float
    episodes: int
    cost_fit: float
    cost_ucb: float
    latent_cost: float
    threshold: float
    isotonic: bool = True  # False: the measured cost contradicted monotonicity; cost_fit is the per-λ mean


MONOTONE_Z = 3.0  # standard errors by which a larger λ must cost more before monotonicity is rejected


def _spread(entries: Sequence[Any], centre: dict[float, float], blocks: int) -> float:
    """Per-episode cost spread: within-entry variances plus entry means around ``centre[λ]``, over N − blocks dof."""
    ss = sum(e.episodes * (getattr(e, "cost_std", 0.0) ** 2 + (e.cost - centre[float(e.lam)]) ** 2) for e in entries)
    dof = sum(int(e.episodes) for e in entries) - blocks
    return math.sqrt(ss / dof) if dof > 0 else 0.0


def cost_increases(pts: Sequence[PooledPoint], entries: Sequence[Any], z: float = MONOTONE_Z) -> tuple[bool, float]:
    """Whether some λ_j > λ_i costs significantly more than λ_i, and the pure-error per-episode spread σ_pe.

    σ_pe² pools the within-entry variances and the spread of repeated entries around their λ's mean over
    N − (number of λ's) degrees of freedom; with none (no λ measured twice) monotonicity is not rejected.
    """
    if sum(int(e.episodes) for e in entries) <= len(pts):
        return False, 0.0
    sigma = _spread(entries, {p.lam: p.cost for p in pts}, len(pts))
    for i, a in enumerate(pts):
        for b in pts[i + 1 :]:
            diff = b.cost - a.cost
            if diff > 1e-9 * max(1.0, abs(a.cost)) and diff > z * sigma * math.sqrt(1.0 / a.episodes + 1.0 / b.episodes):
                return True, sigma
    return False, sigma


def group_by_lambda(entries: Iterable[Any]) -> list[PooledPoint]:
    """One point per λ (sorted): episode-weighted mean cost and return; fit and bound start at the mean.

    Entries are trace entries (``lam``, ``cost``, ``ret``, ``episodes``…) or their stored dicts (``lambda``,
    ``return``…), so a calibration and a stored trace are pooled by the same code (Algorithm 2, mixing).
    """
    groups: dict[float, list[dict[str, float]]] = {}
    for e in entries:
        row = e if isinstance(e, dict) else {"lambda": e.lam, "cost": e.cost, "return": e.ret,
                                             "episodes": getattr(e, "episodes", 1),
                                             "latent_cost": getattr(e, "latent_cost", math.nan),
                                             "threshold": getattr(e, "threshold", math.nan)}
        if not all(math.isfinite(float(row[k])) for k in ("lambda", "cost", "return")):
            raise SpecError("history entries must have finite lambda, cost and return")
        groups.setdefault(float(row["lambda"]), []).append(row)
    pts = []
    for lam in sorted(groups):
        es = groups[lam]
        n = sum(int(e.get("episodes", 1)) for e in es)
        cost = sum(e["cost"] * e.get("episodes", 1) for e in es) / n
        ret = sum(e["return"] * e.get("episodes", 1) for e in es) / n
        last = es[-1]
        pts.append(PooledPoint(lam, cost, ret, n, cost, cost, float(last.get("latent_cost", math.nan)),
                               float(last.get("threshold", math.nan))))
    return pts


def _own(pts: list[PooledPoint], entries: Sequence[Any], z: float) -> list[PooledPoint]:
    """Judge each λ by its own episodes: fit = mean, bound = mean + z·σ_pe/√n_λ (σ_pe over N − #λ dof)."""
    sigma = _spread(entries, {p.lam: p.cost for p in pts}, len(pts))
    for p in pts:
        p.cost_fit, p.isotonic = p.cost, False
        p.cost_ucb = p.cost + z * sigma / math.sqrt(p.episodes)
    return pts


def own_estimates(entries: Sequence[Any], z: float = SAFE_Z) -> list[PooledPoint]:
    """Per-λ estimates with no pooling across λ (what the no-feasible phases use, see module docstring).

    The optimistic bound of a λ is ``2·cost − cost_ucb`` (mean − z·σ_pe/√n_λ).
    """
    pts = group_by_lambda(entries)
    return _own(pts, entries, z) if pts else pts


def pool_history(entries: Sequence[Any], z: float = SAFE_Z) -> list[PooledPoint]:
    """Group trace entries (``lam``, ``cost``, ``ret``, ``episodes``…) by λ, sorted by λ, with an isotonic fit.

    σ̂ is the per-episode cost spread: within-entry variances (``cost_std``) plus the residuals of the
    entry means around the fit, over N − (number of fit blocks) degrees of freedom (0 when N = blocks).
    When :func:`cost_increases` rejects monotonicity, each λ keeps its own mean and bound (σ̂ = σ_pe).
    """
    pts = group_by_lambda(entries)
    if not pts:
        return pts
    increases, _ = cost_increases(pts, entries)
    if increases:
        return _own(pts, entries, z)
    fit, weight, nblocks = isotonic_blocks(np.array([p.cost for p in pts]), np.array([p.episodes for p in pts], dtype=float))
    sigma = _spread(entries, {p.lam: f for p, f in zip(pts, fit)}, nblocks)
    for p, f, bw in zip(pts, fit, weight):
        p.cost_fit = float(f)
        p.cost_ucb = float(f + z * sigma / math.sqrt(bw))
    return pts


def select_point(
    trace: Sequence[Any], budget: float, select: str = "closest", z: float = SAFE_Z,
) -> tuple[int, bool, Optional[PooledPoint]]:
    """Index of the selected trace entry, whether it is feasible, and (``safe``) the estimate behind it.

    With no λ feasible under the fit, each λ is judged by its own episodes (:func:`own_estimates`): the one
    with the lowest own upper bound is returned, feasible only if that bound is within η. So a well-measured
    cheap λ is not tied with dearer λ's the isotonic fit pooled it with, and a λ with few episodes, whose
    bound is wide, counts for less than one measured often.
    """
    if not trace:
        raise SpecError("cannot select from an empty calibration history")
    if select == "closest":
        feas = [i for i, t in enumerate(trace) if t.cost <= budget]
        if feas:
            return max(feas, key=lambda i: (trace[i].cost, trace[i].ret, i)), True, None
        return min(range(len(trace)), key=lambda i: (trace[i].cost, -trace[i].ret, i)), False, None
    if select in ("safe", "best"):
        pts = pool_history(trace, z) if select == "safe" else own_estimates(trace, z)
        feas = [p for p in pts if p.cost_ucb <= budget]
        if feas:
            best = max(feas, key=(lambda p: (p.cost_fit, p.ret)) if select == "safe" else (lambda p: (p.ret, -p.cost)))
            ok = True
        else:
            best = min(own_estimates(trace, z), key=lambda p: (p.cost_ucb, -p.ret, -p.episodes))
            ok = best.cost_ucb <= budget
        idx = max(i for i, t in enumerate(trace) if t.lam == best.lam)
        return idx, ok, best
    raise SpecError(f"unknown selection rule {select!r}; choose from {SELECTIONS}")
