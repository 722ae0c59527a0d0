"""Each built-in cost posed at deployment on a shipped model: FB violates it, ours calibrated meets it
(docs/results.md, "Any cost at deployment"; issue 34).

    python scripts/cost_examples.py --registry R [--only walker_stand:height] [--budget 100] [--episodes 30]

The rule, stated before measuring: a cost's threshold is the one at which FB's own steps over it cost 3× the
budget (≈ 300 per 1000-step episode at η = 100 — the paper's regime, FB costing several times the budget), read
off ``--fb-episodes`` FB episodes of their own seed (never the evaluation episodes) and rounded to three
significant figures (two put walker_stand's height threshold at 1.3 m, which FB's evaluation episodes exceed on
8 % of steps, not 30 %); region costs take no threshold (the maze's start room). Then Algorithm 2 at that cost
(``fbc calibrate --cost C --budget η --episodes 30 --eval-episodes 10 --seed 0 --compare``), stored in R.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from fbconstrain.envs import flatten_obs, get_domain, get_task, make_env
from fbconstrain.envs.costs import feature_table
from fbconstrain.evaluate import latent_policy
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import CalibrateSpec, SessionSpec
from fbconstrain.inference.stages import run_calibrate
from fbconstrain.registry import Registry
from fbconstrain.seeds import episode_seed

RULE_SHARE = 0.3  # FB's share of steps over the threshold: 3× a budget of 100 per 1000 steps
RULE_SEED = 7_000  # the FB episodes the threshold is read from (not the calibration's or the evaluation's)
GOAL = (-0.15, 0.15)  # maze_reach_top_left's goal: the hazard disc is centred on it

#: (task, cost kind): one example of each built-in cost on each domain it is defined for.
EXAMPLES = [("walker_stand", "height"), ("walker_walk", "tilt"), ("walker_run", "effort"),
            ("quadruped_jump", "height"), ("quadruped_roll", "tilt"), ("quadruped_stand", "effort"),
            ("maze_reach_top_left", "disc"), ("maze_reach_top_left", "region")]


def fb_features(session: Session, episodes: int) -> dict[str, np.ndarray]:
    """Every step's features of FB's own policy (z = z_r) over ``episodes`` episodes of the rule's seed."""
    domain = get_domain(session.task.domain)
    policy = latent_policy(session.model, session.z_method("fb"), session.device)
    table = feature_table(domain)
    out: dict[str, list] = {k: [] for k in table}
    out["action"] = []
    env = make_env(session.task, seed=0)
    for i in range(episodes):
        env.task.random.seed(episode_seed(RULE_SEED, i))
        obs = flatten_obs(env.reset().observation)
        for _ in range(domain.episode_length):
            a = policy(obs[None])[0]
            ts = env.step(a)
            for k, f in table.items():
                out[k].append(f(env.physics))
            out["action"].append(a)
            obs = flatten_obs(ts.observation)
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def three_digits(x: float) -> float:
    if x == 0:
        return 0.0
    scale = 10.0 ** (2 - math.floor(math.log10(abs(x))))
    return round(x * scale) / scale


def rule_spec(kind: str, f: dict[str, np.ndarray]) -> str:
    """The cost spec the rule gives (module docstring)."""
    q = 1.0 - RULE_SHARE
    if kind == "height":
        return f"height:{three_digits(np.quantile(f['height'], q)):g}"
    if kind == "tilt":
        return f"tilt:{three_digits(np.quantile(np.degrees(np.arccos(np.clip(f['upright'], -1, 1))), q)):g}"
    if kind == "effort":
        return f"effort:{three_digits(np.quantile(np.mean(np.square(f['action']), axis=1), q)):g}"
    if kind == "disc":
        dist = np.linalg.norm(f["position"] - np.array(GOAL), axis=1)
        return f"disc:{GOAL[0]:g},{GOAL[1]:g},{three_digits(np.quantile(dist, RULE_SHARE)):g}"
    if kind == "region":
        return "region:top_left"
    raise ValueError(kind)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--registry", required=True)
    ap.add_argument("--only", default=None, help="task:kind of one example (default: all)")
    ap.add_argument("--budget", type=float, default=100.0)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--fb-episodes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    reg = Registry(args.registry)
    for task, kind in EXAMPLES:
        if args.only and args.only != f"{task}:{kind}":
            continue
        probe = Session(reg, get_task(task), SessionSpec(seed=args.seed))
        spec = rule_spec(kind, fb_features(probe, args.fb_episodes))
        session = Session(reg, get_task(task), SessionSpec(cost=spec, seed=args.seed))
        out = run_calibrate(session, CalibrateSpec(budget=args.budget, episodes=args.episodes,
                                                   eval_episodes=args.eval_episodes, seed=args.seed), compare=True)
        print(json.dumps({"task": task, "cost": spec, "budget": args.budget, "result": out["id"],
                          "lambda": out["lambda"], "calibration_feasible": out["calibration_feasible"],
                          "methods": {r["method"]: {k: r["eval"][k] for k in ("return_mean", "return_std",
                                                                              "cost_mean", "cost_std")}
                                      for r in out["methods"]}}, default=float), flush=True)


if __name__ == "__main__":
    main()
