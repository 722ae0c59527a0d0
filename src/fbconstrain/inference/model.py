"""The interface constrained inference needs from a pretrained FB model (neural or exact tabular).

Both the neural :class:`fbconstrain.fb.model.FBModel` and the exact tabular model of the test suite
implement it, so bisection and calibration run the same code on both.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch


@runtime_checkable
class LatentModel(Protocol):
    """A forward-backward representation with its z-conditioned policy."""

    d: int

    def project(self, z: torch.Tensor) -> torch.Tensor:
        """Map a raw task vector (..., d) to the policy's input space (√d-sphere for neural FB; docs/design.md B1)."""

    def backward(self, next_obs: torch.Tensor) -> torch.Tensor:
        """B(s') for a batch of states, shape (N, d); z = E_ρ[r B] uses it (eq. 6)."""

    def policy(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Deterministic action π_z(s) for a batch (N, act_dim); z is already projected, shape (d,) or (N, d)."""

    def successor(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """F(s, a, z) averaged over the ensemble heads, shape (N, d); z already projected."""
