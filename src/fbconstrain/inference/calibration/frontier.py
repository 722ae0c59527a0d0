"""The λ family as one measured object: z_λ = z_r − λ·z_c deployed on a λ grid, N fresh episodes per member.

The grid starts geometric around the family's own scale λ₀ = |z_r| / |z_c| (where the two terms weigh alike;
on the shipped models the latent cost moves within about λ₀/100 … 2·λ₀, docs/inference.md §14) plus λ = 0, which
is FB itself. It is then refined where one measurement calls for another: between neighbours whose measured mean
cost crosses a budget asked for, and between the neighbours that differ most in cost and return (the family's
cliff). Every member is deployed on the same episodes (common random numbers), so neighbours differ by their
policy, not by their draws.

One frontier answers every budget with no new episode (:func:`select_member`): the selection rules of
Algorithm 2 (:mod:`~fbconstrain.inference.calibration.pooling`) read the members as a calibration history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from fbconstrain.errors import SpecError
from fbconstrain.inference.calibration.calibrate import TraceEntry
from fbconstrain.inference.calibration.online import DeployFn, check_stats
from fbconstrain.inference.calibration.pooling import select_point
from fbconstrain.progress import ProgressFn
from fbconstrain.records import Record

#: Neighbours closer than this ratio of λ are not split again (the grid's resolution in log λ).
MIN_RATIO = 1.08


@dataclass
class Member(Record):
    """One deployed member of the family: its λ, the round that added it (0: the initial grid), and the
    mean ± std of return and cost over its episodes, with the per-episode values."""

    lam: float
    round: int
    ret: float
    return_std: float
    cost: float
    cost_std: float
    episodes: int
    returns: list[float] = field(default_factory=list)
    costs: list[float] = field(default_factory=list)


@dataclass
class Frontier(Record):
    """Members sorted by λ, measured on the same ``episodes`` episodes of ``seed``'s stream."""

    budgets: list[float]
    episodes: int
    seed: int
    scale: float
    members: list[Member] = field(default_factory=list)

    def lambdas(self) -> list[float]:
        return [m.lam for m in self.members]

    def history(self) -> list[TraceEntry]:
        """The members as a calibration history (one entry per λ), which the selection rules read."""
        return [TraceEntry(iteration=i, threshold=math.nan, lam=m.lam, latent_cost=math.nan, latent_reward=math.nan,
                           cost=m.cost, cost_std=m.cost_std, ret=m.ret, return_std=m.return_std, episodes=m.episodes,
                           feasible=False, phase="frontier", bisect_status="direct", monotone=True)
                for i, m in enumerate(self.members)]


def initial_grid(scale: float, points: int, span: float) -> list[float]:
    """λ = 0 and ``points − 1`` values geometric over [scale/span, scale·span]."""
    if not (math.isfinite(scale) and scale > 0):
        raise SpecError(f"the family's scale |z_r|/|z_c| must be finite and > 0, got {scale}")
    if points < 2:
        return [0.0]
    return [0.0] + [float(x) for x in np.geomspace(scale / span, scale * span, points - 1)]


def _between(lo: float, hi: float, floor: float) -> Optional[float]:
    """The point that splits (lo, hi) in log λ (below the grid's first positive λ: a quarter of it), or None when
    the two are already within :data:`MIN_RATIO` (or below ``floor``)."""
    if lo <= 0.0:
        mid = hi / 4.0
        return mid if mid >= floor else None
    return math.sqrt(lo * hi) if hi / lo >= MIN_RATIO else None


def refinements(members: Sequence[Member], budgets: Sequence[float], count: int, floor: float) -> list[float]:
    """Up to ``count`` new λ: first between neighbours whose mean cost crosses a budget, then between those that
    differ most in cost and return (each difference over the family's range)."""
    ms = sorted(members, key=lambda m: m.lam)
    c_range = max(m.cost for m in ms) - min(m.cost for m in ms) or 1.0
    r_range = max(m.ret for m in ms) - min(m.ret for m in ms) or 1.0
    scored = []
    for a, b in zip(ms, ms[1:]):
        mid = _between(a.lam, b.lam, floor)
        if mid is None:
            continue
        gap = abs(a.cost - b.cost) / c_range + abs(a.ret - b.ret) / r_range
        crosses = any((a.cost - eta) * (b.cost - eta) < 0 for eta in budgets)
        scored.append((crosses, gap, mid))
    scored.sort(key=lambda s: (s[0], s[1]), reverse=True)
    return [mid for _, _, mid in scored[:max(0, count)]]


def member(deploy: DeployFn, lam: float, episodes: int, seed: int, round_: int) -> Member:
    """Deploy π_{z_λ} for ``episodes`` episodes of ``seed``'s stream."""
    ret, cost = check_stats(deploy(lam, episodes, seed), episodes)
    return Member(lam=float(lam), round=round_, ret=float(ret.mean()), return_std=float(ret.std()),
                  cost=float(cost.mean()), cost_std=float(cost.std()), episodes=episodes,
                  returns=ret.tolist(), costs=cost.tolist())


def measure_frontier(deploy: DeployFn, scale: float, *, budgets: Sequence[float], points: int, span: float,
                     refine: int, per_round: int, episodes: int, seed: int,
                     progress: Optional[ProgressFn] = None) -> Frontier:
    """The initial grid, then refinement rounds of up to ``per_round`` members until ``refine`` were added or no
    neighbours are left to split; ``deploy(λ, n, seed)`` runs n episodes (the same n for every member)."""
    grid = initial_grid(scale, points, span)
    total = len(grid) + refine
    out = Frontier(budgets=[float(b) for b in budgets], episodes=episodes, seed=seed, scale=float(scale))

    def add(lams: list[float], round_: int) -> None:
        for lam in lams:
            out.members.append(member(deploy, lam, episodes, seed, round_))
            if progress is not None:
                progress(len(out.members), total, {"lambda": lam, "cost": out.members[-1].cost})
        out.members.sort(key=lambda m: m.lam)

    add(grid, 0)
    added, round_ = 0, 0
    floor = (grid[1] if len(grid) > 1 else scale) / 64.0
    while added < refine:
        new = [lam for lam in refinements(out.members, out.budgets, min(per_round, refine - added), floor)
               if lam not in out.lambdas()]
        if not new:
            break
        round_ += 1
        add(new, round_)
        added += len(new)
    return out


@dataclass
class Pick(Record):
    """The member a selection rule chose for one budget, with what backs it."""

    budget: float
    select: str
    lam: float
    ret: float
    cost: float
    feasible: bool
    index: int
    episodes_at_lambda: int
    episodes_read: int
    cost_estimate: float
    return_estimate: float


def select_member(frontier: Frontier, budget: float, select: str, z: float) -> Pick:
    """Algorithm 2's selection (``closest``, ``safe``, …) on the frontier's members, with no new episode."""
    if not frontier.members:
        raise SpecError("cannot select from an empty frontier")
    idx, ok, point = select_point(frontier.history(), float(budget), select, z)
    m = frontier.members[idx]
    return Pick(budget=float(budget), select=select, lam=m.lam, ret=m.ret, cost=m.cost, feasible=bool(ok), index=idx,
                episodes_at_lambda=m.episodes, episodes_read=sum(x.episodes for x in frontier.members),
                cost_estimate=float(point.cost_fit) if point is not None else m.cost,
                return_estimate=float(point.ret) if point is not None else m.ret)


def frontier_from(record: dict[str, Any]) -> Frontier:
    """A :class:`Frontier` back from its stored record (:meth:`Frontier.to_dict`)."""
    members = [Member(lam=float(m["lambda"]), round=int(m["round"]), ret=float(m["return"]),
                      return_std=float(m["return_std"]), cost=float(m["cost"]), cost_std=float(m["cost_std"]),
                      episodes=int(m["episodes"]), returns=list(m.get("returns", [])), costs=list(m.get("costs", [])))
               for m in record["members"]]
    return Frontier(budgets=list(record["budgets"]), episodes=int(record["episodes"]), seed=int(record["seed"]),
                    scale=float(record["scale"]), members=members)
