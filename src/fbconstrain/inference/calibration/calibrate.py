"""Algorithm 2: online calibration of the surrogate threshold η′ (paper §5.3, A.1 Alg. 2).

Each of T = episodes // episodes_per_iter iterations asks an η′ rule (:mod:`~fbconstrain.inference.calibration.threshold_rules`)
what to deploy, bisects (Algorithm 1) to a λ, deploys π_{z_λ} for n episodes and records
(η′, λ, Ĉ_latent, C̄, R̄); finally a history entry is selected (Alg. 2 line 23,
:mod:`~fbconstrain.inference.calibration.pooling`). docs/inference.md §4 describes the rules and their measured comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional

from fbconstrain.errors import SpecError
from fbconstrain.inference.spec import check_budget
from fbconstrain.inference.calibration.online import BisectFn, DeployFn, LatentFn, check_stats
from fbconstrain.inference.calibration.pooling import SELECTIONS, pool_history, select_point
from fbconstrain.records import Record
from fbconstrain.inference.spec import CalibrateSpec, SearchSpec, default
from fbconstrain.inference.calibration.threshold_rules import RULES, BracketRule, PaperRule, Proposal
from fbconstrain.progress import ProgressFn
from fbconstrain.seeds import episode_seed


@dataclass
class TraceEntry(Record):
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


@dataclass
class CalibrationResult(Record):
    """Selected λ (Alg. 2 line 23) with its threshold and measured values, and the whole trace."""

    budget: float
    rule: str
    select: str
    lam: float
    threshold: float
    last_threshold: float
    cost: float
    ret: float
    feasible: bool
    selected: int
    episodes_used: int
    notes: list[str] = field(default_factory=list)
    trace: list[TraceEntry] = field(default_factory=list)


def calibrate(
    budget: float,
    deploy: DeployFn,
    bisect_fn: BisectFn,
    episodes: int = default(CalibrateSpec, "episodes"),
    episodes_per_iter: int = default(CalibrateSpec, "episodes_per_iter"),
    rule: str = default(CalibrateSpec, "rule"),
    seed: int = 0,
    *,
    select: str = default(CalibrateSpec, "select"),
    latent_fn: Optional[LatentFn] = None,
    step: Optional[float] = None,
    tol_lambda: Optional[float] = None,
    z: float = default(CalibrateSpec, "z"),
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
    tol_l = float(tol_lambda) if tol_lambda is not None else float(getattr(first, "tol", default(SearchSpec, "tol")))
    if rule == "paper":
        stepper: Any = PaperRule(eta, step)
    else:
        lam_max = float(getattr(first, "lambda_max", default(SearchSpec, "lambda_max")))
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
    pts = pool_history(trace, z) if select == "safe" else []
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
