"""Task embeddings z_r = E_ρ[r B(s')] and z_c = E_ρ[c B(s')] (paper eq. 6, docs/design.md B1).

The expectation over the data distribution ρ is the sample mean over reward/cost-labelled next-states of
the pretraining data. B runs in batches (chunks of ``batch_size`` rows) on the model's device; the
weighted sum Σ_i label_i · B(s'_i) is one matrix product per chunk, accumulated in float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from fbconstrain.errors import DataError, SpecError
from fbconstrain.inference.model import LatentModel
from fbconstrain.progress import ProgressFn



def model_device(model: Any) -> torch.device:
    """The device a model's tensors live on: ``model.device`` if present, else its first parameter's, else CPU."""
    dev = getattr(model, "device", None)
    if dev is not None:
        return torch.device(dev)
    params = getattr(model, "parameters", None)
    if callable(params):
        for p in params():
            return p.device
    return torch.device("cpu")


def model_dtype(model: Any) -> Optional[torch.dtype]:
    """The floating dtype of a model's parameters (observations are cast to it), or None when it has none."""
    params = getattr(model, "parameters", None)
    if callable(params):
        for p in params():
            if p.is_floating_point():
                return p.dtype
    return None


def as_tensor(x: Any, device: torch.device, dtype: Optional[torch.dtype] = None) -> torch.Tensor:
    """Move an array-like to ``device`` (keeping a tensor's dtype unless ``dtype`` is given)."""
    if isinstance(x, torch.Tensor):
        return x.to(device=device, dtype=dtype or x.dtype)
    arr = np.asarray(x)
    t = torch.as_tensor(arr, device=device)
    if dtype is not None:
        t = t.to(dtype)
    elif t.dtype == torch.float64 and arr.dtype != np.float64:
        t = t.float()
    return t


@dataclass
class Embedding:
    """Raw (unprojected) reward and cost embeddings, the constant's embedding E_ρ[B], norms and sample count.

    ``z_one`` = E_ρ[1·B] is what a constant shift of a label adds to its embedding: the shifted cost c − k
    has embedding z_c − k·z_one (docs/inference.md, "The constant component of z_c").
    """

    z_r: torch.Tensor
    z_c: torch.Tensor
    count: int
    z_one: Optional[torch.Tensor] = None

    @property
    def norm_r(self) -> float:
        return float(torch.linalg.vector_norm(self.z_r.double()))

    @property
    def norm_c(self) -> float:
        return float(torch.linalg.vector_norm(self.z_c.double()))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view (vectors as lists)."""
        return {
            "z_r": self.z_r.detach().cpu().double().tolist(),
            "z_c": self.z_c.detach().cpu().double().tolist(),
            "norm_r": self.norm_r,
            "norm_c": self.norm_c,
            "count": self.count,
        }


def embed_labels(
    model: LatentModel,
    next_obs: Any,
    labels: Any,
    *,
    batch_size: int = 8192,
    progress: Optional[ProgressFn] = None,
) -> torch.Tensor:
    """z_k = (1/N) Σ_i labels[i, k] · B(s'_i) for K label columns at once (eq. 6); returns (K, d), or (d,) for 1-D labels."""
    if batch_size < 1:
        raise SpecError(f"batch_size must be ≥ 1, got {batch_size}")
    device = model_device(model)
    obs = as_tensor(next_obs, device, model_dtype(model))
    lab = as_tensor(labels, device)
    squeeze = lab.ndim == 1
    if squeeze:
        lab = lab[:, None]
    if obs.ndim != 2 or lab.ndim != 2:
        raise DataError(f"next_obs must be (N, obs_dim) and labels (N,) or (N, K); got {tuple(obs.shape)}, {tuple(lab.shape)}")
    n = obs.shape[0]
    if n == 0:
        raise DataError("no labelled samples to embed (N = 0)")
    if lab.shape[0] != n:
        raise DataError(f"{n} next-states but {lab.shape[0]} labels")
    if not bool(torch.isfinite(lab).all()):
        raise DataError("reward/cost labels contain NaN or inf")
    total: Optional[torch.Tensor] = None
    with torch.no_grad():
        for start in range(0, n, batch_size):
            b = model.backward(obs[start : start + batch_size])
            if b.ndim != 2 or b.shape[0] != min(batch_size, n - start):
                raise DataError(f"model.backward returned shape {tuple(b.shape)}")
            part = lab[start : start + batch_size].to(torch.float64).T @ b.to(torch.float64)
            total = part if total is None else total + part
            if progress is not None:
                progress(min(start + batch_size, n), n, {})
    assert total is not None
    z = (total / n).to(b.dtype)
    if not bool(torch.isfinite(z).all()):
        raise DataError("embedding is not finite (B produced NaN/inf)")
    return z[0] if squeeze else z


def embed(
    model: LatentModel,
    next_obs: Any,
    rewards: Any,
    costs: Any,
    *,
    batch_size: int = 8192,
    progress: Optional[ProgressFn] = None,
) -> Embedding:
    """Reward, cost and constant embeddings from one pass of B over the labelled next-states (eq. 6)."""
    r = as_tensor(rewards, torch.device("cpu")).reshape(-1)
    c = as_tensor(costs, torch.device("cpu")).reshape(-1)
    if r.shape != c.shape:
        raise DataError(f"{r.shape[0]} rewards but {c.shape[0]} costs")
    dtype = torch.float64 if (r.dtype == torch.float64 or c.dtype == torch.float64) else torch.float32
    labels = torch.stack([r.to(dtype), c.to(dtype), torch.ones_like(r, dtype=dtype)], dim=1)
    z = embed_labels(model, next_obs, labels, batch_size=batch_size, progress=progress)
    emb = Embedding(z_r=z[0], z_c=z[1], count=int(labels.shape[0]), z_one=z[2])
    if not math.isfinite(emb.norm_r) or not math.isfinite(emb.norm_c):
        raise DataError("embedding norm is not finite")
    return emb
