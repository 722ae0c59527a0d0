"""The FB pretraining losses of docs/design.md B2 (paper §3, Table 3; Touati & Ollivier 2021; Jeen et al. 2024).

Pure tensor functions, no modules and no host syncs, so each formula can be checked against a hand
computation. Shapes: K heads, N batch rows, d latent dimensions.
"""

from __future__ import annotations

from typing import Iterable

import torch

from fbconstrain.fb.networks import project_sphere

__all__ = [
    "measure_loss",
    "orthonormality_loss",
    "target_measure",
    "smoothed_action",
    "straight_through_clamp",
    "sample_z",
    "mix_count",
    "actor_loss",
    "lagrangian_actor_loss",
    "multiplier_loss",
    "conservative_penalty",
    "polyak_",
    "project_sphere",
]


def target_measure(f_target: torch.Tensor, b_target: torch.Tensor) -> torch.Tensor:
    """M̄ = min over heads of F̄(s', a', z)·B̄(s')ᵀ, (N, N) (docs/design.md B2: the target takes the min over heads).

    f_target (K, N, d), b_target (N, d); M̄_ij = min_k F̄_k(s'_i, a'_i, z_i)ᵀ B̄(s'_j).
    """
    return torch.matmul(f_target, b_target.T).amin(dim=0)


def measure_loss(
    m: torch.Tensor, m_target: torch.Tensor, discount: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """FB measure loss, returned as (off-diagonal part, diagonal part); their sum is the loss.

    docs/design.md B2, per head k and summed over heads (as the public FB code does):
        ½ · mean_{i≠j} (M_kij − γ·discount_i · M̄_ij)²   −   mean_i M_kii,
    with M_k = F_k(s, a, z)·B(s')ᵀ (K, N, N), M̄ (N, N) from :func:`target_measure`, and ``discount`` the
    (N,) product γ·discount_i (discount_i = 0 ends the bootstrap at a terminal transition).
    The off-diagonal mean is (Σ_all − Σ_diag)/(N(N−1)): no boolean mask, so no dynamic shapes.
    """
    n = m.shape[-1]
    diff = m - discount[:, None] * m_target  # (K, N, N)
    sq = diff.square()
    off = 0.5 * (sq.sum(dim=(-2, -1)) - torch.diagonal(sq, dim1=-2, dim2=-1).sum(-1)) / (n * (n - 1))
    diag = -torch.diagonal(m, dim1=-2, dim2=-1).mean(-1)
    return off.sum(), diag.sum()


def orthonormality_loss(b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Orthonormality regulariser on B, (off-diagonal part, diagonal part) (docs/design.md B2).

    With C = B(s')·B(s')ᵀ (N, N): mean_{i≠j} C_ij² − 2·mean_i C_ii. Pushes E_ρ[B Bᵀ] towards the
    identity (Touati & Ollivier 2021). Multiply by the configured weight (1 in Table 3's setting).
    """
    n = b.shape[0]
    c = b @ b.T
    c_diag = torch.diagonal(c)
    off = (c.square().sum() - c_diag.square().sum()) / (n * (n - 1))
    return off, -2.0 * c_diag.mean()


def straight_through_clamp(x: torch.Tensor, lo: float = -1.0, hi: float = 1.0) -> torch.Tensor:
    """clamp(x, lo, hi) in the forward pass, identity in the backward pass (gradient passed as if unclamped).

    The three public FB implementations clamp the actor's smoothed action this way; a hard clamp would give
    every element past ±1 no actor gradient (docs/pretraining.md, "One update").
    """
    return x + (x.clamp(lo, hi) - x).detach()


def smoothed_action(mean: torch.Tensor, eps: torch.Tensor, std: float, clip: float) -> torch.Tensor:
    """Policy smoothing: clamp(π(s, z) + clamp(σ·ε, −c, c), −1, 1), ε ~ N(0, I) given (Table 3: σ 0.2, c 0.3).

    The outer clamp is straight-through (:func:`straight_through_clamp`), as in the public FB code. The noise
    is drawn by the caller (from the run's generator), which keeps this function pure.
    """
    if std <= 0:
        return mean
    return straight_through_clamp(mean + (eps * std).clamp(-clip, clip))


def conservative_penalty(kind: str, f_samples: torch.Tensor, f_data: torch.Tensor, z: torch.Tensor,
                         b_next: torch.Tensor) -> torch.Tensor:
    """Conservative FB's penalty (Jeen et al. 2024 §3, App. B.1.3; docs/pretraining.md "Conservative FB").

    ``f_samples`` (K, S, N, d) is F at S action samples per row (uniform, the actor's at s and at s', and the
    data action), ``f_data`` (K, N, d) is F(s, a, z) at the data action. Summed over the K heads:

    - ``vc`` (value-conservative): mean_i logsumexp_s F_k(·, a_s, z_i)ᵀz_i − mean_i F_k(s_i, a_i, z_i)ᵀz_i;
    - ``mc`` (measure-conservative): the same on the measure, mean_ij logsumexp_s F_k(·, a_s, z_i)ᵀB(s'_j) −
      mean_ij F_k(s_i, a_i, z_i)ᵀB(s'_j).
    """
    if kind == "vc":
        q = torch.einsum("ksnd,nd->ksn", f_samples, z)
        data = torch.einsum("knd,nd->kn", f_data, z)
        return (torch.logsumexp(q, dim=1).mean(-1) - data.mean(-1)).sum()
    if kind == "mc":
        m = torch.einsum("ksnd,td->ksnt", f_samples, b_next)
        data = torch.matmul(f_data, b_next.T)
        return (torch.logsumexp(m, dim=1).mean(dim=(-2, -1)) - data.mean(dim=(-2, -1))).sum()
    raise ValueError(f"unknown conservative penalty {kind!r}")


def mix_count(n: int, mix_ratio: float) -> int:
    """Number k of the n training z's that come from B of batch states (docs/design.md B2: half)."""
    return int(round(mix_ratio * n))


def sample_z(b_batch: torch.Tensor, gauss: torch.Tensor, shift: int = 1) -> torch.Tensor:
    """Training z's (docs/design.md B2): rows from B of *other* states of the batch, the rest from N(0, I) on the √d sphere.

    ``gauss`` (n − k, d) are N(0, I) draws, projected here to √d; the first k = n − len(gauss) rows take
    √d·normalise(B(s'_{i+shift})) (row i+shift, wrapping): batch rows are i.i.d. draws, so a fixed shift is
    as random as a permutation and never pairs a row with its own state (CRL_FB draws its z_c with shift 2,
    so z_r and z_c of a row come from different states). ``b_batch`` is B(s') of the batch (n, d); it is
    detached here, z carries no gradient. Returns (n, d).
    """
    n, d = b_batch.shape
    k = n - gauss.shape[0]
    parts = [project_sphere(gauss, d)]
    if k > 0:
        other = torch.roll(b_batch.detach(), shifts=-shift, dims=0)[:k]
        parts.insert(0, project_sphere(other, d))
    return torch.cat(parts, dim=0)


def actor_loss(f_heads: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Actor loss −mean_i min_k F_k(s_i, a_i, z_i)ᵀ z_i, with a = π(s, z) + clipped noise (docs/design.md B2).

    Returns (loss, Q) with Q = min_k F_kᵀz (N,), the pessimistic value the actor climbs.
    """
    q = torch.einsum("knd,nd->kn", f_heads, z).amin(dim=0)
    return -q.mean(), q


def lagrangian_actor_loss(
    f_heads: torch.Tensor, z_r: torch.Tensor, z_c: torch.Tensor, eta: torch.Tensor, lam: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """CRL_FB's actor loss, the inner max of paper eq. 10: −mean_i [Q_r,i − λ_i (C_i − η_i)].

    Q_r = min_k F_kᵀz_r (pessimistic return, as :func:`actor_loss`), C = max_k F_kᵀz_c (pessimistic cost);
    ``lam`` (N,) is λ(z_r, z_c, η), detached here (the actor does not move λ). Returns (loss, Q_r, C).
    """
    q_r = torch.einsum("knd,nd->kn", f_heads, z_r).amin(dim=0)
    cost = torch.einsum("knd,nd->kn", f_heads, z_c).amax(dim=0)
    return -(q_r - lam.detach() * (cost - eta)).mean(), q_r, cost


def multiplier_loss(lam: torch.Tensor, cost: torch.Tensor, eta: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """CRL_FB's multiplier loss, the outer min of paper eq. 10 over λ ≥ 0: mean_i λ_i (η_i − C_i) / scale.

    Its gradient in λ_i is (η_i − C_i)/N/scale, so gradient descent raises λ where the latent cost C exceeds the
    budget η and lowers it where C is under it; C and η carry no gradient here. ``scale`` (the latent-cost unit,
    :func:`fbconstrain.fb.conditioning.eta_unit`) keeps the step of λ independent of the size of F's values.
    """
    return (lam * (eta - cost.detach())).mean() / scale


@torch.no_grad()
def polyak_(target: Iterable[torch.Tensor], online: Iterable[torch.Tensor], tau: float) -> None:
    """θ̄ ← (1 − τ)·θ̄ + τ·θ in place, for all tensors at once (Table 3: τ = 0.01 every step)."""
    t, o = list(target), list(online)
    if hasattr(torch, "_foreach_lerp_"):
        torch._foreach_lerp_(t, o, tau)
    else:  # pragma: no cover - older torch
        for a, b in zip(t, o):
            a.lerp_(b, tau)

