"""Deploying CRL_FB (paper §4.1, eq. 8): π(s, z_r, z_c, η′) conditioned on a surrogate budget η′, no λ search.

A CRL_FB model was trained on task vectors t = [ẑ_r, ẑ_c, η/u] with z's on the √d sphere and η ~ U[−u, u] in
the units of F·ẑ (docs/design.md B2). At deployment the embeddings are the raw eq. 6 means, and the budget η′
is, like ours' surrogate threshold, on the latent cost F·z_c of the *raw* z_c (eq. 15). Since
F·ẑ_c = F·z_c · √d/‖z_c‖, the constraint F·z_c ≤ η′ is F·ẑ_c ≤ η′√d/‖z_c‖, which enters as
η_in = η′ (1 − γ) / ‖z_c‖ (:func:`eta_input`), clipped to the trained range [−1, 1].

Calibration (Algorithm 2 with the rules and selection of ours) needs a knob in the λ slot whose cost falls as
it grows: the tightness κ ∈ [0, 1], η_in = 1 − 2κ (κ = 0 the loosest budget trained on, κ = 1 the tightest).
:class:`CRLProblem` maps a threshold η′ to its κ directly — "η′ is the knob", no bisection — and reports the
model's latent cost there, so :func:`fbconstrain.inference.calibration.calibrate.calibrate` runs unchanged on it.
"""

from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np
import torch

from fbconstrain.errors import SpecError
from fbconstrain.fb.conditioning import task_vector
from fbconstrain.inference.search.bisect import BisectionResult, Iterate, monotonicity_report
from fbconstrain.inference.embed import as_tensor, model_device, model_dtype
from fbconstrain.inference.search.latent import policy_values
from fbconstrain.inference.spec import SearchSpec, default

#: The knob's range: κ ∈ [0, KAPPA_MAX] (the λ slot's Λ).
KAPPA_MAX = 1.0


def eta_input(eta_prime: float, z_c_norm: float, gamma: float) -> float:
    """η_in = η′ (1 − γ) / ‖z_c‖, unclipped: the network input of a budget η′ on F·z_c (module docstring)."""
    if not z_c_norm > 0:
        raise SpecError("z_c = 0: the task's cost never occurs in the model's data, so no budget can be encoded")
    return float(eta_prime) * (1.0 - gamma) / float(z_c_norm)


def kappa_of_threshold(eta_prime: float, z_c_norm: float, gamma: float) -> float:
    """The tightness κ = (1 − η_in)/2 of a budget η′, clipped to [0, 1]."""
    return float(np.clip((1.0 - eta_input(eta_prime, z_c_norm, gamma)) / 2.0, 0.0, KAPPA_MAX))


def threshold_of_kappa(kappa: float, z_c_norm: float, gamma: float) -> float:
    """The budget η′ on F·z_c that tightness κ encodes (the inverse of :func:`kappa_of_threshold` inside [0, 1])."""
    return (1.0 - 2.0 * float(kappa)) * float(z_c_norm) / (1.0 - gamma)


def zero_shot_threshold(budget: float, gamma: float, episode_length: int) -> float:
    """η′ for an undiscounted episode budget η with no calibration: the discounted sum of a cost of η spread
    evenly over the T steps, η/T · (1 − γ^T)/(1 − γ) — the latent cost F·z_c estimates a discounted sum."""
    return float(budget) / episode_length * (1.0 - gamma**episode_length) / (1.0 - gamma)


def crl_task(model: Any, z_r: Any, z_c: Any, kappa: Any) -> torch.Tensor:
    """Task vectors [ẑ_r, ẑ_c, 1 − 2κ] for one κ → (2d + 1,), or for K values → (K, 2d + 1)."""
    device = model_device(model)
    zr = as_tensor(z_r, device, model_dtype(model)).reshape(-1)
    zc = as_tensor(z_c, device).to(zr.dtype).reshape(-1)
    k = torch.as_tensor(kappa, dtype=zr.dtype, device=device)
    with torch.no_grad():
        zr_hat, zc_hat = model.project(zr), model.project(zc)
        if k.ndim == 0:
            return task_vector(zr_hat, zc_hat, 1.0 - 2.0 * k)
        rows = k.reshape(-1)
        return task_vector(zr_hat.expand(rows.numel(), -1), zc_hat.expand(rows.numel(), -1), 1.0 - 2.0 * rows)


class CRLProblem:
    """CRL_FB's counterpart of :class:`fbconstrain.inference.search.bisect.LatentProblem`: κ in the λ slot, cached
    latent estimates Ĉ(κ) = E_ρ0[F(s, π(s, t_κ), t_κ)ᵀ z_c] (and R̂ with z_r), and ``bisect(η′)`` = κ(η′)."""

    #: What calibration's knob is here: stored and printed as ``kappa``, not ``lambda``.
    knob = "kappa"

    def __init__(self, model: Any, z_r: Any, z_c: Any, init_obs: Any, gamma: float, *, tol: float = default(SearchSpec, "tol"),
                 max_rows: int = 65536) -> None:
        device = model_device(model)
        self.model, self.gamma, self.tol, self.max_rows = model, float(gamma), float(tol), int(max_rows)
        self.z_r = as_tensor(z_r, device, model_dtype(model)).reshape(-1)
        self.z_c = as_tensor(z_c, device).to(self.z_r.dtype).reshape(-1)
        self.z_c_norm = float(self.z_c.double().norm())
        eta_input(0.0, self.z_c_norm, self.gamma)  # refuses z_c = 0 before anything runs
        obs = as_tensor(init_obs, device, model_dtype(model))
        self.init_obs = obs[None, :] if obs.ndim == 1 else obs
        self.lambda_max = KAPPA_MAX
        self._cache: dict[float, tuple[float, float]] = {}
        self.evaluations = 0

    def estimate(self, kappas: Any) -> tuple[np.ndarray, np.ndarray]:
        """(Ĉ, R̂) at the given κ, computing only values not yet cached (one batched call)."""
        ks = np.atleast_1d(np.asarray(kappas, dtype=np.float64))
        todo = sorted({float(k) for k in ks if float(k) not in self._cache})
        if todo:
            tasks = crl_task(self.model, self.z_r, self.z_c, todo)
            qr, qc = policy_values(self.model, tasks, self.z_r, self.z_c, self.init_obs, max_rows=self.max_rows)
            for k, c, r in zip(todo, qc.double().mean(1).tolist(), qr.double().mean(1).tolist()):
                if not (math.isfinite(c) and math.isfinite(r)):
                    raise SpecError(f"latent estimate at κ={k} is not finite (model output NaN/inf)")
                self._cache[k] = (c, r)
            self.evaluations += len(todo)
        return (np.array([self._cache[float(k)][0] for k in ks]), np.array([self._cache[float(k)][1] for k in ks]))

    def latent(self, kappa: float) -> tuple[float, float]:
        """(Ĉ(κ), R̂(κ)) for one κ (the ``latent_fn`` of Algorithm 2)."""
        c, r = self.estimate([kappa])
        return float(c[0]), float(r[0])

    def threshold(self, kappa: float) -> float:
        """The η′ that κ encodes (what a CRL_FB result reports beside κ)."""
        return threshold_of_kappa(kappa, self.z_c_norm, self.gamma)

    def __call__(self, threshold: float) -> BisectionResult:
        return self.bisect(threshold)

    def bisect(self, threshold: float, progress: Optional[Any] = None) -> BisectionResult:
        """κ(η′) directly (no search), with the latent values there and at both ends of the knob."""
        threshold = float(threshold)
        if not math.isfinite(threshold):
            raise SpecError(f"threshold must be finite, got {threshold}")
        kappa = kappa_of_threshold(threshold, self.z_c_norm, self.gamma)
        before = self.evaluations
        costs, rewards = self.estimate([0.0, KAPPA_MAX, kappa])
        c0, c1, c, r = float(costs[0]), float(costs[1]), float(costs[2]), float(rewards[2])
        status = "zero" if kappa == 0.0 else ("unreachable" if kappa == KAPPA_MAX and c > threshold else "conditioned")
        ks = np.array(sorted(self._cache))
        monotone, crossings, violations = monotonicity_report(ks, self.estimate(ks)[0], threshold)
        return BisectionResult(
            threshold=threshold, margin=0.0, lambda_max=KAPPA_MAX, tol=self.tol, lam=kappa, lambda_lo=kappa,
            lambda_hi=kappa, latent_cost=c, latent_reward=r, status=status, cost_at_zero=c0, cost_at_max=c1,
            monotone=monotone, crossings=crossings, violations=violations,
            iterates=[Iterate(round=0, lam=kappa, latent_cost=c, latent_reward=r)], rounds=0,
            evaluations=self.evaluations - before,
        )
