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
from fbconstrain.inference.calibration.online import BisectFn, DeployFn, LatentFn, check_stats
from fbconstrain.inference.calibration.pooling import pool_history, select_point
from fbconstrain.records import Record, as_record
from fbconstrain.inference.spec import CalibrateSpec, SearchSpec, default
from fbconstrain.inference.calibration.threshold_rules import BracketRule, PaperRule, Proposal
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
    """Selected λ (Alg. 2 line 23; CRL_FB: κ, ``knob``) with its threshold and measured values, and the trace."""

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
    knob: str = "lambda"  # what ``lam`` is: λ of z_λ, or CRL_FB's tightness κ ("kappa")

    def to_dict(self) -> dict[str, Any]:
        """The record, with the knob under its own name (``kappa`` for CRL_FB) in the result and every trace row."""
        out = as_record(self)
        if self.knob != "lambda":
            out = _rename(out, "lambda", self.knob)
            out["trace"] = [_rename(row, "lambda", self.knob) for row in out["trace"]]
        return out


def _rename(row: dict[str, Any], old: str, new: str) -> dict[str, Any]:
    """``row`` with key ``old`` renamed ``new``, keeping the order."""
    return {new if k == old else k: v for k, v in row.items()}


def calibrate(
    spec: CalibrateSpec,
    deploy: DeployFn,
    bisect_fn: BisectFn,
    *,
    latent_fn: Optional[LatentFn] = None,
    tol_lambda: Optional[float] = None,
    progress: Optional[ProgressFn] = None,
) -> CalibrationResult:
    """Algorithm 2 with the η′ rule, selection and episode counts of ``spec`` (module docstring); returns the
    selection and the whole trace.

    ``latent_fn(λ) → (Ĉ_latent, R̂_latent)`` lets λ-space steps report latent values (default: the problem's own
    ``latent``); ``tol_lambda`` (default: the bisection's ``tol``) is the λ-bracket width at which refinement stops.
    """
    eta = float(spec.budget)
    owner = getattr(bisect_fn, "__self__", bisect_fn)  # a LatentProblem (or its bound .bisect)
    latent_fn = latent_fn if latent_fn is not None else getattr(owner, "latent", None)
    if spec.rule.startswith("bracket") and latent_fn is None:
        raise SpecError(f"rule {spec.rule!r} deploys some λ directly and needs latent_fn(λ) → (Ĉ_latent, R̂_latent)")
    n = spec.episodes_per_iter
    iters = spec.episodes // n
    notes = [f"{spec.episodes % n} episode(s) unused: episodes is not a multiple of episodes_per_iter"] \
        if spec.episodes % n else []
    first = bisect_fn(eta)
    stepper = _stepper(spec, first, tol_lambda)
    span = (float(first.cost_at_max), float(first.cost_at_zero))
    trace: list[TraceEntry] = []
    cache: dict[float, Any] = {eta: first}
    for t in range(iters):
        prop = stepper.propose(trace, span)
        phase, lam, thr, lat_c, lat_r, status, monotone = _knob_of(prop, bisect_fn, cache, latent_fn, trace)
        ret, cost = check_stats(deploy(lam, n, episode_seed(spec.seed, t)), n)
        entry = TraceEntry(
            iteration=t, threshold=thr, lam=lam, latent_cost=lat_c, latent_reward=lat_r,
            cost=float(cost.mean()), cost_std=float(cost.std()), ret=float(ret.mean()), return_std=float(ret.std()),
            episodes=n, feasible=bool(cost.mean() <= eta), phase=phase, bisect_status=status, monotone=monotone,
        )
        trace.append(entry)
        if progress is not None:
            progress(t + 1, iters, {"lambda": lam, "threshold": thr, "cost": entry.cost})
    return _select(spec, trace, notes, float(getattr(first, "lambda_max", math.inf)), getattr(owner, "knob", "lambda"))


def _stepper(spec: CalibrateSpec, first: Any, tol_lambda: Optional[float]) -> Any:
    """The η′ rule of ``spec`` (:mod:`~fbconstrain.inference.calibration.threshold_rules`), set up from the first
    bisection (its tolerance and Λ)."""
    if spec.rule == "paper":
        return PaperRule(float(spec.budget), spec.step)
    tol_l = float(tol_lambda) if tol_lambda is not None else float(getattr(first, "tol", default(SearchSpec, "tol")))
    lam_max = float(getattr(first, "lambda_max", default(SearchSpec, "lambda_max")))
    return BracketRule(float(spec.budget), spec.step, tol_l, lam_max,
                       "lambda" if spec.rule == "bracket-lambda" else "latent", safe=(spec.select == "safe"), z=spec.z)


def _knob_of(prop: Proposal, bisect_fn: BisectFn, cache: dict[float, Any], latent_fn: Optional[LatentFn],
             trace: list[TraceEntry]) -> tuple[str, float, float, float, float, str, bool]:
    """What a proposal deploys: (phase, λ, η′, Ĉ_latent, R̂_latent, bisection status, monotone) — by bisecting its
    threshold (cached), or its λ directly."""
    if prop.threshold is None:
        assert prop.lam is not None
        return (prop.phase, float(prop.lam), *_direct(latent_fn, trace, float(prop.lam)), True)
    res = cache.get(prop.threshold) or bisect_fn(prop.threshold)
    cache[prop.threshold] = res
    lam = float(res.lam)
    if prop.bounds is not None and prop.lam is not None and not (prop.bounds[0] < lam < prop.bounds[1]):
        # the latent coordinate misled the bisection (no progress): deploy the fallback λ directly
        return (prop.phase + "-fallback", float(prop.lam), *_direct(latent_fn, trace, float(prop.lam)),
                bool(res.monotone))
    return (prop.phase, lam, float(prop.threshold), float(res.latent_cost), float(res.latent_reward), str(res.status),
            bool(res.monotone))


def _select(spec: CalibrateSpec, trace: list[TraceEntry], notes: list[str], lam_max: float,
            knob: str) -> CalibrationResult:
    """Alg. 2 line 23: the history entry of ``spec.select``, with the notes a user needs to read it."""
    eta = float(spec.budget)
    idx, ok, point = select_point(trace, eta, spec.select, spec.z)
    chosen = trace[idx]
    pts = pool_history(trace, spec.z) if spec.select == "safe" else []
    # the estimates the selection used: (isotonic or per-λ) cost fit, pooled mean return
    cost_sel, ret_sel = (point.cost_fit, point.ret) if point is not None else (chosen.cost, chosen.ret)
    if not ok:
        notes.append("no feasible entry in the history: returned the cheapest one"
                     + (" (the lowest cost bound of its own episodes)" if point is not None else ""))
    elif point is not None and pts and pts[0].isotonic and not point.isotonic:
        notes.append("no λ was feasible under the monotone fit: each λ was judged by its own episodes")
    if any(not t.monotone for t in trace):
        notes.append("the latent cost was non-monotone in λ for at least one bisection")
    if pts and not pts[0].isotonic:
        notes.append("the measured cost rose with λ: per-λ estimates were used instead of the monotone fit")
    if not ok and any(t.lam >= lam_max for t in trace):
        notes.append("the budget looks unreachable: even λ = Λ exceeded it")
    return CalibrationResult(
        budget=eta, rule=spec.rule, select=spec.select, lam=chosen.lam, threshold=chosen.threshold, cost=cost_sel,
        ret=ret_sel, feasible=ok, selected=idx, last_threshold=trace[-1].threshold,
        episodes_used=len(trace) * spec.episodes_per_iter, trace=trace, notes=notes, knob=knob,
    )


def _direct(latent_fn: Optional[LatentFn], trace: list[TraceEntry], lam: float) -> tuple[float, float, float, str]:
    """(η′, Ĉ, R̂, status) of a directly deployed λ: its equivalent threshold (= Ĉ), latent values, "direct"."""
    for e in trace:
        if e.lam == lam:
            return e.threshold, e.latent_cost, e.latent_reward, "direct"
    if latent_fn is None:
        return math.nan, math.nan, math.nan, "direct"
    c, r = latent_fn(lam)
    return float(c), float(c), float(r), "direct"
