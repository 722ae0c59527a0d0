"""Algorithm 3: calibration with a Hoeffding stopping rule (paper Remark 5.1, A.1 Alg. 3, A.4.2).

For n episodes of one fixed policy with costs in [0, C_max], |C̄ − E C| ≤ ε = C_max·sqrt(log(2/δ)/(2n))
with probability ≥ 1 − δ (Alg. 3 line 15). The loop (lines 3–21):
  bisect at η′ → λ; deploy π_{z_λ}; ε from the episode count of *this* λ;
  C̄ > η + ε → decrease η′ by s (line 17); C̄ ≤ η − ε → certified, stop (line 21);
  otherwise undecided → keep η′, so the same λ is deployed again with more episodes.
How n grows (the paper starts from n = 0 and leaves the growth open): the episodes of one λ are pooled;
a λ's first visit deploys ``episodes_init`` episodes; each further visit deploys as many episodes as it
already has (``growth="double"``: n = n0, 2n0, 4n0, …) or ``episodes_init`` more (``growth="add"``).
The step s is a quarter of the reachable latent span Ĉ(0) − Ĉ(Λ) unless given (as in Algorithm 2's
paper rule; line 19's increase never happens before the stop, so s stays constant). A decrease starts from
min(η′, Ĉ(0)): above Ĉ(0) every η′ gives λ = 0, and latent costs can lie far below η (even negative:
docs/inference.md §5), so the literal walk from η′ = η would never leave λ = 0.
The loop ends certified, or when the episode allowance ``max_episodes`` runs out ("allowance"): then the
tested λ with the smallest upper bound C̄ + ε is returned, flagged not certified.
Futility (``futility=True``, default; False is the paper literally): an undecided λ whose certification
is out of reach — C̄ ≥ η, or the n that ε ≤ η − C̄ needs exceeds what the allowance can still give this λ —
is treated like line 17 (decrease η′). Literally, a policy whose true cost sits at η is re-deployed until
the allowance runs out. Only the "certified" decision carries the 1 − δ guarantee, and futility does not
touch it.
Caveat: the test is repeated after every batch (optional stopping); ``spend_delta=True`` spends δ over
the looks (δ_k = 6δ/(π² k²), Σ δ_k = δ), which keeps the 1 − δ guarantee valid under repeated testing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from fbconstrain.errors import SpecError
from fbconstrain.inference.spec import check_budget
from fbconstrain.inference.calibration.online import BisectFn, DeployFn, check_stats
from fbconstrain.records import Record
from fbconstrain.inference.spec import HoeffdingSpec, default
from fbconstrain.inference.calibration.threshold_rules import initial_step
from fbconstrain.progress import ProgressFn
from fbconstrain.seeds import episode_seed

GROWTHS = ("double", "add")


def validate_hoeffding(delta: float, cost_max: float) -> None:
    """δ must lie in (0, 1) and C_max must be finite and > 0."""
    if not (math.isfinite(delta) and 0.0 < delta < 1.0):
        raise SpecError(f"delta must be in (0, 1), got {delta}")
    if not (math.isfinite(cost_max) and cost_max > 0):
        raise SpecError(f"cost_max must be finite and > 0, got {cost_max}")


def hoeffding_radius(n: int, cost_max: float, delta: float) -> float:
    """ε = C_max·sqrt(log(2/δ)/(2n)) (Alg. 3 line 15); +inf for n = 0."""
    validate_hoeffding(delta, cost_max)
    if n < 0:
        raise SpecError(f"episode count must be ≥ 0, got {n}")
    if n == 0:
        return math.inf
    return cost_max * math.sqrt(math.log(2.0 / delta) / (2.0 * n))


def episodes_needed(margin: float, cost_max: float, delta: float) -> int:
    """Smallest n with ε ≤ margin: n ≥ C_max²·log(2/δ)/(2·margin²) (how long certification takes at best)."""
    validate_hoeffding(delta, cost_max)
    if not (math.isfinite(margin) and margin > 0):
        raise SpecError(f"margin must be finite and > 0, got {margin}")
    return math.ceil(cost_max**2 * math.log(2.0 / delta) / (2.0 * margin**2) - 1e-9)


@dataclass
class HoeffdingStep(Record):
    """One outer iteration of Algorithm 3."""

    iteration: int
    threshold: float
    lam: float
    latent_cost: float
    latent_reward: float
    new_episodes: int
    episodes: int
    cost: float
    ret: float
    epsilon: float
    delta: float
    decision: str  # "decrease" | "certified" | "undecided" | "futile" (decrease by the futility rule)


@dataclass
class HoeffdingResult(Record):
    """Returned λ with its pooled estimates, whether it is certified, why the loop stopped, and the trace."""

    budget: float
    delta: float
    cost_max: float
    lam: float
    threshold: float
    certified: bool
    stop_reason: str  # "certified" | "allowance"
    cost: float
    ret: float
    epsilon: float
    episodes: int
    episodes_used: int
    growth: str
    trace: list[HoeffdingStep] = field(default_factory=list)

    def derived(self) -> dict[str, Any]:
        return {"upper_bound": self.cost + self.epsilon}


def hoeffding_calibrate(
    budget: float,
    deploy: DeployFn,
    bisect_fn: BisectFn,
    *,
    cost_max: float,
    delta: float = default(HoeffdingSpec, "delta"),
    max_episodes: int = default(HoeffdingSpec, "max_episodes"),
    episodes_init: int = default(HoeffdingSpec, "episodes_init"),
    growth: str = default(HoeffdingSpec, "growth"),
    step: Optional[float] = None,
    spend_delta: bool = default(HoeffdingSpec, "spend_delta"),
    futility: bool = default(HoeffdingSpec, "futility"),
    seed: int = 0,
    progress: Optional[ProgressFn] = None,
) -> HoeffdingResult:
    """Algorithm 3 (module docstring): stop when C̄ ≤ η − ε, or report that the allowance ran out."""
    eta = check_budget(budget)
    validate_hoeffding(delta, cost_max)
    if episodes_init < 1 or max_episodes < episodes_init:
        raise SpecError(f"need 1 ≤ episodes_init ({episodes_init}) ≤ max_episodes ({max_episodes})")
    if growth not in GROWTHS:
        raise SpecError(f"unknown growth {growth!r}; choose from {GROWTHS}")
    if step is not None and not (math.isfinite(step) and step > 0):
        raise SpecError(f"step must be finite and > 0, got {step}")

    threshold = eta  # Alg. 3 line 2
    pool: dict[float, tuple[list[float], list[float]]] = {}
    cache: dict[float, Any] = {}
    trace: list[HoeffdingStep] = []
    used, k, s = 0, 0, step
    stop = "allowance"
    while used < max_episodes:
        k += 1
        res = cache.get(threshold) or bisect_fn(threshold)
        cache[threshold] = res
        if s is None:
            s = initial_step((float(res.cost_at_max), float(res.cost_at_zero)), eta)
        lam = float(res.lam)
        costs, rets = pool.setdefault(lam, ([], []))
        have = len(costs)
        new = episodes_init if have == 0 or growth == "add" else have
        new = min(new, max_episodes - used)
        r, c = check_stats(deploy(lam, new, episode_seed(seed, k)), new)
        if np.any(c < -1e-9) or np.any(c > cost_max * (1 + 1e-9)):
            raise SpecError(f"an episode cost lies outside [0, cost_max = {cost_max}]: the Hoeffding bound needs bounded costs")
        costs.extend(c.tolist())
        rets.extend(r.tolist())
        used += new
        n = len(costs)
        d_k = delta * 6.0 / (math.pi**2 * k**2) if spend_delta else delta
        eps = hoeffding_radius(n, cost_max, d_k)
        c_bar = float(np.mean(costs))
        if c_bar > eta + eps:
            decision = "decrease"
        elif c_bar <= eta - eps:
            decision = "certified"
        else:
            decision = "undecided"
            if futility:
                room = n + (max_episodes - used)  # the most episodes this λ could still reach
                if c_bar >= eta or episodes_needed(eta - c_bar, cost_max, d_k) > room:
                    decision = "futile"
        trace.append(HoeffdingStep(k, threshold, lam, float(res.latent_cost), float(res.latent_reward), new, n,
                                   c_bar, float(np.mean(rets)), eps, d_k, decision))
        if progress is not None:
            progress(used, max_episodes, {"lambda": lam, "cost": c_bar, "eps": eps})
        if decision == "certified":
            stop = "certified"
            break
        if decision in ("decrease", "futile"):
            # Alg. 3 line 17, from min(η′, Ĉ(0)): every η′ ≥ Ĉ(0) gives λ = 0 (Alg. 1), so stepping down from an
            # η′ above Ĉ(0) would redeploy λ = 0 until the allowance ran out (docs/inference.md, Algorithm 3)
            threshold = min(threshold, float(res.cost_at_zero)) - s

    if stop == "certified":
        last = trace[-1]
        return HoeffdingResult(eta, delta, cost_max, last.lam, last.threshold, True, stop, last.cost, last.ret,
                               last.epsilon, last.episodes, used, growth, trace)
    # allowance exhausted: the tested λ whose upper confidence bound is smallest (latest visit's numbers)
    latest = {t.lam: t for t in trace}
    best = min(latest.values(), key=lambda t: (t.cost + t.epsilon, -t.ret))
    return HoeffdingResult(eta, delta, cost_max, best.lam, best.threshold, False, stop, best.cost, best.ret,
                           best.epsilon, best.episodes, used, growth, trace)
