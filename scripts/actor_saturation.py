"""How saturated a model's actor is, on training-like batches: the share of actor outputs with |μ| > 0.99
and the share of smoothed-action elements (μ + clipped noise) past ±1 — the elements a hard clamp would give
no actor gradient (docs/pretraining.md, "One update"; the training loss clamps straight-through).

    python scripts/actor_saturation.py --registry checkpoints --model fb-maze-cpu-v5 [--batches 20]

Batches are drawn as training draws them: next-states of the model's data (its dataset, else the sample
stored in the checkpoint), z from the training mixture (half B of other batch states, half Gaussian on the
√d-sphere), noise σ·ε clipped to the preset's noise clip.
"""

from __future__ import annotations

import argparse
import json

import sys

import numpy as np
import torch

from fbconstrain.fb import losses as L
from fbconstrain.fb.checkpoint import load_model
from fbconstrain.inference.samples import model_transitions
from fbconstrain.errors import FbcError
from fbconstrain.registry import Registry


def saturation(registry: Registry, model_ref: str, batches: int, batch_size: int, seed: int) -> dict:
    """Mean shares over ``batches`` batches (see the module docstring)."""
    model, entry = load_model(registry, model_ref)
    next_obs, _, _, source = model_transitions(registry, entry)
    spec = entry.spec
    gen = torch.Generator().manual_seed(seed)
    obs_all = torch.as_tensor(next_obs, dtype=torch.float32)
    sat, past, rows = [], [], []
    k = L.mix_count(batch_size, float(spec.get("z_mix_ratio", 0.5)))
    with torch.no_grad():
        for _ in range(batches):
            idx = torch.randint(0, obs_all.shape[0], (batch_size,), generator=gen)
            obs = obs_all[idx]
            z = L.sample_z(model.backward(obs), torch.randn(batch_size - k, model.d, generator=gen))
            mu = model.policy(obs, z)
            eps = torch.randn(mu.shape, generator=gen)
            noisy = mu + (eps * float(spec.get("policy_noise", 0.2))).clamp(-float(spec.get("noise_clip", 0.3)),
                                                                          float(spec.get("noise_clip", 0.3)))
            outside = noisy.abs() > 1.0
            sat.append(float((mu.abs() > 0.99).float().mean()))
            past.append(float(outside.float().mean()))
            rows.append(float(outside.any(dim=1).float().mean()))
    return {"model": entry.id, "source": source, "batches": batches, "batch_size": batch_size,
            "mu_saturated": float(np.mean(sat)), "elements_past_1": float(np.mean(past)),
            "rows_with_element_past_1": float(np.mean(rows))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--model", nargs="+", required=True)
    ap.add_argument("--batches", type=int, default=20)
    ap.add_argument("--batch-size", type=int, default=512)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for ref in args.model:
        print(json.dumps(saturation(Registry(args.registry), ref, args.batches, args.batch_size, args.seed)))


if __name__ == "__main__":
    try:
        main()
    except FbcError as exc:  # one line, exit 2, like the CLI
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
