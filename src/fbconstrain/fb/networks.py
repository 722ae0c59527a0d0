"""FB networks (docs/design.md B2, paper Table 3): forward F(s, a, z), backward B(s'), actor π(s, z); the model
that holds them is :class:`fbconstrain.fb.model.FBModel`.

CRL_FB (``method="crl-fb"``, paper §4.1 eq. 7–10) conditions F and the actor on a task vector
t = [z_r, z_c, η] of 2d + 1 numbers instead of z (:mod:`fbconstrain.fb.conditioning` builds it), and adds
the multiplier network λ(t) ≥ 0 (:class:`Multiplier`); B is unchanged. Everything else below holds for both.

Structure (the one public FB code for the paper's model uses, Jeen et al. 2024):
- F: two embeddings, one of (s, a) and one of (s, z) (the "preprocessors", ReLU MLPs with a ReLU on their
  output), concatenated, then an ensemble of 2 output heads. The heads share their input, so they run
  fused: the first layer of both heads is one matmul, the others are batched matmuls over the head axis.
- B: a ReLU MLP of s' whose output is projected to the sphere of radius √d (docs/design.md B2).
- Actor: embeddings of s and of (s, z), concatenated, then a trunk whose first layer is followed by
  LayerNorm and tanh, ReLU after the others, and a tanh on the output: a deterministic policy in [−1, 1].
- ``layer_norm=True`` also puts LayerNorm + tanh after the first layer of every embedding MLP and of B,
  as the original FB code of Touati et al. does (Jeen et al.'s code, hence ``paper``, does not).

``obs_shift``/``obs_scale`` (optional, the run's ``obs_norm``): each network standardises its observation
input first, (s − shift)/scale with the dataset's mean and std, so that position and velocity enter on the
scale of z's entries (≈ 1) instead of theirs (docs/pretraining.md, "Observation standardisation"). The
statistics live in ``arch`` (the checkpoint's JSON), not in the state dict, so older checkpoints load unchanged.

``obs_fourier`` (optional, the run's ``fourier_features``): after that, each network appends random
Fourier features sin(2π sW), cos(2π sW) of its observation (Tancik et al., 2020), W a fixed obs_dim × K
matrix drawn once per run and kept in ``arch``; ``fourier_in="backward"`` gives them to B alone. A plain MLP of a 4-number maze state is smooth on the scale
of centimetres, which blurs a 1.5 cm goal; the features let it resolve that scale.

Every ``forward`` takes ``detach_params``: with it the layers read detached views of their weights, so a
loss can send gradients *through* a network to its inputs without producing gradients for its weights
(the actor loss goes through F this way; docs/design.md B2 trains F only by the measure loss).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import torch
import torch.nn.functional as fn
from torch import nn

from fbconstrain.seeds import fourier_seed


MIN_SHARED_ROWS = 16  # fewest states whose z-independent actor rows are computed once (Actor.for_states)


def project_sphere(z: torch.Tensor, d: int) -> torch.Tensor:
    """√d · z / ‖z‖ along the last axis: the sphere the actor and F were trained on (docs/design.md B1/B2)."""
    return math.sqrt(d) * fn.normalize(z, dim=-1)


def _w(p: torch.Tensor, detach: bool) -> torch.Tensor:
    return p.detach() if detach else p


class ObsNorm(nn.Module):
    """(s − shift) / scale with fixed per-dimension statistics; the identity when none are given."""

    def __init__(self, obs_dim: int, shift: Sequence[float] | None = None, scale: Sequence[float] | None = None):
        super().__init__()
        self.active = shift is not None and scale is not None
        if not self.active:
            return
        if len(shift) != obs_dim or len(scale) != obs_dim or min(scale) <= 0:
            raise ValueError(f"obs_shift/obs_scale need {obs_dim} entries and positive scales")
        # persistent=False: not in the state dict (the statistics are in ``arch``)
        self.register_buffer("shift", torch.tensor(list(shift), dtype=torch.float32), persistent=False)
        self.register_buffer("inv_scale", 1.0 / torch.tensor(list(scale), dtype=torch.float32), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.shift) * self.inv_scale if self.active else obs


class ObsEncoder(nn.Module):
    """The observation input of every network: :class:`ObsNorm`, then [s, sin(2π sW), cos(2π sW)] when a
    frequency matrix W (obs_dim × K) is given; ``out_dim`` is obs_dim + 2K."""

    def __init__(self, obs_dim: int, shift: Sequence[float] | None = None, scale: Sequence[float] | None = None,
                 fourier: Sequence[Sequence[float]] | None = None):
        super().__init__()
        self.norm = ObsNorm(obs_dim, shift, scale)
        self.out_dim = obs_dim
        self.active = fourier is not None
        if not self.active:
            return
        w = torch.tensor([list(row) for row in fourier], dtype=torch.float32)
        if w.ndim != 2 or w.shape[0] != obs_dim or w.shape[1] < 1 or not torch.isfinite(w).all():
            raise ValueError(f"obs_fourier must be a finite {obs_dim} × K matrix (K ≥ 1)")
        self.register_buffer("two_pi_w", 2 * math.pi * w, persistent=False)  # in ``arch``, not the state dict
        self.out_dim = obs_dim + 2 * w.shape[1]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.norm(obs)
        if not self.active:
            return x
        phase = x @ self.two_pi_w
        return torch.cat([x, torch.sin(phase), torch.cos(phase)], dim=-1)


def fourier_frequencies(obs_dim: int, features: int, scale: float, seed: int) -> list[list[float]]:
    """W ~ N(0, scale²) of shape obs_dim × features, from its own generator seeded by the run's seed."""
    gen = torch.Generator().manual_seed(fourier_seed(seed))
    return (scale * torch.randn(obs_dim, features, generator=gen, dtype=torch.float64)).tolist()


def obs_stats(obs: "torch.Tensor | Sequence", floor: float = 1e-3) -> tuple[list[float], list[float]]:
    """Per-dimension mean and std (floored, so a constant input stays finite) of a dataset's observations."""
    x = torch.as_tensor(obs, dtype=torch.float64)
    return x.mean(0).tolist(), x.std(0, correction=0).clamp_min(floor).tolist()


class MLP(nn.Module):
    """Linear layers with ReLU between them; optional LayerNorm + tanh after the first, optional ReLU on the output."""

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int],
        out_dim: int,
        *,
        first_norm: bool = False,
        out_relu: bool = False,
    ):
        super().__init__()
        dims = [in_dim, *hidden, out_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        # LayerNorm + tanh after the first layer (only when there is a hidden layer to normalise).
        self.norm = nn.LayerNorm(dims[1]) if first_norm and len(dims) > 2 else None
        self.out_relu = out_relu

    def forward(self, x: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = fn.linear(x, _w(layer.weight, detach_params), _w(layer.bias, detach_params))
            if i == last:
                break
            if i == 0 and self.norm is not None:
                x = torch.tanh(
                    fn.layer_norm(
                        x, self.norm.normalized_shape,
                        _w(self.norm.weight, detach_params), _w(self.norm.bias, detach_params),
                        self.norm.eps,
                    )
                )
            else:
                x = torch.relu(x)
        return torch.relu(x) if self.out_relu else x


class EnsembleHeads(nn.Module):
    """K ReLU MLP heads on one shared input, computed together: (N, in) → (K, N, out).

    Every layer is one ``baddbmm`` over the head axis (the shared input is broadcast, not copied, for the
    first), so the ensemble costs the kernel calls of one head and keeps (K, N, ·) activations contiguous.
    Weights are stored (K, fan_in, fan_out) and initialised like ``nn.Linear`` (uniform ±1/√fan_in for
    weights and biases), i.e. like K independent heads.
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, heads: int = 2):
        super().__init__()
        self.heads = heads
        self.dims = [in_dim, *hidden, out_dim]
        self.ws = nn.ParameterList(
            nn.Parameter(torch.empty(heads, a, b)) for a, b in zip(self.dims[:-1], self.dims[1:])
        )
        self.bs = nn.ParameterList(nn.Parameter(torch.empty(heads, 1, b)) for b in self.dims[1:])
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        for w, b, fan_in in zip(self.ws, self.bs, self.dims[:-1]):
            bound = 1.0 / math.sqrt(fan_in)
            w.uniform_(-bound, bound)
            b.uniform_(-bound, bound)

    def forward(self, x: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        h = x.unsqueeze(0).expand(self.heads, -1, -1)  # (K, N, in), a broadcast view
        last = len(self.ws) - 1
        for i, (w, b) in enumerate(zip(self.ws, self.bs)):
            h = torch.baddbmm(_w(b, detach_params), h, _w(w, detach_params))
            if i < last:
                h = torch.relu(h)
        return h


class ForwardNet(nn.Module):
    """F(s, a, z) → (K, N, d): (s, a) and (s, z) embeddings, concatenated, into K fused heads (docs/design.md B2)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        d: int,
        preprocessor_hidden: Sequence[int],
        embed_dim: int,
        forward_hidden: Sequence[int],
        heads: int = 2,
        layer_norm: bool = False,
        obs_shift: Sequence[float] | None = None,
        obs_scale: Sequence[float] | None = None,
        obs_fourier: Sequence[Sequence[float]] | None = None,
        task_dim: int | None = None,
    ):
        super().__init__()
        self.obs_in = ObsEncoder(obs_dim, obs_shift, obs_scale, obs_fourier)
        n = self.obs_in.out_dim
        self.embed_sa = MLP(n + act_dim, preprocessor_hidden, embed_dim, first_norm=layer_norm, out_relu=True)
        self.embed_sz = MLP(n + (task_dim or d), preprocessor_hidden, embed_dim, first_norm=layer_norm,
                            out_relu=True)
        self.heads = EnsembleHeads(2 * embed_dim, forward_hidden, d, heads)

    def forward(
        self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor, detach_params: bool = False
    ) -> torch.Tensor:
        obs = self.obs_in(obs)
        e_sa = self.embed_sa(torch.cat([obs, action], dim=-1), detach_params)
        e_sz = self.embed_sz(torch.cat([obs, z], dim=-1), detach_params)
        return self.heads(torch.cat([e_sa, e_sz], dim=-1), detach_params)


class BackwardNet(nn.Module):
    """B(s') → (N, d) on the sphere of radius √d (docs/design.md B2: B ends with a projection to norm √d)."""

    def __init__(self, obs_dim: int, d: int, hidden: Sequence[int], layer_norm: bool = False,
                 obs_shift: Sequence[float] | None = None, obs_scale: Sequence[float] | None = None,
                 obs_fourier: Sequence[Sequence[float]] | None = None):
        super().__init__()
        self.d = d
        self.obs_in = ObsEncoder(obs_dim, obs_shift, obs_scale, obs_fourier)
        self.mlp = MLP(self.obs_in.out_dim, hidden, d, first_norm=layer_norm)

    def forward(self, obs: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        return project_sphere(self.mlp(self.obs_in(obs), detach_params), self.d)


class Actor(nn.Module):
    """Deterministic tanh policy mean π(s, z) ∈ [−1, 1]^act_dim (docs/design.md B2; noise is added by the trainer)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        d: int,
        preprocessor_hidden: Sequence[int],
        embed_dim: int,
        actor_hidden: Sequence[int],
        layer_norm: bool = False,
        obs_shift: Sequence[float] | None = None,
        obs_scale: Sequence[float] | None = None,
        obs_fourier: Sequence[Sequence[float]] | None = None,
        task_dim: int | None = None,
    ):
        super().__init__()
        self.obs_in = ObsEncoder(obs_dim, obs_shift, obs_scale, obs_fourier)
        n = self.obs_in.out_dim
        self.embed_s = MLP(n, preprocessor_hidden, embed_dim, first_norm=layer_norm, out_relu=True)
        self.embed_sz = MLP(n + (task_dim or d), preprocessor_hidden, embed_dim, first_norm=layer_norm,
                            out_relu=True)
        self.trunk = MLP(2 * embed_dim, actor_hidden, act_dim, first_norm=True)

    def forward(self, obs: torch.Tensor, z: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        obs = self.obs_in(obs)
        h = torch.cat([self.embed_s(obs, detach_params), self.embed_sz(torch.cat([obs, z], -1), detach_params)], -1)
        return torch.tanh(self.trunk(h, detach_params))

    def for_states(self, obs: torch.Tensor) -> "Callable[[torch.Tensor], torch.Tensor]":
        """``act(z_rows)`` = ``self(obs.repeat(k, 1), z_rows)`` for (k·N, d) inputs, with the z-independent
        embed_s(s) of the N states computed once instead of k times (Algorithm 1 evaluates many z on one
        batch of initial states; inference only). Rows of a matmul do not depend on how many rows are
        computed beside them once there are several, so this is bit-identical for N ≥ ``MIN_SHARED_ROWS``
        (tests/test_latent_cache.py); below that it computes the repeated rows as ``forward`` does."""
        n = obs.shape[0]
        x = self.obs_in(obs)
        h_s = self.embed_s(x) if n >= MIN_SHARED_ROWS else None

        def act(z_rows: torch.Tensor) -> torch.Tensor:
            k = z_rows.shape[0] // n
            xs = x.repeat(k, 1)
            hs = h_s.repeat(k, 1) if h_s is not None else self.embed_s(xs)
            return torch.tanh(self.trunk(torch.cat([hs, self.embed_sz(torch.cat([xs, z_rows], -1))], -1)))

        return act


class Multiplier(nn.Module):
    """CRL_FB's Lagrange multiplier λ(z_r, z_c, η) = Λ·σ(MLP(t) − log(Λ − 1)) ∈ (0, Λ) of a task vector t (eq. 10).

    λ is a function of the task, as in eq. 10, so one network serves every (z_r, z_c, η) the model is trained
    on. The sigmoid keeps λ ≥ 0 with a gradient everywhere (a clamp at 0 would stop a λ that reached 0 from
    rising again; its gradient vanishes as λ → 0, so λ settles at 0 where the constraint is slack) and bounds it
    by Λ = ``cap``: with softplus (unbounded) λ grows without limit on the budgets below every reachable latent
    cost (docs/pretraining.md, "CRL_FB: the primal-dual baseline"). The offset makes
    λ = 1 at a zero MLP output, FB(z_r − z_c)'s fixed trade-off.
    """

    def __init__(self, task_dim: int, hidden: Sequence[int], cap: float):
        super().__init__()
        if not cap > 1:
            raise ValueError(f"the multiplier's cap must be > 1, got {cap}")
        self.cap = float(cap)
        self.offset = math.log(self.cap - 1.0)
        self.mlp = MLP(task_dim, hidden, 1)

    def forward(self, task: torch.Tensor) -> torch.Tensor:
        return self.cap * torch.sigmoid(self.mlp(task) - self.offset).squeeze(-1)
