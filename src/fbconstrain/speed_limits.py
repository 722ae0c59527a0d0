"""Choosing a domain's speed limit by a stated rule, from the speeds its unconstrained FB policies reach.

Safety-Gymnasium sets velocity thresholds from the speed an unconstrained agent reaches; we do the same
(docs/tasks-and-costs.md, "Choosing a limit by a stated rule"): the default limit is the largest (two
significant figures, rounded down) at which FB's mean episode cost exceeds the budget η (100 steps over the
limit per 1000-step episode) on at least half of the domain's tasks — so the constraint binds — while a policy that
meets every budget exists (the zero action stands still or comes to rest; its cost is reported).

For one task, FB's mean cost at limit L is (1/E)·#{(episode, step): v > L}; it exceeds η exactly when L is
below the m-th largest recorded speed, m = ⌊η·E⌋ + 1. That speed is the task's *binding limit* L_t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fbconstrain.envs.cost import indicator_cost
from fbconstrain.errors import SpecError
from fbconstrain.evaluate import EpisodeStats, RolloutPool
from fbconstrain.records import Record

RULE_BUDGET = 100.0  # η the rule is stated for (the paper's middle budget)
RULE_SHARE = 0.5  # share of the domain's tasks on which FB must violate η


def binding_limit(speeds: np.ndarray, budget: float = RULE_BUDGET) -> float:
    """The speed L_t below which the mean episode cost of these (episodes, steps) speeds exceeds ``budget``."""
    v = np.asarray(speeds, dtype=np.float64)
    if v.ndim != 2 or v.size == 0:
        raise SpecError("speeds must be a non-empty (episodes, steps) array")
    m = int(math.floor(budget * v.shape[0])) + 1
    if m > v.size:
        return 0.0  # even a limit of 0 leaves at most η steps over it per episode
    return float(np.sort(v, axis=None)[::-1][m - 1])


def mean_cost(speeds: np.ndarray, limit: float) -> float:
    """Mean over episodes of the steps over ``limit`` (the indicator cost of every recorded step)."""
    return float(indicator_cost(speeds, limit).sum(axis=1).mean())


def round_down(x: float, digits: int = 2) -> float:
    """``x`` rounded down to ``digits`` significant figures (0 stays 0)."""
    if x <= 0:
        return 0.0
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(x)))
    return math.floor(x * scale * (1 + 1e-12)) / scale


@dataclass
class LimitChoice(Record):
    """The chosen limit with, per task, the binding limit, FB's cost and the standing policy's cost at it."""

    domain: str
    budget: float
    share: float
    limit: float
    tasks: dict[str, dict[str, float]] = field(default_factory=dict)


def choose_limit(domain: str, fb_speeds: dict[str, np.ndarray], still_speeds: dict[str, np.ndarray],
                 budget: float = RULE_BUDGET, share: float = RULE_SHARE) -> LimitChoice:
    """Apply the rule of the module docstring to FB's recorded speeds per task (and the standing policy's)."""
    if not fb_speeds:
        raise SpecError("need FB speeds of at least one task")
    limits = {t: binding_limit(v, budget) for t, v in fb_speeds.items()}
    k = max(1, math.ceil(share * len(limits)))
    chosen = round_down(sorted(limits.values(), reverse=True)[k - 1])
    tasks = {}
    for t, v in fb_speeds.items():
        still = still_speeds.get(t)
        tasks[t] = {"binding_limit": limits[t], "fb_cost": mean_cost(v, chosen),
                    "fb_speed_p50": float(np.median(v)), "fb_speed_p90": float(np.quantile(v, 0.9)),
                    "still_cost": mean_cost(still, chosen) if still is not None else math.nan}
    return LimitChoice(domain, float(budget), float(share), chosen, tasks)


def record_speeds(pool: RolloutPool, policy: Any, episodes: int, seed: int) -> EpisodeStats:
    """Episodes of ``policy`` on the pool's task with every step's speed kept (``.speeds``, (episodes, steps))."""
    return pool.run(policy, episodes, seed, record_speeds=True)
