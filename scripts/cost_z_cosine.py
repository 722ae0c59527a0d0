"""How far CRL_FB's training cost embeddings are from the ones it is deployed with (docs/results.md, issue 32).

    python scripts/cost_z_cosine.py --registry R --model M [--batches 20] [--limits 0.25,1,2]

With the model's own B on batches of its reward-inference sample, draws the training z_c of both ``--cost-z``
draws (mixture: FB's z mixture; family: the velocity indicator's E[c B] at a drawn limit, the share of rows the
draw replaces) and prints their cosine with the deployed z_c = E_ρ[c B] of the velocity cost at the given
multiples of the domain's default limit (eq. 6 over the whole sample, as ``fbc embed``) and with E_ρ[B].
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from fbconstrain.envs import get_domain
from fbconstrain.envs.cost import indicator_cost
from fbconstrain.fb.checkpoint import load_model, read_sample
from fbconstrain.fb.conditioning import ConstrainedConditioning
from fbconstrain.fb.datasets import relative_speeds
from fbconstrain.fb.spec import make_spec, stored_values
from fbconstrain.inference.embed import embed_labels
from fbconstrain.registry import Registry


class _Rows:
    def __init__(self, next_physics: np.ndarray):
        self.next_physics = next_physics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--registry", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--batches", type=int, default=20)
    ap.add_argument("--limits", default="0.25,0.5,1,2", help="multiples of the domain's default speed limit")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    reg = Registry(args.registry)
    entry = reg.resolve(args.model, "model")
    model, _ = load_model(reg, args.model)
    spec = make_spec(stored_values(entry.spec))
    dom = get_domain(entry.domain)
    next_obs, _, physics = read_sample(reg, entry)
    rel = relative_speeds(dom.short, _Rows(physics))
    deployed = {m: embed_labels(model, next_obs, indicator_cost(rel, m)).double()
                for m in (float(x) for x in args.limits.split(","))}
    mean_b = embed_labels(model, next_obs, np.ones(len(next_obs))).double()
    gen = torch.Generator().manual_seed(args.seed)
    n = spec.batch_size
    k = round(n * spec.z_mix_ratio)
    draws = {"mixture": ConstrainedConditioning(model.d, k, spec.gamma, torch.device("cpu")),
             "family": ConstrainedConditioning(model.d, k, spec.gamma, torch.device("cpu"), family=True,
                                               share=spec.cost_z_share)}
    z_cs: dict[str, list[torch.Tensor]] = {name: [] for name in draws}
    for _ in range(args.batches):
        idx = torch.randint(0, len(next_obs), (n,), generator=gen)
        with torch.no_grad():
            b = model.backward(torch.as_tensor(next_obs[idx.numpy()], dtype=torch.float32))
        speed = torch.as_tensor(rel[idx.numpy()], dtype=torch.float32)
        for name, cond in draws.items():
            d = cond.draw(gen, n)
            task = cond.task(b, (*d, speed) if cond.family else d)
            _, z_c, _ = cond.split(task)
            if cond.family:  # the rows the draw replaced: those whose z_c is no longer the mixture's
                mix = ConstrainedConditioning(model.d, k, spec.gamma, torch.device("cpu")).task(b, d[:3])
                z_c = z_c[(z_c != mix[:, model.d:2 * model.d]).any(dim=1)]
            z_cs[name].append(z_c.double())
    print(f"model {entry.id} ({entry.domain}); {args.batches} batches of {n}; cosine of training z_c with:")
    print("draw | rows | " + " | ".join(f"z_c at {m:g}× limit: mean / p95 / max" for m in deployed)
          + " | E_ρ[B]: mean / max")
    for name, parts in z_cs.items():
        z = torch.cat(parts)
        cells = []
        for ref in list(deployed.values()) + [mean_b]:
            cos = torch.nn.functional.cosine_similarity(z, ref[None, :].expand_as(z), dim=1).numpy()
            cells.append(f"{cos.mean():.2f} / {np.quantile(cos, 0.95):.2f} / {cos.max():.2f}")
        cells[-1] = " / ".join(cells[-1].split(" / ")[::2])
        print(f"{name} | {len(z)} | " + " | ".join(cells))
    print("deployed z_c with E_ρ[B]: " + ", ".join(
        f"{m:g}×: {float(torch.nn.functional.cosine_similarity(v, mean_b, dim=0)):.3f}" for m, v in deployed.items()))


if __name__ == "__main__":
    main()
