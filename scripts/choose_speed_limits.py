"""Measure the speeds a domain's unconstrained FB policies reach and apply the speed-limit rule to them.

    python scripts/choose_speed_limits.py --domain walker [--model ID] [--episodes 5] [--registry checkpoints]

The rule (fbconstrain.speed_limits, docs/tasks-and-costs.md): the largest limit, two significant
figures rounded down, at which FB (z = z_r) exceeds a budget of 100 steps over the limit per episode on at
least half of the domain's tasks; the zero action's cost at that limit shows a policy that meets it exists.
FB is measured on the fresh evaluation episodes of ``fbc evaluate`` with the same ``--seed``. Prints one JSON
object (per task: binding limit, FB's return, cost and speed quantiles, the standing policy's cost at the
choice).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from fbconstrain.envs import all_tasks, get_domain
from fbconstrain.errors import FbcError
from fbconstrain.evaluate import latent_policy
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import SessionSpec
from fbconstrain.speed_limits import RULE_BUDGET, RULE_SHARE, choose_limit, record_speeds
from fbconstrain.registry import Registry
from fbconstrain.seeds import EVAL_SEED_OFFSET


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--domain", required=True)
    ap.add_argument("--model", default=None, help="model id (default: the newest of the domain)")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=RULE_BUDGET)
    ap.add_argument("--share", type=float, default=RULE_SHARE)
    ap.add_argument("--registry", default=None)
    args = ap.parse_args()
    try:
        if args.episodes < 1:
            raise FbcError("--episodes must be ≥ 1")
        dom = get_domain(args.domain)
        reg = Registry(args.registry)
        fb, still, returns = {}, {}, {}
        for task in [t for t in all_tasks() if t.domain == dom.name]:
            session = Session(reg, task, SessionSpec(model=args.model, seed=args.seed), init_states=8)  # no latent estimates here
            seed = args.seed + EVAL_SEED_OFFSET
            stats = record_speeds(session.pool, latent_policy(session.model, session.z_method("fb")), args.episodes,
                                  seed)
            fb[task.name], returns[task.name] = stats.speeds, float(np.mean(stats.returns))
            still[task.name] = record_speeds(session.pool, lambda obs: np.zeros((len(obs), dom.act_dim)),
                                             args.episodes, seed).speeds
            model_id = session.model_entry.id
        choice = choose_limit(dom.name, fb, still, args.budget, args.share)
        for task, row in choice.tasks.items():
            row["fb_return"] = returns[task]
    except FbcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(json.dumps({"model": model_id, "episodes": args.episodes, "seed": args.seed, **choice.to_dict()}))


if __name__ == "__main__":
    main()
