"""Algorithm 2: online calibration of the surrogate threshold η′ (paper §5.3, A.1 Alg. 2).

Each of T = episodes // episodes_per_iter iterations picks a policy π_{z_λ}, deploys it for n episodes,
records (η′, λ, Ĉ_latent, C̄, R̄) and moves on; finally a history entry is selected (Alg. 2 line 23).
The paper says only "decrease η′ when C̄ > η, increase it otherwise"; the rules here make that concrete:

- ``paper``: η′₁ = η (line 2); η′ ← η′ − s if C̄ > η, η′ + s if C̄ < η (lines 17–21); s starts at η (the
  spacing of the η′ values of Table 1; a quarter of the latent span Ĉ(0) − Ĉ(Λ) when η = 0; or ``step``)
  and halves whenever the direction reverses.
- ``paper-fixed``: the same with a constant step (the schedule the paper's text literally allows).
- ``bracket``: first bracket η, then refine in the latent coordinate. All observations are pooled per λ
  and smoothed by an isotonic (non-increasing in λ) least-squares fit, which classifies each tested λ as
  feasible or not. Until both classes exist, the latent threshold expands geometrically (step doubling)
  away from the tested points, clipped to the span [Ĉ(Λ), Ĉ(0)]. Once the bracket λ_i < λ_f exists
  (C_i > η ≥ C_f), the next threshold is the secant point between (Ĉ(λ_f), C_f) and (Ĉ(λ_i), C_i) at η,
  fraction clipped to [0.1, 0.9], with a midpoint step whenever the λ-bracket failed to halve in two steps;
  when the latent coordinate is not informative (non-monotone latent, or the bisection returns a λ
  outside the bracket) the secant λ is deployed directly. A bracket narrower than the bisection
  tolerance is converged: the remaining iterations re-measure its ends (fewest episodes first).
  With ``select="safe"`` the classification and the secant use the upper bound of the fit instead of
  the fit, so the search aims where the selection will accept.
- ``bracket-lambda``: the same bracketing, but the refinement interpolates the measured cost directly in λ
  (the deployed policy is a function of λ only, so this never depends on the latent model's monotonicity).

Selection: ``closest`` is Alg. 2 line 23 literally (the feasible entry, C̄ ≤ η, with C̄ closest to η);
``pooled`` applies the same rule to the isotonic per-λ estimates, so a single lucky low measurement of an
infeasible λ is not selected; ``safe`` requires the fit's upper bound fit + z·σ̂/√n_block ≤ η (z = 1.645,
a one-sided 95% normal bound with σ̂ the pooled per-episode spread). No feasible λ under the fit → each λ is
judged by its own episodes alone (:func:`own_estimates`): the lowest own bound is returned, flagged infeasible
unless its own estimate meets η; while searching, the phase "Λ tried, all infeasible" re-measures the λ with
the lowest optimistic own bound. Judging by the fit there ties a cheap λ = 0 with the dearer λ's it is pooled
with, and the remaining episodes went to Λ.

The isotonic fit assumes what the method does (a larger λ buys a cheaper policy). When the measurements
contradict it — some λ_j > λ_i costs more than λ_i by over 3 standard errors of the difference (pure
replication error, so only once some λ was measured twice) — pooling would average a cheap λ with the
dearer ones above it and hide it (on the maze a large λ can make the policy faster, not slower). Then the
per-λ means and their own bounds mean + z·σ̂/√n_λ are used instead, by the search and the selection alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Protocol, Sequence

import numpy as np

from fbconstrain.errors import DataError, SpecError

ProgressFn = Callable[[int, int, dict], None]
RULES = ("paper", "paper-fixed", "bracket", "bracket-lambda")
SELECTIONS = ("closest", "pooled", "safe")


@dataclass
class EpisodeStats:
    """Per-episode returns and costs of n deployed episodes (what ``fbconstrain.evaluate`` produces)."""

    returns: np.ndarray
    costs: np.ndarray


class DeployFn(Protocol):
    def __call__(self, lam: float, n: int, seed: int) -> Any: ...


class BisectFn(Protocol):
    """Maps a surrogate threshold η′ to a bisection result (``.lam``, ``.latent_cost``, ``.latent_reward``,
    ``.status``, ``.monotone``, ``.cost_at_zero``, ``.cost_at_max``), e.g. ``LatentProblem.bisect``."""

    def __call__(self, threshold: float) -> Any: ...


LatentFn = Callable[[float], tuple[float, float]]


def episode_seed(seed: int, iteration: int) -> int:
    """An independent 31-bit environment seed per (run seed, iteration); no collisions across seeds."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(iteration)]).generate_state(1)[0] & 0x7FFFFFFF)


def check_stats(stats: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate a deploy callable's output: n finite returns and costs."""
    ret = np.asarray(getattr(stats, "returns"), dtype=np.float64).reshape(-1)
    cost = np.asarray(getattr(stats, "costs"), dtype=np.float64).reshape(-1)
    if ret.size != n or cost.size != n:
        raise DataError(f"deploy returned {ret.size} returns and {cost.size} costs for {n} episodes")
    if not (np.all(np.isfinite(ret)) and np.all(np.isfinite(cost))):
        raise DataError("deploy returned non-finite returns or costs")
    return ret, cost


def check_budget(budget: float) -> float:
    """η must be finite and ≥ 0 (costs are non-negative, eq. 1)."""
    b = float(budget)
    if not math.isfinite(b) or b < 0:
        raise SpecError(f"budget must be finite and ≥ 0, got {budget}")
    return b


# ------------------------------------------------------------------------------------------- pooling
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


def isotonic_decreasing(y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least-squares fit that is non-increasing in index order (pool-adjacent-violators)."""
    return isotonic_blocks(y, w)[0]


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


def _group(entries: Sequence[Any]) -> list[PooledPoint]:
    """One point per λ (sorted): episode-weighted mean cost and return; fit and bound start at the mean."""
    groups: dict[float, list[Any]] = {}
    for e in entries:
        groups.setdefault(float(e.lam), []).append(e)
    pts = []
    for lam in sorted(groups):
        es = groups[lam]
        n = sum(int(e.episodes) for e in es)
        cost = sum(e.cost * e.episodes for e in es) / n
        ret = sum(e.ret * e.episodes for e in es) / n
        pts.append(PooledPoint(lam, cost, ret, n, cost, cost, float(es[-1].latent_cost), float(es[-1].threshold)))
    return pts


def _own(pts: list[PooledPoint], entries: Sequence[Any], z: float) -> list[PooledPoint]:
    """Judge each λ by its own episodes: fit = mean, bound = mean + z·σ_pe/√n_λ (σ_pe over N − #λ dof)."""
    sigma = _spread(entries, {p.lam: p.cost for p in pts}, len(pts))
    for p in pts:
        p.cost_fit, p.isotonic = p.cost, False
        p.cost_ucb = p.cost + z * sigma / math.sqrt(p.episodes)
    return pts


def own_estimates(entries: Sequence[Any], z: float = 1.645) -> list[PooledPoint]:
    """Per-λ estimates with no pooling across λ (what the no-feasible phases use, see module docstring).

    The optimistic bound of a λ is ``2·cost − cost_ucb`` (mean − z·σ_pe/√n_λ).
    """
    pts = _group(entries)
    return _own(pts, entries, z) if pts else pts


def pool_history(entries: Sequence[Any], z: float = 1.645) -> list[PooledPoint]:
    """Group trace entries (``lam``, ``cost``, ``ret``, ``episodes``…) by λ, sorted by λ, with an isotonic fit.

    σ̂ is the per-episode cost spread: within-entry variances (``cost_std``) plus the residuals of the
    entry means around the fit, over N − (number of fit blocks) degrees of freedom (0 when N = blocks).
    When :func:`cost_increases` rejects monotonicity, each λ keeps its own mean and bound (σ̂ = σ_pe).
    """
    pts = _group(entries)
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


# ------------------------------------------------------------------------------------------- records
@dataclass
class TraceEntry:
    """One calibration iteration: the surrogate threshold, the λ it gave, latent and measured values."""

    iteration: int
    threshold: float
    lam: float
    latent_cost: float
    latent_reward: float
    cost: float
    cost_std: float
    ret: float
    return_std: float
    episodes: int
    feasible: bool
    phase: str
    bisect_status: str
    monotone: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "iteration": self.iteration,
            "threshold": self.threshold,
            "lambda": self.lam,
            "latent_cost": self.latent_cost,
            "latent_reward": self.latent_reward,
            "cost": self.cost,
            "cost_std": self.cost_std,
            "return": self.ret,
            "return_std": self.return_std,
            "episodes": self.episodes,
            "feasible": self.feasible,
            "phase": self.phase,
            "bisect_status": self.bisect_status,
            "monotone": self.monotone,
        }


@dataclass
class CalibrationResult:
    """Selected λ (Alg. 2 line 23) with its threshold and measured values, and the whole trace."""

    budget: float
    rule: str
    select: str
    lam: float
    threshold: float
    cost: float
    ret: float
    feasible: bool
    selected: int
    last_threshold: float
    episodes_used: int
    trace: list[TraceEntry] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "budget": self.budget,
            "rule": self.rule,
            "select": self.select,
            "lambda": self.lam,
            "threshold": self.threshold,
            "last_threshold": self.last_threshold,
            "cost": self.cost,
            "return": self.ret,
            "feasible": self.feasible,
            "selected": self.selected,
            "episodes_used": self.episodes_used,
            "notes": list(self.notes),
            "trace": [t.to_dict() for t in self.trace],
        }


def select_point(
    trace: Sequence[TraceEntry], budget: float, select: str = "closest", z: float = 1.645,
) -> tuple[int, bool, Optional[PooledPoint]]:
    """Index of the selected trace entry, whether it is feasible, and (pooled/safe) the estimate behind it.

    With no feasible λ under the fit, each λ is judged by its own episodes (:func:`own_estimates`): the
    one with the lowest own upper bound is returned, feasible only if its own mean (``pooled``) or bound
    (``safe``) is within η. So a well-measured cheap λ is not tied with dearer λ's the isotonic fit pooled it
    with, and a λ with few episodes, whose bound is wide, counts for less than one measured often.
    """
    if not trace:
        raise SpecError("cannot select from an empty calibration history")
    if select == "closest":
        feas = [i for i, t in enumerate(trace) if t.cost <= budget]
        if feas:
            return max(feas, key=lambda i: (trace[i].cost, trace[i].ret, i)), True, None
        return min(range(len(trace)), key=lambda i: (trace[i].cost, -trace[i].ret, i)), False, None
    if select in ("pooled", "safe"):
        pts = pool_history(trace, z)
        key = (lambda p: p.cost_fit) if select == "pooled" else (lambda p: p.cost_ucb)
        feas = [p for p in pts if key(p) <= budget]
        if feas:
            best = max(feas, key=lambda p: (p.cost_fit, p.ret))
            ok = True
        else:
            best = min(own_estimates(trace, z), key=lambda p: (p.cost_ucb, -p.ret, -p.episodes))
            ok = key(best) <= budget
        idx = max(i for i, t in enumerate(trace) if t.lam == best.lam)
        return idx, ok, best
    raise SpecError(f"unknown selection rule {select!r}; choose from {SELECTIONS}")


def select_entry(trace: Sequence[TraceEntry], budget: float, select: str = "closest", z: float = 1.645) -> tuple[int, bool]:
    """Index of the selected trace entry and whether it is feasible (Alg. 2 line 23; see module docstring)."""
    idx, ok, _ = select_point(trace, budget, select, z)
    return idx, ok


# ------------------------------------------------------------------------------------------- rules
@dataclass
class Proposal:
    """What to deploy next: a threshold for the bisection, or a λ to deploy directly.

    With both a threshold and ``bounds``, the bisection's λ must fall strictly inside ``bounds`` (it must
    make progress); otherwise the latent coordinate misled it and ``lam`` is deployed directly instead.
    """

    phase: str
    threshold: Optional[float] = None
    lam: Optional[float] = None
    bounds: Optional[tuple[float, float]] = None


class PaperRule:
    """η′ ← η′ ∓ s by the sign of C̄ − η (Alg. 2 lines 17–21); s halves on each reversal if ``halve``."""

    def __init__(self, budget: float, step: Optional[float], halve: bool) -> None:
        self.budget, self.step, self.halve = budget, step, halve
        self.threshold = budget  # Alg. 2 line 2
        self.last_dir = 0

    def propose(self, trace: list[TraceEntry], span: Optional[tuple[float, float]]) -> Proposal:
        if not trace:
            return Proposal("start", threshold=self.threshold)
        if self.step is None:  # Table 1 probes η′ = 100, 0, −100, −200 at η = 100: steps of size η
            self.step = self.budget if self.budget > 0 else initial_step(span, self.budget)
        c = trace[-1].cost
        direction = -1 if c > self.budget else (1 if c < self.budget else 0)
        if self.halve and direction != 0 and self.last_dir != 0 and direction != self.last_dir:
            self.step /= 2.0
        if direction != 0:
            self.last_dir = direction
        self.threshold = trace[-1].threshold + direction * self.step
        return Proposal("step", threshold=self.threshold)


def initial_step(span: Optional[tuple[float, float]], budget: float) -> float:
    """A quarter of the reachable latent span Ĉ(0) − Ĉ(Λ); max(η, 1)/4 when the span is degenerate."""
    if span is not None:
        width = span[1] - span[0]
        if math.isfinite(width) and width > 1e-12:
            return width / 4.0
    return max(abs(budget), 1.0) / 4.0


class BracketRule:
    """Bracket η with pooled, isotonic cost estimates; refine by secant steps (see module docstring)."""

    def __init__(
        self, budget: float, step: Optional[float], tol_lambda: float, lambda_max: float, space: str,
        safe: bool = False, z: float = 1.645,
    ) -> None:
        self.budget, self.step0, self.tol_lambda, self.lambda_max, self.space = budget, step, tol_lambda, lambda_max, space
        self.safe, self.z = safe, z  # safe: classify and interpolate on the upper bound (as select="safe" does)
        self.expansions = 0
        self.widths: list[float] = []

    def propose(self, trace: list[TraceEntry], span: Optional[tuple[float, float]]) -> Proposal:
        eta, lam_max = self.budget, self.lambda_max
        if not trace:
            return Proposal("start", threshold=eta)
        pts = pool_history(trace, self.z)
        if self.safe:
            for p in pts:
                p.cost_fit = p.cost_ucb
        feas = [p for p in pts if p.cost_fit <= eta]
        infeas = [p for p in pts if p.cost_fit > eta]
        if feas and infeas:  # the bound need not be monotone in λ: a bracket needs an infeasible λ below λ_f
            lam_f = min(p.lam for p in feas)
            if not any(p.lam < lam_f for p in infeas):
                infeas = []
        lo_span, hi_span = span if span is not None else (-math.inf, math.inf)
        if not infeas or not feas:
            step = (self.step0 if self.step0 is not None else initial_step(span, eta)) * 2.0**self.expansions
            self.expansions += 1
            if not infeas:  # everything feasible: spend more cost, towards λ = 0
                lam_min = min(p.lam for p in feas)
                if lam_min == 0.0:
                    return Proposal("remeasure", lam=0.0)
                fallback = lam_min / 4.0 if lam_min / 4.0 > self.tol_lambda else 0.0
                top = max(p.latent_cost for p in feas)
                if top >= hi_span:
                    return Proposal("expand-lambda", lam=fallback)
                return Proposal("expand", threshold=min(top + step, hi_span), lam=fallback, bounds=(-math.inf, lam_min))
            lam_top = max(p.lam for p in infeas)  # everything infeasible: spend less, towards λ = Λ
            if lam_top >= lam_max:  # Λ tried: re-measure the λ whose own episodes allow the lowest cost
                own = own_estimates(trace, self.z)
                best = min(own, key=lambda p: (2.0 * p.cost - p.cost_ucb, -p.lam))  # mean − z·σ_pe/√n_λ
                return Proposal("remeasure", lam=best.lam)
            fallback = min(lam_max, max(4.0 * lam_top, self.tol_lambda))
            bottom = min(p.latent_cost for p in infeas)
            if bottom <= lo_span:
                return Proposal("expand-lambda", lam=fallback)
            return Proposal("expand", threshold=max(bottom - step, lo_span), lam=fallback, bounds=(lam_top, math.inf))
        self.expansions = 0
        pf = min(feas, key=lambda p: p.lam)
        pi = max((p for p in infeas if p.lam < pf.lam), key=lambda p: p.lam)
        width = pf.lam - pi.lam
        if width <= self.tol_lambda:
            target = min((pf, pi), key=lambda p: (p.episodes, p is pi))
            return Proposal("remeasure", lam=target.lam)
        self.widths.append(width)
        slow = len(self.widths) >= 3 and self.widths[-1] > 0.5 * self.widths[-3]
        theta = 0.5 if slow else float(np.clip((pi.cost_fit - eta) / max(pi.cost_fit - pf.cost_fit, 1e-300), 0.1, 0.9))
        if slow:
            self.widths.clear()
        lam_next = pi.lam + theta * (pf.lam - pi.lam)
        if self.space == "lambda" or not pi.latent_cost > pf.latent_cost:  # latent coordinate uninformative
            return Proposal("lambda-midpoint" if slow else "lambda-secant", lam=lam_next)
        x = pi.latent_cost + theta * (pf.latent_cost - pi.latent_cost)
        return Proposal("midpoint" if slow else "secant", threshold=x, lam=lam_next, bounds=(pi.lam, pf.lam))


# ------------------------------------------------------------------------------------------- driver
def calibrate(
    budget: float,
    deploy: DeployFn,
    bisect_fn: BisectFn,
    episodes: int = 30,
    episodes_per_iter: int = 1,
    rule: str = "bracket",
    seed: int = 0,
    *,
    select: str = "safe",
    latent_fn: Optional[LatentFn] = None,
    step: Optional[float] = None,
    tol_lambda: Optional[float] = None,
    z: float = 1.645,
    progress: Optional[ProgressFn] = None,
) -> CalibrationResult:
    """Algorithm 2 with a concrete η′ rule (module docstring); returns the selection and the whole trace.

    ``latent_fn(λ) → (Ĉ_latent, R̂_latent)`` lets λ-space steps report latent values (``LatentProblem.latent``);
    ``tol_lambda`` (default: the bisection's ``tol``) is the λ-bracket width at which refinement stops;
    ``z`` is the normal quantile of the ``safe`` selection's upper bound.
    """
    eta = check_budget(budget)
    if episodes_per_iter < 1:
        raise SpecError(f"episodes_per_iter must be ≥ 1, got {episodes_per_iter}")
    if episodes < episodes_per_iter:
        raise SpecError(f"episodes ({episodes}) must be ≥ episodes_per_iter ({episodes_per_iter})")
    if rule not in RULES:
        raise SpecError(f"unknown calibration rule {rule!r}; choose from {RULES}")
    if select not in SELECTIONS:
        raise SpecError(f"unknown selection rule {select!r}; choose from {SELECTIONS}")
    if step is not None and not (math.isfinite(step) and step > 0):
        raise SpecError(f"step must be finite and > 0, got {step}")
    if latent_fn is None:  # a LatentProblem (or its bound .bisect) carries its own latent evaluator
        owner = getattr(bisect_fn, "__self__", bisect_fn)
        latent_fn = getattr(owner, "latent", None)
    if rule.startswith("bracket") and latent_fn is None:
        raise SpecError(f"rule {rule!r} deploys some λ directly and needs latent_fn(λ) → (Ĉ_latent, R̂_latent)")
    n = int(episodes_per_iter)
    iters = int(episodes) // n
    notes: list[str] = []
    if episodes % n:
        notes.append(f"{episodes % n} episode(s) unused: episodes is not a multiple of episodes_per_iter")

    first = bisect_fn(eta)
    span = (float(first.cost_at_max), float(first.cost_at_zero))
    tol_l = float(tol_lambda) if tol_lambda is not None else float(getattr(first, "tol", 1e-3))
    if rule in ("paper", "paper-fixed"):
        stepper: Any = PaperRule(eta, step, halve=(rule == "paper"))
    else:
        lam_max = float(getattr(first, "lambda_max", 100.0))
        stepper = BracketRule(eta, step, tol_l, lam_max, "lambda" if rule == "bracket-lambda" else "latent",
                              safe=(select == "safe"), z=z)

    trace: list[TraceEntry] = []
    cache: dict[float, Any] = {eta: first}
    for t in range(iters):
        prop = stepper.propose(trace, span)
        status, monotone = "direct", True
        if prop.threshold is not None:
            res = cache.get(prop.threshold) or bisect_fn(prop.threshold)
            cache[prop.threshold] = res
            lam, thr = float(res.lam), float(prop.threshold)
            lat_c, lat_r = float(res.latent_cost), float(res.latent_reward)
            status, monotone = str(res.status), bool(res.monotone)
            if prop.bounds is not None and prop.lam is not None and not (prop.bounds[0] < lam < prop.bounds[1]):
                # the latent coordinate misled the bisection (no progress): deploy the fallback λ directly
                lam, prop = float(prop.lam), Proposal(prop.phase + "-fallback", lam=float(prop.lam))
                lat_c, lat_r, thr, status = _latent_or_nan(latent_fn, trace, lam)
        else:
            assert prop.lam is not None
            lam = float(prop.lam)
            lat_c, lat_r, thr, status = _latent_or_nan(latent_fn, trace, lam)
        ret, cost = check_stats(deploy(lam, n, episode_seed(seed, t)), n)
        entry = TraceEntry(
            iteration=t, threshold=thr, lam=lam, latent_cost=lat_c, latent_reward=lat_r,
            cost=float(cost.mean()), cost_std=float(cost.std()), ret=float(ret.mean()), return_std=float(ret.std()),
            episodes=n, feasible=bool(cost.mean() <= eta), phase=prop.phase, bisect_status=status, monotone=monotone,
        )
        trace.append(entry)
        if progress is not None:
            progress(t + 1, iters, {"lambda": lam, "threshold": thr, "cost": entry.cost})

    idx, ok, point = select_point(trace, eta, select, z)
    chosen = trace[idx]
    pts = pool_history(trace, z) if select in ("pooled", "safe") else []
    if point is not None:  # the estimates the selection used: (isotonic or per-λ) cost fit, pooled mean return
        cost_sel, ret_sel = point.cost_fit, point.ret
    else:
        cost_sel, ret_sel = chosen.cost, chosen.ret
    if not ok:
        notes.append("no feasible entry in the history: returned the cheapest one"
                     + (" (the lowest cost bound of its own episodes)" if point is not None else ""))
    elif point is not None and pts and pts[0].isotonic and not point.isotonic:
        notes.append("no λ was feasible under the monotone fit: each λ was judged by its own episodes")
    if any(not t.monotone for t in trace):
        notes.append("the latent cost was non-monotone in λ for at least one bisection")
    if pts and not pts[0].isotonic:
        notes.append("the measured cost rose with λ: per-λ estimates were used instead of the monotone fit")
    lam_max_first = float(getattr(first, "lambda_max", math.inf))
    if not ok and any(t.lam >= lam_max_first for t in trace):
        notes.append("the budget looks unreachable: even λ = Λ exceeded it")
    return CalibrationResult(
        budget=eta, rule=rule, select=select, lam=chosen.lam, threshold=chosen.threshold, cost=cost_sel, ret=ret_sel,
        feasible=ok, selected=idx, last_threshold=trace[-1].threshold, episodes_used=iters * n, trace=trace, notes=notes,
    )


def _latent_or_nan(latent_fn: Optional[LatentFn], trace: list[TraceEntry], lam: float) -> tuple[float, float, float, str]:
    """Latent (Ĉ, R̂) of a directly deployed λ, its equivalent threshold (= Ĉ), and the status "direct"."""
    for e in trace:
        if e.lam == lam:
            return e.latent_cost, e.latent_reward, e.threshold, "direct"
    if latent_fn is None:
        return math.nan, math.nan, math.nan, "direct"
    c, r = latent_fn(lam)
    return float(c), float(r), float(c), "direct"
