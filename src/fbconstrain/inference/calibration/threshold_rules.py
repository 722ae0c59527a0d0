"""The η′ update rules of Algorithm 2 (paper §5.3, A.1 Alg. 2 lines 17–21), made concrete.

The paper says only "decrease η′ when C̄ > η, increase it otherwise"; each rule proposes what to deploy next
from the history (docs/inference.md §4 has the measured comparison, ``benchmarks/inference_rules.py``):

- ``paper``: η′₁ = η (line 2); η′ ← η′ − s if C̄ > η, η′ + s if C̄ < η; s starts at η (the spacing of the η′
  values of Table 1; a quarter of the latent span Ĉ(0) − Ĉ(Λ) when η = 0; or ``step``) and halves whenever
  the direction reverses. (A constant step, which the text also allows, is not offered: docs/inference.md §4.)
- ``bracket`` (default): first bracket η, then refine in the latent coordinate. The pooled, isotonic fit of
  :mod:`fbconstrain.inference.calibration.pooling` classifies each tested λ as feasible or not. Until both classes exist,
  the latent threshold expands geometrically (step doubling) away from the tested points, clipped to the
  span [Ĉ(Λ), Ĉ(0)]. Once the bracket λ_i < λ_f exists (C_i > η ≥ C_f), the next threshold is the secant
  point between (Ĉ(λ_f), C_f) and (Ĉ(λ_i), C_i) at η, fraction clipped to [0.1, 0.9], with a midpoint step
  whenever the λ-bracket failed to halve in two steps; when the latent coordinate is not informative
  (non-monotone latent, or the bisection returns a λ outside the bracket) the secant λ is deployed
  directly. A bracket narrower than the bisection tolerance is converged: the remaining iterations
  re-measure its ends (fewest episodes first). With ``safe`` the classification and the secant use the
  fit's upper bound, so the search aims where the selection will accept. "Λ tried, all infeasible" first
  probes Λ/10, Λ/100 and 0 once each, those below every tried λ (the measured cost need not fall with λ:
  λ = Λ can cost more than FB, docs/results.md, "Table 5 before issue 29"), then re-measures the λ with the lowest
  optimistic own bound.
- ``bracket-lambda``: the same bracketing, but the refinement interpolates the measured cost directly in λ
  (the deployed policy is a function of λ only, so this never depends on the latent model's monotonicity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from fbconstrain.inference.calibration.pooling import own_estimates, pool_history
from fbconstrain.inference.spec import SAFE_Z

RULES = ("paper", "bracket", "bracket-lambda")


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
    """η′ ← η′ ∓ s by the sign of C̄ − η (Alg. 2 lines 17–21); s halves on each reversal."""

    def __init__(self, budget: float, step: Optional[float]) -> None:
        self.budget, self.step = budget, step
        self.threshold = budget  # Alg. 2 line 2
        self.last_dir = 0

    def propose(self, trace: Sequence[Any], span: Optional[tuple[float, float]]) -> Proposal:
        if not trace:
            return Proposal("start", threshold=self.threshold)
        if self.step is None:  # Table 1 probes η′ = 100, 0, −100, −200 at η = 100: steps of size η
            self.step = self.budget if self.budget > 0 else initial_step(span, self.budget)
        c = trace[-1].cost
        direction = -1 if c > self.budget else (1 if c < self.budget else 0)
        if direction != 0 and self.last_dir != 0 and direction != self.last_dir:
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
        safe: bool = False, z: float = SAFE_Z,
    ) -> None:
        self.budget, self.step0, self.tol_lambda, self.lambda_max, self.space = budget, step, tol_lambda, lambda_max, space
        self.safe, self.z = safe, z  # safe: classify and interpolate on the upper bound (as select="safe" does)
        self.expansions = 0
        self.widths: list[float] = []

    def probes(self) -> tuple[float, ...]:
        """λ's probed, largest first, when Λ was measured over η and the search never went lower: Λ/10, Λ/100, 0."""
        return tuple(lam for lam in (self.lambda_max / 10.0, self.lambda_max / 100.0, 0.0)
                     if lam == 0.0 or lam > self.tol_lambda)

    def propose(self, trace: Sequence[Any], span: Optional[tuple[float, float]]) -> Proposal:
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
            if lam_top >= lam_max:
                # Λ tried and over η. The measured cost need not fall with λ (Λ may cost more than FB), so first
                # probe the grid below every tried λ, then re-measure the λ whose own episodes allow the lowest cost.
                lowest = min(p.lam for p in pts)
                probe = next((lam for lam in self.probes() if lam < lowest), None)
                if probe is not None:
                    return Proposal("probe", lam=probe)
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
