"""Wall time of one `fbc sweep` grid on 1 local worker, W local workers and the Ray backend with W CPUs,
side by side in one run (issue 19).

Each run is the whole command from process start (`fbc sweep ...` as a subprocess) on a fresh copy of the
model and its embeddings, so no cell is skipped. The default grid is 24 cells on the shipped maze model: the
four maze tasks × (FB, FB(z_r − z_c), ours at η = 100) × seeds 0–1, with short calibrations. Prints one line
per backend with its wall time and speed-up over 1 worker, and the ceiling: W bare dm_control stepping
processes at once against one (a 2-core VM shared with other jobs does not give 2×).

Usage: python benchmarks/sweep_scaling.py [--registry checkpoints] [--workers 2] [--episodes 6]
       [--eval-episodes 4] [--json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TASKS = "maze_reach_top_left,maze_reach_top_right,maze_reach_bottom_left,maze_reach_bottom_right"


def fresh_registry(source: Path, model: str, dest: Path) -> None:
    """A registry holding only ``model`` and its embeddings (copied files: nothing stored to skip)."""
    from fbconstrain.registry import Registry

    reg = Registry(source)
    (dest / "models").mkdir(parents=True)
    (dest / "embeddings").mkdir()
    shutil.copy2(reg.resolve(model, "model").path, dest / "models")
    for e in reg.list("embedding"):
        if e.meta.get("model") == model or model in e.inputs:
            shutil.copy2(e.path, dest / "embeddings")


def timed_sweep(root: Path, args: list[str]) -> tuple[float, dict]:
    env = {**os.environ, "FBC_NO_PROGRESS": "1"}
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "fbconstrain", "sweep", "--registry", str(root), *args, "--json"],
                         capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"sweep failed ({res.returncode}): {res.stderr.strip().splitlines()[-1:]}")
    return wall, json.loads(res.stdout)


def _bare(seconds_out, n: int) -> None:
    import numpy as np

    from fbconstrain.envs.tasks import get_domain, make_domain_env

    dom = get_domain("maze")
    env = make_domain_env("maze", seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (dom.episode_length, dom.act_dim)).astype(np.float32)
    t0 = time.perf_counter()
    for _ in range(n):
        env.reset()
        for a in actions:
            env.step(a)
    seconds_out.put(time.perf_counter() - t0)


def ceiling(workers: int, episodes: int = 3) -> float:
    """Throughput of ``workers`` bare stepping processes at once over one process's (the parallel ceiling)."""
    ctx = multiprocessing.get_context("spawn")

    def run(k: int) -> float:
        q = ctx.Queue()
        procs = [ctx.Process(target=_bare, args=(q, episodes)) for _ in range(k)]
        for p in procs:
            p.start()
        times = [q.get() for _ in procs]
        for p in procs:
            p.join()
        return k * episodes / max(times)

    return run(workers) / run(1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--model", default="fb-maze-cpu-v5")
    ap.add_argument("--tasks", default=TASKS)
    ap.add_argument("--methods", default="fb,fb-minus,ours")
    ap.add_argument("--seeds", default="0-1")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=6, help="calibration episodes of ours")
    ap.add_argument("--eval-episodes", type=int, default=4)
    ap.add_argument("--init-states", type=int, default=256)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    grid = ["--tasks", args.tasks, "--methods", args.methods, "--budgets", "100", "--seeds", args.seeds,
            "--episodes", str(args.episodes), "--eval-episodes", str(args.eval_episodes),
            "--init-states", str(args.init_states)]
    w = str(args.workers)
    runs = [("local, 1 worker", ["--workers", "1"]), (f"local, {w} workers", ["--workers", w]),
            (f"ray, {w} CPUs", ["--backend", "ray", "--workers", w])]
    rows = []
    with tempfile.TemporaryDirectory(prefix="fbc-sweep-bench-") as tmp:
        for i, (name, extra) in enumerate(runs):
            root = Path(tmp) / f"r{i}"
            fresh_registry(Path(args.registry), args.model, root)
            wall, out = timed_sweep(root, grid + extra)
            rows.append({"backend": name, "cells": out["ran"], "failed": out["failed"], "wall_s": round(wall, 1),
                         "engine_wall_s": out["wall_s"]})
    base = rows[0]["wall_s"]
    for r in rows:
        r["speedup_vs_1"] = round(base / r["wall_s"], 2)
    limit = round(ceiling(args.workers), 2)
    if args.json:
        print(json.dumps({"rows": rows, "bare_stepping_ceiling": limit, "cores": os.cpu_count()}))
        return
    print(f"grid: {rows[0]['cells']} cells ({args.tasks} × {args.methods} × seeds {args.seeds}), "
          f"{args.episodes} calibration + {args.eval_episodes} fresh episodes; whole command from process start")
    for r in rows:
        print(f"  {r['backend']:<18} {r['wall_s']:7.1f} s   ×{r['speedup_vs_1']:.2f} vs 1 worker   "
              f"({r['cells']} cells, {r['failed']} failed)")
    print(f"  ceiling: {args.workers} bare dm_control stepping processes at once = ×{limit:.2f} one process's "
          f"throughput on this machine ({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
