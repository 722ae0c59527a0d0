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
from fbconstrain.inference.calibration.online import BisectFn, DeployFn, check_stats
from fbconstrain.records import Record
from fbconstrain.inference.spec import HoeffdingSpec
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
    spec: HoeffdingSpec,
    deploy: DeployFn,
    bisect_fn: BisectFn,
    *,
    cost_max: float,
    progress: Optional[ProgressFn] = None,
) -> HoeffdingResult:
    """Algorithm 3 (module docstring) with the δ, allowance, growth, step and seed of ``spec``: stop when
    C̄ ≤ η − ε, or report that the allowance ran out. ``cost_max`` is C_max (``spec.cost_max`` or the episode
    length, which the engine does not know)."""
    eta = float(spec.budget)
    validate_hoeffding(spec.delta, cost_max)
    threshold = eta  # Alg. 3 line 2
    pool: dict[float, tuple[list[float], list[float]]] = {}
    cache: dict[float, Any] = {}
    trace: list[HoeffdingStep] = []
    used, k, s = 0, 0, spec.step
    while used < spec.max_episodes:
        k += 1
        res = cache.get(threshold) or bisect_fn(threshold)
        cache[threshold] = res
        if s is None:
            s = initial_step((float(res.cost_at_max), float(res.cost_at_zero)), eta)
        lam = float(res.lam)
        costs, rets = pool.setdefault(lam, ([], []))
        new = min(spec.episodes_init if not costs or spec.growth == "add" else len(costs), spec.max_episodes - used)
        r, c = check_stats(deploy(lam, new, episode_seed(spec.seed, k)), new)
        if np.any(c < -1e-9) or np.any(c > cost_max * (1 + 1e-9)):
            raise SpecError(f"an episode cost lies outside [0, cost_max = {cost_max}]: the Hoeffding bound needs bounded costs")
        costs.extend(c.tolist())
        rets.extend(r.tolist())
        used += new
        d_k = spec.delta * 6.0 / (math.pi**2 * k**2) if spec.spend_delta else spec.delta
        eps = hoeffding_radius(len(costs), cost_max, d_k)
        c_bar = float(np.mean(costs))
        decision = _decide(spec, c_bar, eps, cost_max, d_k, len(costs) + (spec.max_episodes - used))
        trace.append(HoeffdingStep(k, threshold, lam, float(res.latent_cost), float(res.latent_reward), new,
                                   len(costs), c_bar, float(np.mean(rets)), eps, d_k, decision))
        if progress is not None:
            progress(used, spec.max_episodes, {"lambda": lam, "cost": c_bar, "eps": eps})
        if decision == "certified":
            break
        if decision in ("decrease", "futile"):
            # Alg. 3 line 17, from min(η′, Ĉ(0)): every η′ ≥ Ĉ(0) gives λ = 0 (Alg. 1), so stepping down from an
            # η′ above Ĉ(0) would redeploy λ = 0 until the allowance ran out (docs/inference.md, Algorithm 3)
            threshold = min(threshold, float(res.cost_at_zero)) - s
    return _result(spec, cost_max, trace, used)


def _decide(spec: HoeffdingSpec, c_bar: float, eps: float, cost_max: float, d_k: float, room: int) -> str:
    """Alg. 3's test of one look: decrease (confidently over η), certified (confidently under), else undecided —
    or, with ``spec.futility``, futile when ``room`` (the most episodes this λ could still reach) cannot certify."""
    eta = float(spec.budget)
    if c_bar > eta + eps:
        return "decrease"
    if c_bar <= eta - eps:
        return "certified"
    if spec.futility and (c_bar >= eta or episodes_needed(eta - c_bar, cost_max, d_k) > room):
        return "futile"
    return "undecided"


def _result(spec: HoeffdingSpec, cost_max: float, trace: list[HoeffdingStep], used: int) -> HoeffdingResult:
    """The certified policy (the last look), or with the allowance spent the tested λ whose upper confidence
    bound is smallest (its latest visit's numbers)."""
    certified = trace[-1].decision == "certified"
    pick = trace[-1] if certified else min({t.lam: t for t in trace}.values(), key=lambda t: (t.cost + t.epsilon, -t.ret))
    return HoeffdingResult(float(spec.budget), spec.delta, cost_max, pick.lam, pick.threshold, certified,
                           "certified" if certified else "allowance", pick.cost, pick.ret, pick.epsilon, pick.episodes,
                           used, spec.growth, trace)
