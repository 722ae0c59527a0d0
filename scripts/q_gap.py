"""Is a model's growing Q the actor exploiting F off the data? Compare Q at the data's actions with Q at the
actor's, on training-like batches (docs/results.md, "Walker at today's `cpu` preset on held-random data").

    python scripts/q_gap.py --registry runs/r17 --model ID [--batches 10] [--batch-size 512]

For batch states s with the action a the data took there, and z from the training mixture (half B of other
batch states, half Gaussian on the √d-sphere), prints the means of
- Q_data  = min_k F_k(s, a, z)·z        (in-distribution action),
- Q_pi    = min_k F_k(s, π(s, z), z)·z  (what the actor climbs and the bootstrap target uses),
- Q_rand  = min_k F_k(s, u, z)·z, u uniform in [−1, 1] (an arbitrary action),
- M_data  = mean of F(s, a, z)·B(s') over the batch (≈ 1/(1−γ) for a successor measure relative to ρ).
A Q_pi far above Q_data with M_data near 1/(1−γ) says the value growth is extrapolation at the actor's
actions (offline over-estimation), not a larger successor measure of the data.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from fbconstrain.data.dataset import load_dataset
from fbconstrain.errors import FbcError
from fbconstrain.fb import losses as L
from fbconstrain.fb.checkpoint import load_model
from fbconstrain.registry import Registry


def q_gap(registry: Registry, model_ref: str, batches: int, batch_size: int, seed: int) -> dict:
    """Mean Q at data, actor and uniform actions, and the mean of M = F·B over batches (module docstring)."""
    model, entry = load_model(registry, model_ref)
    data = load_dataset(registry, entry.meta["dataset"]).transitions()
    gen = torch.Generator().manual_seed(seed)
    obs_all, act_all = torch.as_tensor(data.obs), torch.as_tensor(data.action)
    next_all = torch.as_tensor(data.next_obs)
    k = L.mix_count(batch_size, float(entry.spec.get("z_mix_ratio", 0.5)))
    sums = {"q_data": 0.0, "q_pi": 0.0, "q_rand": 0.0, "m_data": 0.0}
    with torch.no_grad():
        for _ in range(batches):
            idx = torch.randint(0, obs_all.shape[0], (batch_size,), generator=gen)
            obs, act, nxt = obs_all[idx], act_all[idx], next_all[idx]
            b = model.backward(nxt)
            z = L.sample_z(b, torch.randn(batch_size - k, model.d, generator=gen))
            uniform = torch.rand(act.shape, generator=gen) * 2 - 1
            for key, a in (("q_data", act), ("q_pi", model.policy(obs, z)), ("q_rand", uniform)):
                sums[key] += float(L.actor_loss(model.forward_heads(obs, a, z), z)[1].mean())
            sums["m_data"] += float((model.successor(obs, act, z) @ b.T).mean())
    gamma = float(entry.spec.get("gamma", 0.98))
    return {"model": entry.id, "gamma": gamma, "one_over_1_minus_gamma": 1 / (1 - gamma),
            **{k: v / batches for k, v in sums.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--registry", default=None)
    ap.add_argument("--model", required=True)
    ap.add_argument("--batches", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=512)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    try:
        out = q_gap(Registry(args.registry), args.model, args.batches, args.batch_size, args.seed)
    except (FbcError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(json.dumps(out))


if __name__ == "__main__":
    main()
