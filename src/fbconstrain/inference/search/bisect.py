"""Algorithm 1: bisection over the Lagrange multiplier λ ∈ [0, Λ] on the latent cost Ĉ_latent(λ).

Invariant (Alg. 1 lines 7–10): Ĉ(λ_lo) > η′ and Ĉ(λ_hi) ≤ η′, where η′ is the threshold minus the optional
margin ε_latent (Alg. 2 line 13; A.4.2 uses ε_latent = 0). The loop runs while λ_hi − λ_lo > ε and returns
λ_hi — the latent-feasible end of the final bracket — rather than the last midpoint, so that the returned
policy always satisfies Ĉ_latent ≤ η′ (Alg. 2 line 13's exit condition).

Explicit edge cases: Ĉ(0) ≤ η′ → λ = 0, status "zero" (Table 1's note: no penalty needed);
Ĉ(Λ) > η′ → λ = Λ, status "unreachable" (the model cannot meet η′ with any λ ≤ Λ).

Ĉ_latent is not guaranteed to be monotone in λ for a learned model. Detection (reported, never silent):
1. the first batched call evaluates 0, Λ and ``probe_points`` geometric grid points Λ/4, Λ/16, …;
   the bracket starts at the *first* crossing along these points (smallest λ meeting η′; with a
   :class:`LatentProblem` and ``warm_start``, along every λ evaluated so far), and more than one crossing
   of η′ along them is reported as a non-monotone bracket;
2. after the search, all evaluated (λ, Ĉ) pairs are sorted by λ and every point whose Ĉ exceeds the running
   minimum of the points to its left by more than ``monotone_rtol``·(range of Ĉ) is an order violation.
``points_per_round`` > 1 evaluates that many equispaced interior points per round in one batched call
(the interval shrinks by points_per_round + 1 per round): cheap on a GPU, the paper's bisection when 1.
``search="itp"`` keeps the same bracket, invariant and returned λ_hi but places each round's single point
by the ITP rule (:class:`ItpStep`): never more than one evaluation beyond bisection's worst case, and far
fewer on a smooth Ĉ — what matters on a CPU, where each λ costs a full actor + F pass over ρ0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from fbconstrain.errors import SpecError
from fbconstrain.inference.search.latent import LambdaLike, LatentEstimate, latent_estimates
from fbconstrain.inference.model import LatentModel
from fbconstrain.records import Record
from fbconstrain.inference.spec import SearchSpec, default
from fbconstrain.progress import ProgressFn

SEARCHES = ("bisect", "itp")


@dataclass
class Iterate(Record):
    """One evaluation of the latent estimates during a bisection."""

    round: int
    lam: float
    latent_cost: float
    latent_reward: float


@dataclass
class BisectionResult(Record):
    """Outcome of Algorithm 1 with the full list of iterates and the monotonicity report."""

    threshold: float
    margin: float
    lambda_max: float
    tol: float
    lam: float
    lambda_lo: float
    lambda_hi: float
    latent_cost: float
    latent_reward: float
    status: str  # "bracketed" | "zero" | "unreachable"
    cost_at_zero: float
    cost_at_max: float
    monotone: bool
    crossings: int
    violations: list[dict[str, float]] = field(default_factory=list)
    iterates: list[Iterate] = field(default_factory=list)
    rounds: int = 0
    evaluations: int = 0

    @property
    def unreachable(self) -> bool:
        return self.status == "unreachable"

    @property
    def at_zero(self) -> bool:
        return self.status == "zero"

    def derived(self) -> dict[str, Any]:
        return {"unreachable": self.unreachable}


def probe_grid(lambda_max: float, points: int) -> np.ndarray:
    """Geometric probe grid Λ/4, Λ/16, …, Λ/4^points: covers several decades of λ in one batched call."""
    return lambda_max / 4.0 ** np.arange(1, points + 1, dtype=np.float64)


def monotonicity_report(
    lams: np.ndarray, costs: np.ndarray, threshold: float, rtol: float = 1e-3
) -> tuple[bool, int, list[dict[str, float]]]:
    """(monotone, crossings of η′, order violations) of Ĉ over all evaluated λ (see module docstring)."""
    order = np.argsort(lams, kind="stable")
    lam_s, c_s = lams[order], costs[order]
    span = float(np.max(c_s) - np.min(c_s)) if c_s.size else 0.0
    atol = rtol * span + 1e-12
    above = c_s > threshold
    crossings = int(np.sum(above[1:] != above[:-1])) if c_s.size > 1 else 0
    violations: list[dict[str, float]] = []
    run_min, run_arg = math.inf, -1
    for i in range(c_s.size):
        if run_arg >= 0 and c_s[i] > run_min + atol:
            violations.append(
                {"lambda_a": float(lam_s[run_arg]), "cost_a": float(run_min), "lambda_b": float(lam_s[i]), "cost_b": float(c_s[i])}
            )
        if c_s[i] < run_min:
            run_min, run_arg = float(c_s[i]), i
    # Only a single down-crossing (above → below, never back above) is a monotone bracket.
    return (not violations) and crossings <= 1 and not (crossings == 1 and not above[0]), crossings, violations


def validate_search(lambda_max: float, tol: float, margin: float, probe_points: int, points_per_round: int) -> None:
    """Reject search settings that would make Algorithm 1 meaningless or endless."""
    if not (math.isfinite(lambda_max) and lambda_max > 0):
        raise SpecError(f"lambda_max must be finite and > 0, got {lambda_max}")
    if not (math.isfinite(tol) and tol > 0):
        raise SpecError(f"tol must be finite and > 0, got {tol}")
    if tol >= lambda_max:
        raise SpecError(f"tol ({tol}) must be smaller than lambda_max ({lambda_max})")
    if not (math.isfinite(margin) and margin >= 0):
        raise SpecError(f"margin must be finite and ≥ 0, got {margin}")
    if probe_points < 0 or points_per_round < 1:
        raise SpecError("probe_points must be ≥ 0 and points_per_round ≥ 1")


class ItpStep:
    """Next λ of the ITP method (Oliveira & Takahashi 2020): bisection's bracket with interpolation speed.

    Each point is the regula-falsi point of the bracket, truncated towards the midpoint by δ = κ₁·width^κ₂
    and projected into a ball around the midpoint whose radius shrinks so that the bracket is never wider
    than bisection's after n_½ + n₀ rounds (worst case: n₀ = 1 more evaluation than bisection, for any
    sign-changing Ĉ); on a smooth monotone Ĉ it converges superlinearly. The bracket invariant and the
    returned λ_hi are those of Algorithm 1 — only the point inside the bracket is chosen differently.
    """

    def __init__(self, lo: float, hi: float, tol: float, kappa2: float = 2.0, n0: int = 1):
        width = hi - lo
        self.eps = tol / 2.0  # ITP stops at half-width ε; our ε is the full bracket width
        self.kappa1 = 0.2 / width
        self.kappa2 = kappa2
        self.n_max = max(0, math.ceil(math.log2(width / (2.0 * self.eps)))) + n0

    def point(self, lo: float, hi: float, g_lo: float, g_hi: float, j: int) -> float:
        """The j-th (0-based) ITP point in (lo, hi), for g(lo) > 0 ≥ g(hi) (g = Ĉ − η′)."""
        mid = 0.5 * (lo + hi)
        radius = self.eps * 2.0 ** (self.n_max - j) - 0.5 * (hi - lo)
        delta = self.kappa1 * (hi - lo) ** self.kappa2
        x_f = (hi * g_lo - lo * g_hi) / (g_lo - g_hi) if g_lo != g_hi else mid  # regula falsi
        sigma = math.copysign(1.0, mid - x_f)
        x_t = x_f + sigma * delta if delta <= abs(mid - x_f) else mid
        x = x_t if abs(x_t - mid) <= radius else mid - sigma * radius
        if not lo < x < hi:  # rounding at a tiny bracket: fall back to the midpoint
            x = mid
        return float(x)


class LatentProblem:
    """A (model, z_r, z_c, ρ0-batch) with Ĉ/R̂ evaluation cached by λ; ``bisect(η′)`` runs Algorithm 1.

    Calibration calls the bisection T times. The endpoints and probe grid are the same every time, and the
    dyadic midpoints from a given grid bracket repeat across calls until the paths part, so the cache
    already removes most repeated work (docs/inference.md §9).
    ``warm_start=True`` additionally starts each call from the tightest bracket among *all* λ evaluated so
    far (fewer rounds, same evaluations when all points are bisection midpoints) and extends the
    monotonicity report to them; with a non-monotone Ĉ the crossing found then depends on earlier calls.
    """

    #: What calibration's knob is here (CRL_FB's problem says ``kappa``).
    knob = "lambda"

    def __init__(
        self,
        model: LatentModel,
        z_r: Any,
        z_c: Any,
        init_obs: Any,
        *,
        cost_offset: float = 0.0,
        lambda_max: float = default(SearchSpec, "lambda_max"),
        tol: float = default(SearchSpec, "tol"),
        margin: float = default(SearchSpec, "margin"),
        probe_points: int = default(SearchSpec, "probe_points"),
        points_per_round: int = default(SearchSpec, "points_per_round"),
        monotone_rtol: float = 1e-3,
        max_rows: int = 65536,
        warm_start: bool = default(SearchSpec, "warm_start"),
        search: str = default(SearchSpec, "search"),
    ) -> None:
        validate_search(lambda_max, tol, margin, probe_points, points_per_round)
        if search not in SEARCHES:
            raise SpecError(f"search must be one of {', '.join(SEARCHES)}, got {search!r}")
        self.search = search
        self.warm_start = bool(warm_start)
        self.model, self.z_r, self.z_c, self.init_obs = model, z_r, z_c, init_obs
        self.cost_offset = float(cost_offset)  # added to F·z_c: C_max/(1 − γ) for a shifted cost (docs/inference.md)
        self.lambda_max, self.tol, self.margin = float(lambda_max), float(tol), float(margin)
        self.probe_points, self.points_per_round = int(probe_points), int(points_per_round)
        self.monotone_rtol, self.max_rows = float(monotone_rtol), int(max_rows)
        self._cache: dict[float, tuple[float, float]] = {}
        self.evaluations = 0

    def estimate(self, lambdas: LambdaLike) -> LatentEstimate:
        """Ĉ_latent and R̂_latent at the given λ, computing only the values not yet cached (one batched call)."""
        lam = np.atleast_1d(np.asarray(lambdas, dtype=np.float64))
        todo = sorted({float(x) for x in lam if float(x) not in self._cache})
        if todo:
            est = latent_estimates(self.model, self.z_r, self.z_c, self.init_obs, todo, max_rows=self.max_rows)
            for x, c, r in zip(todo, est.cost + self.cost_offset, est.reward):
                if not (math.isfinite(c) and math.isfinite(r)):
                    raise SpecError(f"latent estimate at λ={x} is not finite (model output NaN/inf)")
                self._cache[x] = (float(c), float(r))
            self.evaluations += len(todo)
        cost = np.array([self._cache[float(x)][0] for x in lam])
        reward = np.array([self._cache[float(x)][1] for x in lam])
        return LatentEstimate(lambdas=lam, cost=cost, reward=reward)

    def latent(self, lam: float) -> tuple[float, float]:
        """(Ĉ_latent(λ), R̂_latent(λ)) for one λ."""
        est = self.estimate([lam])
        return float(est.cost[0]), float(est.reward[0])

    def span(self) -> tuple[float, float]:
        """(Ĉ(Λ), Ĉ(0)): thresholds outside this interval give λ = Λ (unreachable) or λ = 0."""
        est = self.estimate([0.0, self.lambda_max])
        return float(est.cost[1]), float(est.cost[0])

    def __call__(self, threshold: float) -> BisectionResult:
        return self.bisect(threshold)

    def bisect(self, threshold: float, progress: Optional[ProgressFn] = None) -> BisectionResult:
        """Algorithm 1 at surrogate threshold η′ (see the module docstring for edge cases and monotonicity)."""
        threshold = float(threshold)
        if not math.isfinite(threshold):
            raise SpecError(f"threshold must be finite, got {threshold}")
        thr = threshold - self.margin
        lam_max, tol = self.lambda_max, self.tol
        before = self.evaluations
        iterates: list[Iterate] = []

        def run(lams: np.ndarray, rnd: int) -> LatentEstimate:
            est = self.estimate(lams)
            iterates.extend(Iterate(rnd, float(l), float(c), float(r)) for l, c, r in zip(est.lambdas, est.cost, est.reward))
            return est

        grid = np.concatenate([[0.0, lam_max], probe_grid(lam_max, self.probe_points)])
        est0 = run(grid, 0)
        c0, cmax = float(est0.cost[0]), float(est0.cost[1])
        if self.warm_start:  # every λ evaluated so far on this problem, not only this call's grid
            g_lam = np.array(sorted(self._cache))
            g_cost = np.array([self._cache[x][0] for x in g_lam])
        else:
            order = np.argsort(est0.lambdas, kind="stable")
            g_lam, g_cost = est0.lambdas[order], est0.cost[order]
        rounds = 0
        if c0 <= thr:
            status, lo, hi = "zero", 0.0, 0.0
        elif cmax > thr:
            status, lo, hi = "unreachable", lam_max, lam_max
        else:
            status = "bracketed"
            first = int(np.argmax(g_cost <= thr))  # exists: the last grid point is Λ with Ĉ ≤ thr
            lo, hi = float(g_lam[first - 1]), float(g_lam[first])
            itp = ItpStep(lo, hi, tol) if self.search == "itp" else None
            m = 1 if itp is not None else self.points_per_round
            total = itp.n_max if itp is not None else max(
                1, math.ceil(math.log(max(hi - lo, tol) / tol) / math.log(m + 1)))
            while hi - lo > tol:
                rounds += 1
                if itp is not None:
                    (c_lo, _), (c_hi, _) = self._cache[lo], self._cache[hi]
                    pts = np.array([itp.point(lo, hi, c_lo - thr, c_hi - thr, rounds - 1)])
                else:
                    pts = lo + (hi - lo) * np.arange(1, m + 1, dtype=np.float64) / (m + 1)
                est = run(pts, rounds)
                ok = est.cost <= thr
                if ok.any():
                    j = int(np.argmax(ok))
                    hi = float(pts[j])
                    lo = float(pts[j - 1]) if j > 0 else lo
                else:
                    lo = float(pts[-1])
                if progress is not None:
                    progress(min(rounds, total), total, {"lambda": hi, "width": hi - lo})
        lam = hi
        c_sel, r_sel = self.latent(lam)
        if self.warm_start:
            all_lam = np.array(sorted(self._cache))
            all_cost = np.array([self._cache[x][0] for x in all_lam])
        else:
            all_lam = np.array([it.lam for it in iterates])
            all_cost = np.array([it.latent_cost for it in iterates])
        monotone, crossings, violations = monotonicity_report(all_lam, all_cost, thr, self.monotone_rtol)
        return BisectionResult(
            threshold=threshold,
            margin=self.margin,
            lambda_max=lam_max,
            tol=tol,
            lam=lam,
            lambda_lo=lo,
            lambda_hi=hi,
            latent_cost=c_sel,
            latent_reward=r_sel,
            status=status,
            cost_at_zero=c0,
            cost_at_max=cmax,
            monotone=monotone,
            crossings=crossings,
            violations=violations,
            iterates=iterates,
            rounds=rounds,
            evaluations=self.evaluations - before,
        )
