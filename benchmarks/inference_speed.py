"""Inference speed, measured side by side in one run (the machine is shared and noisy: compare ratios).

1. A full bisection (Algorithm 1, ε = 1e-3, Λ ≤ 100) on 1024 initial states with a paper-size FB model
   (Table 3 widths, walker dimensions, d = 50, randomly initialised — speed does not depend on training),
   at a threshold half-way between Ĉ(Λ) and Ĉ(0) so that the search really runs (Λ = the probe point of
   lowest Ĉ: an untrained Ĉ need not fall with λ); fp32 and bf16, bisection
   and ITP points (``--search itp``).
2. `calibrate` with 30 one-episode iterations on walker_run vs. 30,000 bare dm_control steps with random
   actions in the same process (the calibration's floor is its own 30,000 environment steps); and with 6
   iterations of 5 episodes, which run batched (one actor pass per step for the 5 episodes).

    python benchmarks/inference_speed.py [--preset paper|cpu] [--threads 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch

from fbconstrain.data.collect import CollectSpec, collect
from fbconstrain.envs import make_env
from fbconstrain.fb.spec import resolve_spec
from fbconstrain.fb.train import pretrain
from fbconstrain.inference.precision import with_precision
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import CalibrateSpec
from fbconstrain.inference.stages import run_calibrate
from fbconstrain.registry import Registry


def bare_steps(task: str, steps: int) -> float:
    env = make_env(task, 0)
    rng = np.random.default_rng(0)
    shape = env.action_spec().shape
    env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        ts = env.step(rng.uniform(-1, 1, shape))
        if ts.last():
            env.reset()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="paper", choices=["paper", "cpu"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--task", default="walker_run")
    ap.add_argument("--probe-points", type=int, default=8)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    reg = Registry(tempfile.mkdtemp(prefix="fbc-bench-"))
    collect(reg, CollectSpec(domain="walker", agent="random", episodes=2, seed=0, workers=1))
    spec = resolve_spec("walker", preset=args.preset, overrides={"steps": 1, "device": "cpu", "sample_rows": 2000})
    pretrain(reg, "walker", spec)  # one update: a model of the preset's size in the registry
    session = Session(reg, args.task, samples=2000, init_states=1024, seed=0, device="cpu", batch=1)
    fp32_model = session.model
    print(f"Algorithm 1 on 1024 initial states, {args.preset} size, {args.threads} threads, "
          f"probe grid of {args.probe_points} points + 0 and Λ in the first (batched) call:")

    # A real bracketed search to ε = 1e-3 for every variant: the untrained model's Ĉ need not fall with λ, so
    # Λ is the probe point of lowest Ĉ and the threshold lies half-way between Ĉ(Λ) and Ĉ(0).
    lams = np.concatenate([[0.0, 100.0], 100.0 / 4.0 ** np.arange(1, 9)])
    est = session.problem(CalibrateSpec(budget=100)).estimate(lams)
    low = int(np.argmin(est.cost[1:])) + 1
    lambda_max, threshold = float(lams[low]), 0.5 * float(est.cost[0] + est.cost[low])
    base = None
    for precision in ("fp32", "bf16"):
        session.model = with_precision(fp32_model, precision)
        for search in ("bisect", "itp"):
            problem = session.problem(CalibrateSpec(budget=100, search=search, probe_points=args.probe_points,
                                                    lambda_max=lambda_max))
            t0 = time.perf_counter()
            res = problem.bisect(threshold)
            dt = time.perf_counter() - t0
            base = base or dt
            print(f"{search:6s} {precision}: {dt:.2f} s  ({res.status}, {res.evaluations} latent evaluations in "
                  f"{res.rounds} rounds after the probe call, {dt / max(res.evaluations, 1) * 1e3:.0f} ms each; "
                  f"λ = {res.lam:.5f} of Λ = {lambda_max:g}; {base / dt:.2f}× the fp32 bisection; target < 1 s)")
    session.model = fp32_model

    t_bare = bare_steps(args.task, 30_000)
    print(f"\n30,000 bare dm_control steps of {args.task} with random actions: {t_bare:.1f} s")
    for search, precision, per_iter in (("bisect", "fp32", 1), ("itp", "fp32", 1), ("bisect", "fp32", 5)):
        session.model = with_precision(fp32_model, precision)
        t0 = time.perf_counter()
        run_calibrate(session, CalibrateSpec(budget=100, episodes=30, eval_episodes=1, search=search,
                                             episodes_per_iter=per_iter))
        t_cal = time.perf_counter() - t0
        print(f"calibrate --episodes 30 --episodes-per-iter {per_iter} --search {search} --precision {precision}: "
              f"{t_cal:.1f} s = {t_cal / t_bare:.2f}× the bare stepping (target ≤ 1.5×; includes 1 evaluation "
              "episode)")


if __name__ == "__main__":
    main()
