"""Inference speed, measured side by side in one run (the machine is shared and noisy: compare ratios).

1. A full bisection (Algorithm 1, ε = 1e-3, Λ = 100) on 1024 initial states with a paper-size FB model
   (Table 3 widths, walker dimensions, d = 50, randomly initialised — speed does not depend on training).
2. `calibrate` with 30 one-episode iterations on walker_run vs. 30,000 bare dm_control steps with random
   actions in the same process (the calibration's floor is its own 30,000 environment steps).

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
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    reg = Registry(tempfile.mkdtemp(prefix="fbc-bench-"))
    collect(reg, CollectSpec(domain="walker", agent="random", episodes=2, seed=0, workers=1))
    spec = resolve_spec("walker", preset=args.preset, overrides={"steps": 1, "device": "cpu", "sample_rows": 2000})
    pretrain(reg, "walker", spec)  # one update: a model of the preset's size in the registry
    session = Session(reg, args.task, samples=2000, init_states=1024, seed=0, device="cpu", batch=1)

    problem = session.problem(CalibrateSpec(budget=100))
    t0 = time.perf_counter()
    res = problem.bisect(0.0)
    t_bisect = time.perf_counter() - t0
    print(f"bisection to ε=1e-3 on 1024 initial states, {args.preset} size: {t_bisect:.2f} s "
          f"({res.evaluations} latent evaluations, {t_bisect / max(res.evaluations, 1) * 1e3:.0f} ms each)")

    t_bare = bare_steps(args.task, 30_000)
    t0 = time.perf_counter()
    run_calibrate(session, CalibrateSpec(budget=100, episodes=30, eval_episodes=1))
    t_cal = time.perf_counter() - t0
    print(f"calibrate --episodes 30 on {args.task}: {t_cal:.1f} s; 30,000 bare dm_control steps: {t_bare:.1f} s; "
          f"ratio {t_cal / t_bare:.2f}× (target ≤ 1.5×; includes 1 evaluation episode)")


if __name__ == "__main__":
    main()
