"""Latent Lagrangian policies and their value estimates (paper §5.1, eq. 14–15; docs/design.md B1).

z_λ = z_r − λ z_c is formed from the *raw* embeddings (the linearity of eq. 6 holds for raw means); the
projection ẑ_λ = model.project(z_λ) is applied just before the vector enters the actor or F. Values are
read with the raw vectors: Q_r ≈ F(s, π(s, ẑ_λ), ẑ_λ)ᵀ z_r and Q_c ≈ F(s, π(s, ẑ_λ), ẑ_λ)ᵀ z_c (eq. 15).
Ĉ_latent(λ) and R̂_latent(λ) are their means over a batch of initial states s ∼ ρ0 (Alg. 2 line 7).

Several λ are evaluated in one batched call: the initial-state batch is repeated once per λ, so a call
costs one actor and one F forward pass over K·N rows (split into chunks of ``max_rows``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence, Union

import numpy as np
import torch

from fbconstrain.errors import SpecError
from fbconstrain.inference.embed import as_tensor, model_device, model_dtype
from fbconstrain.inference.model import LatentModel

LambdaLike = Union[float, Sequence[float], np.ndarray, torch.Tensor]


def lagrangian_z(z_r: torch.Tensor, z_c: torch.Tensor, lambdas: LambdaLike) -> torch.Tensor:
    """Raw z_λ = z_r − λ z_c (§5.1) for a scalar λ → (d,), or for K values → (K, d)."""
    lam = torch.as_tensor(lambdas, dtype=z_r.dtype, device=z_r.device)
    if lam.ndim == 0:
        return z_r - lam * z_c
    return z_r[None, :] - lam.reshape(-1, 1) * z_c[None, :]


@dataclass
class LatentEstimate:
    """Ĉ_latent(λ) and R̂_latent(λ) (means over the initial states) for K values of λ."""

    lambdas: np.ndarray
    cost: np.ndarray
    reward: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"lambdas": self.lambdas.tolist(), "cost": self.cost.tolist(), "reward": self.reward.tolist()}


def _lambda_array(lambdas: LambdaLike) -> np.ndarray:
    lam = np.atleast_1d(np.asarray(lambdas.detach().cpu() if isinstance(lambdas, torch.Tensor) else lambdas, dtype=np.float64))
    if lam.ndim != 1 or lam.size == 0:
        raise SpecError("lambdas must be a scalar or a non-empty 1-D sequence")
    if not np.all(np.isfinite(lam)):
        raise SpecError("lambda values must be finite")
    return lam


def latent_values(
    model: LatentModel,
    z_r: Any,
    z_c: Any,
    init_obs: Any,
    lambdas: LambdaLike,
    *,
    max_rows: int = 65536,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-state Q_r, Q_c (eq. 15) at a = π(s, ẑ_λ): two (K, N) tensors for K λ values and N initial states."""
    device, dtype = model_device(model), model_dtype(model)
    zr = as_tensor(z_r, device, dtype).reshape(-1)
    zc = as_tensor(z_c, device).to(zr.dtype).reshape(-1)
    obs = as_tensor(init_obs, device, dtype)
    if obs.ndim == 1:
        obs = obs[None, :]
    if obs.shape[0] == 0:
        raise SpecError("need at least one initial state")
    if zr.shape != zc.shape:
        raise SpecError(f"z_r and z_c differ in shape: {tuple(zr.shape)} vs {tuple(zc.shape)}")
    lam = _lambda_array(lambdas)
    with torch.no_grad():
        z_hat = model.project(lagrangian_z(zr, zc, torch.as_tensor(lam, device=device)))  # (K, d)
    return policy_values(model, z_hat, zr, zc, obs, max_rows=max_rows)


def policy_values(model: LatentModel, inputs: torch.Tensor, z_r: torch.Tensor, z_c: torch.Tensor,
                  obs: torch.Tensor, *, max_rows: int = 65536) -> tuple[torch.Tensor, torch.Tensor]:
    """Q_r, Q_c (K, N) of K policy inputs (an FB ẑ_λ, or a CRL_FB task vector) at N states: F(s, π(s, x), x)ᵀz.

    The input x goes to the actor and F as it is; the values are read with the raw z_r, z_c (eq. 15).
    """
    k, n = inputs.shape[0], obs.shape[0]
    with torch.no_grad():
        # Process whole input blocks so every block is [x_j repeated over the N states].
        per_chunk = max(1, max_rows // n)
        # The z-independent part of the actor is computed once for the N states where the model offers it.
        policy_rows = model.policy_for_states(obs) if hasattr(model, "policy_for_states") else None
        qr_parts, qc_parts = [], []
        for j0 in range(0, k, per_chunk):
            zb = inputs[j0 : j0 + per_chunk]
            kb = zb.shape[0]
            rows_obs = obs.repeat(kb, 1)  # (kb·N, obs_dim), input-major
            rows_z = zb.repeat_interleave(n, dim=0)  # (kb·N, input dim)
            act = policy_rows(rows_z) if policy_rows is not None else model.policy(rows_obs, rows_z)
            f = model.successor(rows_obs, act, rows_z)  # (kb·N, d)
            qr_parts.append((f @ z_r.to(f.dtype)).reshape(kb, n))
            qc_parts.append((f @ z_c.to(f.dtype)).reshape(kb, n))
    return torch.cat(qr_parts, 0), torch.cat(qc_parts, 0)


def latent_estimates(
    model: LatentModel,
    z_r: Any,
    z_c: Any,
    init_obs: Any,
    lambdas: LambdaLike,
    *,
    max_rows: int = 65536,
) -> LatentEstimate:
    """Ĉ_latent(λ) = E_{s∼ρ0}[F(s, π(s,ẑ_λ), ẑ_λ)ᵀ z_c] and the reward analogue, for K λ at once (docs/design.md B1)."""
    lam = _lambda_array(lambdas)
    qr, qc = latent_values(model, z_r, z_c, init_obs, lam, max_rows=max_rows)
    return LatentEstimate(
        lambdas=lam,
        cost=qc.double().mean(dim=1).cpu().numpy(),
        reward=qr.double().mean(dim=1).cpu().numpy(),
    )


def policy_z(model: LatentModel, z_r: Any, z_c: Any, lam: float) -> torch.Tensor:
    """The projected policy input ẑ_λ = project(z_r − λ z_c) that deploys π_{z_λ} (§5.1, docs/design.md B1)."""
    device = model_device(model)
    zr = as_tensor(z_r, device, model_dtype(model)).reshape(-1)
    zc = as_tensor(z_c, device).to(zr.dtype).reshape(-1)
    with torch.no_grad():
        return model.project(lagrangian_z(zr, zc, float(lam)))
