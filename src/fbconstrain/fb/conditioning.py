"""What F and the actor are conditioned on during pretraining: FB's z, or CRL_FB's task (z_r, z_c, η) (paper §4.1).

One training loop (:class:`fbconstrain.fb.agent.FBAgent`) serves both methods; a conditioning strategy supplies the
three things that differ (docs/design.md B2, CRL_FB):

1. the random draws of a batch (from the run's generator, before the loss, so the loss stays a pure function);
2. the task vector each batch row's F and actor see: z (FB), or t = [z_r, z_c, η/u] (CRL_FB, :func:`task_vector`);
3. the actor's objective and any extra loss: FB climbs min_k F_kᵀz; CRL_FB climbs the Lagrangian of eq. 10,
   F·z_r − λ(t)(F·z_c − η), while λ(t) descends on it (it rises where the latent cost exceeds η).

The measure loss of F and B is the same for both (the successor measure of the conditioned policy).

CRL_FB's budget range, in the model's own latent cost units. z_c is drawn from FB's z mixture on the √d sphere, so
its latent cost F·z_c is the discounted sum of the per-step "cost" B(s)ᵀz_c (Touati & Ollivier 2021: the reward a
z encodes under orthonormal B). With E_ρ[B Bᵀ] = I (the orthonormality loss) that cost has RMS ‖z_c‖ = √d under
ρ, so a discounted sum is of the order u = √d / (1 − γ) (:func:`eta_unit`) and either sign. Budgets are drawn
η ~ U[−u, u] and enter the networks as η/u ∈ [−1, 1]; a fixed range, not one tracked from the model's own costs,
because a tracked range follows the constrained policy's costs down and collapses onto the cheapest ones.

The family draw (``cost_z="family"``, docs/pretraining.md "CRL_FB's cost embeddings"). Deployed cost embeddings
are not like the mixture's z's: the velocity indicator's z_c = E_ρ[c B] is almost the direction of E_ρ[B]
(cos 0.998 on the maze, where mixture z's reach at most 0.39). So a share of the rows instead takes the
embedding of a cost the model will be asked about: the domain's indicator 1[speed(s') > v] at a limit v drawn
log-uniformly over [¼, 2] × the domain's default limit (:data:`FAMILY_LIMITS`), computed on the batch as ρ with
the current B (:func:`family_cost_z`, the same mean as ``fbc embed``'s eq. 6 on those rows), and a budget over
that cost's own latent range: η′ = q/(1 − γ), q ~ U[0, 1] the discounted share of steps over the limit, which
enters as η_in = q/‖z_c‖ (the deployed encoding, :mod:`fbconstrain.inference.search.crl`), clipped to 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Protocol

import torch

from fbconstrain.fb import losses as L
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.spec import PretrainSpec

#: Extra metric columns of CRL_FB, after FB's: mean λ(t) and the mean latent violation (C − η)₊ of the batch.
CRL_METRICS = ("lambda_mean", "latent_violation")

#: The family draw's speed limits, as multiples of the domain's default limit (log-uniform between the two).
FAMILY_LIMITS = (0.25, 2.0)


def family_limits(u: torch.Tensor) -> torch.Tensor:
    """Limits (multiples of the domain's default) for uniform draws u ∈ [0, 1): log-uniform over FAMILY_LIMITS."""
    lo, hi = FAMILY_LIMITS
    return lo * (hi / lo) ** u


def family_cost_z(b: torch.Tensor, speed: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
    """z_c,i = (1/N) Σ_j 1[speed_j > limit_i] B(s'_j): eq. 6 of the indicator at each row's limit, over the N rows
    (b (N, d) with no gradient, speed (N,) and limits (M,) in the same units); returns (M, d)."""
    over = (speed[None, :] > limits[:, None]).to(b.dtype)
    return over @ b / b.shape[0]


def eta_unit(d: int, gamma: float) -> float:
    """u = √d / (1 − γ): the scale of a latent value F·z for z on the √d sphere (module docstring)."""
    return math.sqrt(d) / (1.0 - gamma)


def task_vector(z_r: torch.Tensor, z_c: torch.Tensor, eta_in: torch.Tensor) -> torch.Tensor:
    """t = [z_r, z_c, η/u], (N, 2d + 1) (or (2d + 1,) for one task): CRL_FB's input to F, the actor and λ.

    z_r and z_c are on the √d sphere (projected, as FB's z); ``eta_in`` is the budget in units of
    :func:`eta_unit`, (N,) or a scalar.
    """
    eta = torch.as_tensor(eta_in, dtype=z_r.dtype, device=z_r.device).expand(z_r.shape[:-1]).unsqueeze(-1)
    return torch.cat([z_r, z_c, eta], dim=-1)


@dataclass
class ActorTerms:
    """The method-specific losses of one batch: the actor's, the Q it climbs (N,), an extra loss (λ's) and metrics."""

    actor_loss: torch.Tensor
    q: torch.Tensor
    extra_loss: Optional[torch.Tensor] = None
    metrics: list[torch.Tensor] = field(default_factory=list)


class Conditioning(Protocol):
    """The method-specific part of one update (module docstring)."""

    metric_names: tuple[str, ...]
    needs_speed: bool  # whether draw()'s tensors are followed by the batch's speeds (CRL_FB's family z_c)

    def draw(self, generator: torch.Generator, n: int) -> tuple[torch.Tensor, ...]:
        """The batch's random draws for :meth:`task` (drawn before the actor's smoothing noise)."""

    def task(self, b_next: torch.Tensor, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """The task vector of every batch row, (N, task_dim), no gradient."""

    def actor_terms(self, model: FBModel, f_pi: torch.Tensor, task: torch.Tensor) -> ActorTerms:
        """The actor's loss, the Q it climbs, any extra loss and the extra metrics of one batch."""


class RewardConditioning:
    """FB: F(s, a, z) and π(s, z) with z from the mixture of :func:`fbconstrain.fb.losses.sample_z`."""

    metric_names: tuple[str, ...] = ()
    needs_speed = False

    def __init__(self, d: int, mix: int, device: torch.device):
        self.d, self.mix, self.device = d, mix, device

    def draw(self, generator: torch.Generator, n: int) -> tuple[torch.Tensor, ...]:
        return (torch.randn((n - self.mix, self.d), generator=generator, device=self.device),)

    def task(self, b_next: torch.Tensor, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return L.sample_z(b_next, draws[0])

    def actor_terms(self, model: FBModel, f_pi: torch.Tensor, task: torch.Tensor) -> ActorTerms:
        loss, q = L.actor_loss(f_pi, task)
        return ActorTerms(loss, q)


class ConstrainedConditioning:
    """CRL_FB: F(s, a, z_r, z_c, η), π(s, z_r, z_c, η) and λ(z_r, z_c, η), trained on the Lagrangian of eq. 10.

    z_r and z_c come from FB's mixture (independent Gaussian draws; B-rows of two different other states),
    η ~ U[−u, u]; with ``family`` a share of the rows' (z_c, η) is a family draw instead (module docstring).
    """

    metric_names = CRL_METRICS

    def __init__(self, d: int, mix: int, gamma: float, device: torch.device, *, family: bool = False,
                 share: float = 0.5):
        self.d, self.mix, self.device = d, mix, device
        self.unit = eta_unit(d, gamma)
        self.family, self.share = family, float(share)
        self.needs_speed = family

    def draw(self, generator: torch.Generator, n: int) -> tuple[torch.Tensor, ...]:
        shape = (n - self.mix, self.d)
        gauss_r = torch.randn(shape, generator=generator, device=self.device)
        gauss_c = torch.randn(shape, generator=generator, device=self.device)
        uniform = torch.rand((n,), generator=generator, device=self.device)
        if not self.family:  # the paper's stream, unchanged
            return gauss_r, gauss_c, uniform
        family = torch.rand((3, n), generator=generator, device=self.device)  # which rows, limit, budget share q
        return gauss_r, gauss_c, uniform, family

    def task(self, b_next: torch.Tensor, draws: tuple[torch.Tensor, ...]) -> torch.Tensor:
        gauss_r, gauss_c, uniform = draws[:3]
        z_r = L.sample_z(b_next, gauss_r, shift=1)
        z_c = L.sample_z(b_next, gauss_c, shift=2)
        eta_in = 2.0 * uniform - 1.0
        if self.family:
            z_c, eta_in = self._family(b_next.detach(), z_c, eta_in, *draws[3:])
        return task_vector(z_r, z_c, eta_in)

    def _family(self, b: torch.Tensor, z_c: torch.Tensor, eta_in: torch.Tensor, u: torch.Tensor,
                speed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Replace the (z_c, η_in) of a ``share`` of the rows by family draws (rows whose cost is never on in the
        batch keep theirs: an all-zero z_c encodes no cost)."""
        raw = family_cost_z(b, speed.to(b.dtype), family_limits(u[1]).to(b.dtype))
        norm = raw.norm(dim=1)
        use = (u[0] < self.share) & (norm > 0)
        safe = torch.where(norm > 0, norm, torch.ones_like(norm))
        z_c = torch.where(use[:, None], L.project_sphere(raw, self.d), z_c)
        eta_in = torch.where(use, torch.clamp(u[2] / safe, max=1.0), eta_in)
        return z_c, eta_in

    def split(self, task: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z_r, z_c, η in latent units) of task vectors (N, 2d + 1)."""
        d = self.d
        return task[..., :d], task[..., d : 2 * d], task[..., 2 * d] * self.unit

    def actor_terms(self, model: FBModel, f_pi: torch.Tensor, task: torch.Tensor) -> ActorTerms:
        assert model.multiplier is not None, "a CRL_FB model has a multiplier network"
        z_r, z_c, eta = self.split(task)
        lam = model.multiplier(task)
        a_loss, q_r, cost = L.lagrangian_actor_loss(f_pi, z_r, z_c, eta, lam)
        m_loss = L.multiplier_loss(lam, cost, eta, self.unit)
        violation = torch.relu(cost.detach() - eta).mean()
        return ActorTerms(a_loss, q_r, m_loss, [lam.detach().mean(), violation])


def conditioning_for(spec: PretrainSpec, d: int, mix: int, device: torch.device) -> Conditioning:
    """The strategy of a run's ``method`` (``fb`` or ``crl-fb``, with its ``cost_z`` draw)."""
    if spec.method == "crl-fb":
        return ConstrainedConditioning(d, mix, spec.gamma, device, family=spec.cost_z == "family",
                                       share=spec.cost_z_share)
    return RewardConditioning(d, mix, device)
