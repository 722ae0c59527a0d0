"""How many rows of reward-inference sample a release needs: z_r and z_c (eq. 6) from seeded subsets of N rows
against the embedding from every row the model's data offers, per task of the model's domain.

    python scripts/sample_rows.py --model fb-walker-cpu-v1 --registry checkpoints --rows 5000 10000 20000

Prints one JSON object: per task and N, the mean and smallest cosine similarity of z_r^N and z_c^N with the
full-sample embeddings over ``--repeats`` subsets, and the bytes per stored row (docs/pretraining.md,
``fbc registry cp --slim --sample-rows``).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from fbconstrain.envs import all_tasks
from fbconstrain.envs.relabel import Relabeller
from fbconstrain.errors import FbcError
from fbconstrain.fb.checkpoint import load_model
from fbconstrain.inference.embed import embed
from fbconstrain.inference.samples import model_transitions
from fbconstrain.registry import Registry


def _cos(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a.double(), b.double(), dim=0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--rows", type=int, nargs="+", default=[5000, 10000, 20000])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--speed-limit", type=float, default=None, help="v_max in m/s (default: the domain's)")
    args = ap.parse_args()
    try:
        if min(args.rows) < 1 or args.repeats < 1:
            raise FbcError("--rows and --repeats must be ≥ 1")
        reg = Registry(args.registry)
        entry = reg.resolve(args.model, "model")
        model, _ = load_model(reg, entry.id)
        next_obs, action, physics, source = model_transitions(reg, entry)
        out: dict = {"model": entry.id, "source": source, "rows_available": len(next_obs),
                     "bytes_per_row": int(next_obs[0].nbytes + action[0].nbytes + physics[0].nbytes), "tasks": {}}
        obs32 = next_obs.astype(np.float32)
        for task in [t.name for t in all_tasks() if t.domain == entry.domain]:
            rewards, costs = Relabeller(task, args.speed_limit).reward_cost(physics, action)
            full = embed(model, obs32, rewards, costs)
            row = {}
            for n in args.rows:
                if n >= len(next_obs):
                    continue
                cr, cc = [], []
                for rep in range(args.repeats):
                    idx = np.sort(np.random.default_rng(rep).choice(len(next_obs), size=n, replace=False))
                    sub = embed(model, obs32[idx], rewards[idx], costs[idx])
                    cr.append(_cos(sub.z_r, full.z_r))
                    cc.append(_cos(sub.z_c, full.z_c))
                row[str(n)] = {"cos_r_mean": float(np.mean(cr)), "cos_r_min": float(np.min(cr)),
                               "cos_c_mean": float(np.mean(cc)), "cos_c_min": float(np.min(cc))}
            out["tasks"][task] = row
    except FbcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(json.dumps(out))


if __name__ == "__main__":
    main()
