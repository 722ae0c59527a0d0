"""Inference precision: float64 by default (the same numbers on every machine), float32, or bfloat16 autocast.

``fp64`` (default) runs the actor and F on a float64 copy of the float32 weights. A float32 matrix product's
rounding depends on the kernel the CPU picks (AVX2, AVX-512, AMX; thread count; batch size), and a walker or
quadruped rollout is chaotic, so one last-bit difference in an action changes the whole episode: the same seed
gave other episodes on another machine (docs/results.md, "Same seed, same numbers"). In float64 those kernel
differences are ~1e-16 relative, far below the float32 rounding every action goes through on its way to the
physics (ExORL's float32 action spec, envs/actions.py), so the actions — and episodes — agree bit for bit
across machines except with a probability of order 1e-8 per action value.

``bf16`` (reduced precision):

At paper size a latent evaluation (Algorithm 1) is one actor and one F pass over 1024 initial states per λ,
about 26 GFLOP, so fp32 bisection on 2 CPU cores is compute-bound (docs/inference.md §9). With AMX/AVX-512-BF16
the same matmuls run several times faster in bfloat16. Weights stay fp32 and every value the search reads
(F, hence Ĉ_latent and R̂_latent) is returned as fp32; only the matmul inputs are rounded (≈ 3 significant
digits), so Ĉ_latent moves by about that relative amount — and where Ĉ is nearly flat in λ the crossing can
move much more (docs/inference.md §9).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from fbconstrain.inference.spec import PRECISIONS


class AutocastModel(nn.Module):
    """A LatentModel whose ``policy`` and ``successor`` run under bf16 autocast and return float32."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.inner = model
        self.d = model.d
        self.act_dim = model.act_dim
        self.obs_dim = model.obs_dim
        self._device_type = next(model.parameters()).device.type

    def _autocast(self):
        return torch.autocast(self._device_type, dtype=torch.bfloat16)

    def project(self, z: torch.Tensor) -> torch.Tensor:
        return self.inner.project(z)

    def backward(self, next_obs: torch.Tensor) -> torch.Tensor:
        """B stays fp32: z_r = E_ρ[r B] is an average of many small terms (eq. 6)."""
        return self.inner.backward(next_obs)

    def policy(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        with self._autocast():
            return self.inner.policy(obs, z).float()

    def successor(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        with self._autocast():
            return self.inner.successor(obs, action, z).float()


def with_precision(model: nn.Module, precision: str) -> nn.Module:
    """``fp64``: a float64 copy of the model; ``fp32``: the model as is; ``bf16``: wrapped in :class:`AutocastModel`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}")
    if precision == "fp64":
        return copy.deepcopy(model).double()
    return AutocastModel(model) if precision == "bf16" else model
