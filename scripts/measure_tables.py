"""Remake the measurements behind Tables 2 and 4: FB, FB(z_r − z_c), ours (and ours + mix) for several
budgets on every task of the given domains, over several calibration seeds, on each domain's newest model.

    python scripts/measure_tables.py --registry checkpoints --domains maze walker quadruped --seeds 3 \
        --budgets 100 50 150 --no-mix          # the shipped results (checkpoints/README.md)

``--tasks`` picks tasks instead of whole domains. Results are stored in the registry, so
`fbc report --table 2|4` renders them as tables; the script prints one line per calibration (λ, return and
cost of ours and, with mix, ours + mix) and the wall time. Seeds run outermost, so an interrupted run
leaves whole seeds behind (continue with ``--first-seed``).
"""

from __future__ import annotations

import argparse
import sys
import time

from pydantic import ValidationError

from fbconstrain.envs import all_tasks, get_domain, get_task
from fbconstrain.errors import FbcError, validation_message
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import COST_SHIFTS, DEFAULT_COST_SHIFT, CalibrateSpec
from fbconstrain.inference.stages import evaluate_baselines, run_calibrate
from fbconstrain.registry import Registry


def main() -> None:
    try:
        run()
    except (FbcError, ValidationError) as exc:  # bad input: one line, exit 2, like the CLI
        print(f"error: {validation_message(exc) if isinstance(exc, ValidationError) else exc}", file=sys.stderr)
        raise SystemExit(2) from None


def run() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--model", default=None)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="continue an interrupted run at this seed")
    ap.add_argument("--budgets", type=float, nargs="+", default=[50.0, 100.0, 150.0])
    ap.add_argument("--domains", nargs="+", default=["maze"])
    ap.add_argument("--tasks", nargs="+", default=None, help="these tasks instead of --domains")
    ap.add_argument("--no-mix", action="store_true", help="skip ours + mix (not in Tables 2 and 4)")
    ap.add_argument("--no-baselines", action="store_true", help="skip FB and FB(z_r − z_c) (already stored)")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--init-states", type=int, default=256, help="ρ0 batch of the latent estimates (demo: 256)")
    ap.add_argument("--search", default="bisect", choices=["bisect", "itp"])
    ap.add_argument("--speed-limit", type=float, default=None, help="v_max in m/s (default: the domain's)")
    ap.add_argument("--cost-shift", default=DEFAULT_COST_SHIFT, choices=COST_SHIFTS)
    args = ap.parse_args()
    reg = Registry(args.registry)
    tasks = ([get_task(t).name for t in args.tasks] if args.tasks
             else [t.name for t in all_tasks() if t.domain in {get_domain(d).name for d in args.domains}])
    for budget in args.budgets:  # every spec is valid before any episode runs
        CalibrateSpec(budget=budget, episodes=args.episodes, eval_episodes=args.eval_episodes,
                      init_states=args.init_states, search=args.search)
    t0 = time.time()
    rows = []
    sessions: dict[str, Session | None] = {}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for task in tasks:
            if task not in sessions:
                try:
                    sessions[task] = Session(reg, task, model=args.model, seed=0, init_states=args.init_states,
                                             speed_limit=args.speed_limit, cost_shift=args.cost_shift)
                except FbcError as exc:
                    print(f"| {task} | skipped: {exc} |")  # e.g. a domain without a model yet
                    sessions[task] = None
            session = sessions[task]
            if session is None:
                continue
            if not args.no_baselines:
                for b in evaluate_baselines(session, args.eval_episodes, seed, None, {"script": "measure_tables"}):
                    rows.append((task, b["method"], None, seed, b["eval"]))
            for budget in args.budgets:
                spec = CalibrateSpec(budget=budget, episodes=args.episodes, eval_episodes=args.eval_episodes,
                                     mix=not args.no_mix, seed=seed, init_states=args.init_states, search=args.search)
                out = run_calibrate(session, spec)
                rows.append((task, "ours", budget, seed, out["eval"] | {"lambda": out["lambda"]}))
                line = (f"{task} seed {seed} η={budget:g}: λ={out['lambda']:.4g} "
                        f"ours R={out['eval']['return_mean']:.1f} C={out['eval']['cost_mean']:.1f}")
                if "mix" in out:
                    rows.append((task, "ours-mix", budget, seed, out["mix"]["eval"]))
                    line += f"; mix R={out['mix']['eval']['return_mean']:.1f} C={out['mix']['eval']['cost_mean']:.1f}"
                print(f"{line}  [{time.time() - t0:.0f} s]", flush=True)
    print(f"\nwall time {time.time() - t0:.0f} s for {len(rows)} evaluated policies")
    print("render with: fbc report --table 2 --budget 100 --registry", args.registry, "(and --table 4)")


if __name__ == "__main__":
    main()
