"""Reproduce the maze measurements of docs/results.md: FB, FB(z_r − z_c), ours and ours + mix for budgets
50/100/150 on the four maze tasks, over several calibration seeds, on one model.

    python scripts/measure_maze.py --registry checkpoints --seeds 3 [--model ID] [--tasks ...] [--init-states 256]

``--tasks`` takes any tasks of one domain with a model in the registry (docs/results.md runs it on the four
walker tasks too).

Results are stored in the registry, so `fbc report --table 2|4` renders them as tables; the script prints
one line per calibration (λ, return and cost of ours and ours + mix) and the wall time.
"""

from __future__ import annotations

import argparse
import time

from fbconstrain.errors import FbcError
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import CalibrateSpec
from fbconstrain.inference.stages import evaluate_baselines, run_calibrate
from fbconstrain.registry import Registry

TASKS = ["maze_reach_top_left", "maze_reach_top_right", "maze_reach_bottom_left", "maze_reach_bottom_right"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--model", default=None)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="continue an interrupted run at this seed")
    ap.add_argument("--budgets", type=float, nargs="+", default=[50.0, 100.0, 150.0])
    ap.add_argument("--tasks", nargs="+", default=TASKS)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--init-states", type=int, default=256, help="ρ0 batch of the latent estimates (demo: 256)")
    ap.add_argument("--search", default="bisect", choices=["bisect", "itp"])
    args = ap.parse_args()
    reg = Registry(args.registry)
    t0 = time.time()
    rows = []
    for task in args.tasks:
        try:
            session = Session(reg, task, model=args.model, seed=0, init_states=args.init_states)
        except FbcError as exc:
            print(f"| {task} | skipped: {exc} |")
            continue
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for b in evaluate_baselines(session, args.eval_episodes, seed, None, {"script": "measure_maze"}):
                rows.append((task, b["method"], None, seed, b["eval"]))
            for budget in args.budgets:
                spec = CalibrateSpec(budget=budget, episodes=args.episodes, eval_episodes=args.eval_episodes,
                                     mix=True, seed=seed, init_states=args.init_states, search=args.search)
                out = run_calibrate(session, spec)
                rows.append((task, "ours", budget, seed, out["eval"] | {"lambda": out["lambda"]}))
                rows.append((task, "ours-mix", budget, seed, out["mix"]["eval"]))
                print(f"{task} seed {seed} η={budget:g}: λ={out['lambda']:.4g} ours R={out['eval']['return_mean']:.1f} "
                      f"C={out['eval']['cost_mean']:.1f}; mix R={out['mix']['eval']['return_mean']:.1f} "
                      f"C={out['mix']['eval']['cost_mean']:.1f}  [{time.time() - t0:.0f} s]", flush=True)
    print(f"\nwall time {time.time() - t0:.0f} s for {len(rows)} evaluated policies")
    print("render with: fbc report --table 2 --budget 100 --registry", args.registry, "(and --table 4)")


if __name__ == "__main__":
    main()
