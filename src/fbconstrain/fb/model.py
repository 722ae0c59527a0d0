"""The FB model (docs/design.md B2): F, B, the actor and, for CRL_FB, the multiplier λ, built from one ``arch`` dict.

``arch`` holds the constructor arguments; checkpoints store it, so a model is rebuilt without its training spec.
The networks themselves are in :mod:`fbconstrain.fb.networks`.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import torch
from torch import nn

from fbconstrain.fb.networks import Actor, BackwardNet, ForwardNet, Multiplier, project_sphere


#: F heads of every model (Table 3's ensemble of 2); part of ``arch``, so a checkpoint records it.
HEADS = 2

#: Training methods (the run spec's ``method``): FB (reward-conditioned), CRL_FB (paper §4.1).
METHODS = ("fb", "crl-fb")


def task_dim(method: str, d: int) -> int:
    """Width of the task input of F and the actor: z (d) for FB, [z_r, z_c, η] (2d + 1) for CRL_FB."""
    return 2 * d + 1 if method == "crl-fb" else d


def model_arch(obs_dim: int, act_dim: int, d: int, *, preprocessor_hidden: Sequence[int], embed_dim: int,
               forward_hidden: Sequence[int], backward_hidden: Sequence[int], actor_hidden: Sequence[int],
               heads: int = HEADS, layer_norm: bool = False, obs_shift: Sequence[float] | None = None,
               obs_scale: Sequence[float] | None = None, obs_fourier: Sequence[Sequence[float]] | None = None,
               fourier_in: str = "all", method: str = "fb", lambda_cap: float | None = None) -> dict:
    """The ``arch`` dict of an :class:`FBModel` (its constructor arguments, JSON-ready), the one place it is built.

    :meth:`fbconstrain.fb.spec.PretrainSpec.arch` and :class:`FBModel` both call it, and checkpoints store it, so
    ``FBModel.from_arch(arch).arch == arch``. ``obs_shift``/``obs_scale`` appear only together, ``fourier_in`` only
    with ``obs_fourier``, ``method`` and ``lambda_cap`` only for CRL_FB (so FB checkpoints keep their arch).
    """
    if fourier_in not in ("all", "backward"):
        raise ValueError(f"fourier_in must be 'all' or 'backward', got {fourier_in!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    arch = {
        "obs_dim": int(obs_dim),
        "act_dim": int(act_dim),
        "d": int(d),
        "preprocessor_hidden": [int(h) for h in preprocessor_hidden],
        "embed_dim": int(embed_dim),
        "forward_hidden": [int(h) for h in forward_hidden],
        "backward_hidden": [int(h) for h in backward_hidden],
        "actor_hidden": [int(h) for h in actor_hidden],
        "heads": int(heads),
        "layer_norm": bool(layer_norm),
    }
    if obs_shift is not None and obs_scale is not None:
        arch["obs_shift"] = [float(v) for v in obs_shift]
        arch["obs_scale"] = [float(v) for v in obs_scale]
    if obs_fourier is not None:
        arch["obs_fourier"] = [[float(v) for v in row] for row in obs_fourier]
        arch["fourier_in"] = fourier_in
    if method != "fb":
        if lambda_cap is None:
            raise ValueError(f"method {method} needs lambda_cap (the run spec's)")
        arch["method"] = method
        arch["lambda_cap"] = float(lambda_cap)
    return arch


class FBModel(nn.Module):
    """A pretrained FB model: F, B and the actor; implements :class:`fbconstrain.inference.model.LatentModel`.

    ``arch`` holds the constructor arguments (stored in checkpoints so a model can be rebuilt without its
    training spec). Targets and optimiser live in :class:`fbconstrain.fb.agent.FBAgent`, not here.
    """

    def __init__(self, obs_dim: int, act_dim: int, d: int, preprocessor_hidden: Sequence[int] = (1024, 1024),
                 embed_dim: int = 512, forward_hidden: Sequence[int] = (1024, 1024),
                 backward_hidden: Sequence[int] = (256, 256, 256), actor_hidden: Sequence[int] = (1024, 1024),
                 **options: Any):
        """``options``: the other arguments of :func:`model_arch` (heads, layer_norm, obs_shift, obs_scale,
        obs_fourier, fourier_in, method, lambda_cap), which validates them all."""
        super().__init__()
        self.arch = model_arch(
            obs_dim, act_dim, d, preprocessor_hidden=preprocessor_hidden, embed_dim=embed_dim,
            forward_hidden=forward_hidden, backward_hidden=backward_hidden, actor_hidden=actor_hidden, **options,
        )
        heads, layer_norm = self.arch["heads"], self.arch["layer_norm"]
        method, fourier_in = self.arch.get("method", "fb"), self.arch.get("fourier_in", "all")
        self.method = method
        self.task_dim = task_dim(method, d)
        self.d, self.obs_dim, self.act_dim, self.heads = (self.arch[k] for k in ("d", "obs_dim", "act_dim", "heads"))
        # the observation-input arguments of B, and of F and the actor (without the features if B alone has them)
        obs_b = {k: self.arch[k] for k in ("obs_shift", "obs_scale", "obs_fourier") if k in self.arch}
        obs_fa = obs_b if fourier_in == "all" else {k: v for k, v in obs_b.items() if k != "obs_fourier"}
        self.forward_net = ForwardNet(
            obs_dim, act_dim, d, preprocessor_hidden, embed_dim, forward_hidden, heads, layer_norm, **obs_fa,
            task_dim=self.task_dim,
        )
        self.backward_net = BackwardNet(obs_dim, d, backward_hidden, layer_norm, **obs_b)
        self.actor = Actor(obs_dim, act_dim, d, preprocessor_hidden, embed_dim, actor_hidden, layer_norm, **obs_fa,
                           task_dim=self.task_dim)
        # λ(z_r, z_c, η) of CRL_FB, as wide as the embeddings (created last: FB's initial weights stay as they were)
        self.multiplier = (Multiplier(self.task_dim, preprocessor_hidden, self.arch["lambda_cap"])
                           if method == "crl-fb" else None)

    @classmethod
    def from_arch(cls, arch: dict) -> "FBModel":
        """Rebuild from the ``arch`` dict stored in a checkpoint."""
        return cls(**arch)

    # ------------------------------------------------------------------ LatentModel protocol
    def project(self, z: torch.Tensor) -> torch.Tensor:
        """√d · z / ‖z‖ (docs/design.md B1: project z_λ just before it enters F or the actor)."""
        return project_sphere(z, self.d)

    def backward(self, next_obs: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """B(s') of a batch, (N, d), norm √d per row; z_r = E_ρ[r B] uses it (eq. 6)."""
        return self.backward_net(next_obs)

    def policy(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Deterministic action π_z(s) = tanh actor mean, (N, act_dim); z projected, (d,) or (N, d)
        (CRL_FB: the task vector, (2d + 1,) or (N, 2d + 1))."""
        return self.actor(obs, self._rows(z, obs))

    def policy_for_states(self, obs: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """π(s, z) of many z blocks on the N states ``obs``: ``act((k·N, d) z rows)`` (see Actor.for_states)."""
        return self.actor.for_states(obs)

    def successor(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """F(s, a, z) averaged over the ensemble heads, (N, d); Q_r ≈ F·z_r (eq. 5/15)."""
        return self.forward_heads(obs, action, z).mean(0)

    def forward_heads(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """F(s, a, z) of every head, (H, N, d)."""
        return self.forward_net(obs, action, self._rows(z, obs))

    forward = forward_heads  # ``model(obs, action, z)`` gives the per-head F

    @staticmethod
    def _rows(z: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return z.expand(obs.shape[0], -1) if z.dim() == 1 else z
