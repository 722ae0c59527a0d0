"""π_z(s) = argmax_a F(s, a, z)ᵀ z (paper eq. 5) by search over a grid of actions, for low-dim action spaces.

The trained actor is an amortised approximation of that argmax. On our 2-CPU maze models the actor can
saturate (tanh at ±1 whatever z) while F still ranks actions correctly; evaluating eq. 5 directly on a grid
(plus the actor's own action as a candidate) then recovers the policy the representation encodes. The grid
has ``points``^act_dim candidates, so this is meant for act_dim ≤ 2 (the maze). The default everywhere is
the actor (the paper's evaluation policy); docs/results.md ("History") compares the two on a maze model.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn

from fbconstrain.inference.spec import POLICIES
MAX_GRID_DIM = 2


class GridArgmaxPolicy(nn.Module):
    """A LatentModel whose ``policy`` is the eq. 5 argmax over a fixed action grid and the actor's action."""

    def __init__(self, model: nn.Module, points: int = 5):
        super().__init__()
        self.inner = model
        self.d = model.d
        act_dim = int(model.act_dim)
        axis = torch.linspace(-1.0, 1.0, int(points))
        grid = torch.tensor(list(itertools.product(axis.tolist(), repeat=act_dim)), dtype=torch.float32)
        self.register_buffer("grid", grid.to(next(model.parameters()).device))

    def project(self, z: torch.Tensor) -> torch.Tensor:
        return self.inner.project(z)

    def backward(self, next_obs: torch.Tensor) -> torch.Tensor:
        return self.inner.backward(next_obs)

    def successor(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.inner.successor(obs, action, z)

    @torch.no_grad()
    def policy(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """argmax over candidates a of F(s, a, z)ᵀ z for each row (z projected, (d,) or (N, d))."""
        n = obs.shape[0]
        zz = z.expand(n, -1) if z.dim() == 1 or z.shape[0] == 1 else z
        cands = torch.cat([self.grid.expand(n, -1, -1), self.inner.policy(obs, zz)[:, None, :]], dim=1)
        k = cands.shape[1]
        o = obs.repeat_interleave(k, 0)
        q = (self.inner.successor(o, cands.reshape(n * k, -1), zz.repeat_interleave(k, 0))
             * zz.repeat_interleave(k, 0)).sum(-1).reshape(n, k)
        return cands[torch.arange(n, device=obs.device), q.argmax(1)]


def with_policy(model: nn.Module, policy: str) -> nn.Module:
    """``actor``: the model as is; ``argmax``: eq. 5 on a grid; ``auto``: argmax when act_dim ≤ 2, else actor."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}")
    use_grid = policy == "argmax" or (policy == "auto" and int(model.act_dim) <= MAX_GRID_DIM)
    return GridArgmaxPolicy(model) if use_grid else model
