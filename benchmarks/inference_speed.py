"""Inference speed, measured side by side in one run (the machine is shared and noisy: compare ratios).

1. ``fbc calibrate --task walker_run --budget 100 --episodes 30 --eval-episodes 1 --init-states 256``, the
   whole command from process start, on the shipped ``cpu`` walker model and on an untrained paper-size
   walker (Table 3 widths: speed does not depend on training), each *before* (the previous release's
   rollout path, rebuilt in the same run by a patch: the frozen TorchScript actor and dm_control's named
   physics readings) and *after* (the fused actor and index-read physics); the two must report the same λ,
   return and cost; and *after* again with ``--precision fp32`` (the default is fp64). Against 31,000 bare steps of dm_control's own ``walker.run`` with random actions, timed
   in process (the issue's floor) and as a whole process from start.
2. Per control step at batch 1: the physics, reward, observation and the actor before / after.
3. Algorithm 1 at paper size (d = 50) on 1024 initial states, fp32 and bf16, bisection and ITP points, and
   on 256 states; with the statistical error of fewer initial states measured on the shipped walker model
   (Ĉ_latent's standard error and the spread of λ over independent draws of N initial states).
4. A CUDA line for the bisection when a GPU is present.

    python benchmarks/inference_speed.py [--skip-paper] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
CAL = ["calibrate", "--task", "walker_run", "--budget", "100", "--episodes", "30", "--eval-episodes", "1",
       "--init-states", "256", "--json"]

# The previous release's rollout path: a frozen TorchScript trace of the actor (made once per actor) and
# dm_control's own walker physics (named readings). Run as a patch before the CLI starts.
BEFORE = """
import sys, torch, warnings
import fbconstrain.envs.walker as w
from dm_control.suite import walker as dmw
w.Physics = dmw.Physics
import fbconstrain.fb.fused_actor as fa
def traced(actor):
    def act(o, z):
        t = actor.__dict__.get("_bench_trace")
        if t is None:
            with warnings.catch_warnings(), torch.no_grad():
                warnings.simplefilter("ignore")
                t = actor.__dict__["_bench_trace"] = torch.jit.freeze(torch.jit.trace(actor, (o, z)).eval())
        with torch.no_grad():
            return t(o, z)
    return act
fa.fused_actor = traced
from fbconstrain.cli.app import main
sys.argv = ["fbc"] + sys.argv[1:]
main()
"""
# bare_in_process's loop as a script of its own: timed as a whole process, imports included (importing this
# module instead would add torch's import to the floor).
BARE = """
import sys, time, numpy as np
t0 = time.perf_counter()
from dm_control import suite
env = suite.load("walker", "run", task_kwargs={"random": 0})
rng = np.random.default_rng(0)
shape = env.action_spec().shape
env.reset()
for _ in range(int(sys.argv[1])):
    if env.step(rng.uniform(-1, 1, shape)).last():
        env.reset()
"""


def _env() -> dict:
    env = dict(os.environ, FBC_NO_PROGRESS="1", PYTHONPATH=str(ROOT / "src"))
    env.pop("FBC_HOME", None)
    return env


def timed(cmd: list[str], env: dict) -> tuple[float, dict | None]:
    """Wall seconds of a whole process and its JSON output (the calibration's figures), if any."""
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    dt = time.perf_counter() - t0
    try:
        return dt, json.loads(out.stdout)
    except json.JSONDecodeError:
        return dt, None


def bare_in_process(steps: int) -> float:
    """Seconds of ``steps`` dm_control walker.run steps with random actions in this process (no import)."""
    from dm_control import suite

    env = suite.load("walker", "run", task_kwargs={"random": 0})
    rng = np.random.default_rng(0)
    shape = env.action_spec().shape
    env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        if env.step(rng.uniform(-1, 1, shape)).last():
            env.reset()
    return time.perf_counter() - t0


def _figures(res: dict | None) -> tuple:
    if not res:
        return ()
    ev = res.get("eval", {})
    return (res.get("lambda"), ev.get("return_mean"), ev.get("cost_mean"))


def whole_commands(registries: dict[str, Path], env: dict, rounds: int) -> None:
    steps = 31_000
    bare_proc = min(timed([sys.executable, "-c", BARE, str(steps)], env)[0] for _ in range(rounds))
    bare = min(bare_in_process(steps) for _ in range(rounds))
    print(f"31,000 bare dm_control walker.run steps, random actions: {bare:.2f} s in process, "
          f"{bare_proc:.2f} s as a whole process (imports included)")
    for label, reg in registries.items():
        times: dict[str, list[float]] = {"before": [], "after": [], "fp32": []}
        figures = {}
        for _ in range(rounds):  # interleaved: before, after, fp32, before, after, fp32 …
            for name in ("before", "after", "fp32"):
                head = [sys.executable, "-c", BEFORE] if name == "before" else [sys.executable, "-m", "fbconstrain"]
                extra = ["--precision", "fp32"] if name == "fp32" else []  # the others: the default, fp64
                dt, res = timed(head + CAL + extra + ["--registry", str(reg)], env)
                times[name].append(dt)
                figures[name] = _figures(res)
        b, a = min(times["before"]), min(times["after"])
        same = "same λ, return and cost" if figures["before"] == figures["after"] else \
            f"DIFFERENT figures {figures['before']} vs {figures['after']}"
        print(f"{label:5s} calibrate, whole command: before {b:.2f} s, after {a:.2f} s ({b / a:.2f}x faster; {same}); "
              f"after = {a / bare:.2f}x the in-process bare stepping, {a / bare_proc:.2f}x the whole bare process "
              f"(target ≤ {'1.5' if label == 'cpu' else '2'}x)")
        print(f"{label:5s} calibrate, fp64 (default, machine-independent) against --precision fp32: "
              f"{a:.2f} s vs {min(times['fp32']):.2f} s ({a / min(times['fp32']):.2f}x)")


def per_step(registries: dict[str, Path]) -> None:
    """µs per control step at batch 1 of each part of a rollout step (walker)."""
    from dm_control.suite import walker as dmw

    from fbconstrain.envs import flatten_obs, make_env
    from fbconstrain.evaluate import RolloutPool, latent_policy
    from fbconstrain.fb.checkpoint import load_model
    from fbconstrain.fb.fused_actor import fused_actor
    from fbconstrain.registry import Registry

    def us(fn, n=2000):
        for _ in range(100):
            fn()
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        return (time.perf_counter() - t0) / n * 1e6

    env = make_env("walker_run", 0)
    env.reset()
    ph, task = env.physics, env.task
    stock = dmw.Physics.from_xml_string(*dmw.get_model_and_assets())  # dm_control's named readings
    stock.set_state(ph.get_state())
    stock.forward()
    bare_step = bare_in_process(2000) / 2000 * 1e6
    print(f"per control step (µs): physics {us(lambda: ph.step(10)):.0f}; reward named "
          f"{us(lambda: task.get_reward(stock)):.1f} / indexed {us(lambda: task.get_reward(ph)):.1f}; "
          f"observation named {us(lambda: flatten_obs(task.get_observation(stock))):.1f} / indexed "
          f"{us(lambda: flatten_obs(task.get_observation(ph))):.1f}")
    for label, reg in registries.items():
        model = load_model(Registry(reg), _newest(reg))[0]
        obs, z = torch.zeros(1, model.obs_dim), torch.zeros(1, model.task_dim)
        with torch.no_grad():
            trace = torch.jit.freeze(torch.jit.trace(model.actor, (obs, z)).eval())
            before = us(lambda: trace(obs, z))
        fused = fused_actor(model.actor)
        after = us(lambda: fused(obs, z))
        params = sum(p.numel() for p in model.actor.parameters())
        print(f"{label:5s} actor alone, batch 1: TorchScript {before:.0f} µs, fused {after:.0f} µs "
              f"({before / after:.2f}x); {params / 1e6:.2f} M weights = {params * 4 / 1e6:.1f} MB read per step "
              f"({params * 4 / after / 1e3:.1f} GB/s)")
        # Inside a rollout the physics runs between actor passes (and may evict the weights from cache).
        pool = RolloutPool("walker_run", batch=1)
        zero = np.zeros((1, model.act_dim))
        z_np = np.zeros(model.task_dim, dtype=np.float32)
        policies = {"zero policy": lambda o: zero,
                    "TorchScript": lambda o: trace(torch.from_numpy(o), z).numpy(),
                    "fused": latent_policy(model, z_np)}
        per = {}
        for name, pol in policies.items():
            t0 = time.perf_counter()
            pool.run(pol, 2, seed=0)
            per[name] = (time.perf_counter() - t0) / 2000 * 1e6
        print(f"{label:5s} rollout µs per control step: " + ", ".join(f"{k} {v:.0f}" for k, v in per.items())
              + f"; bare dm_control step {bare_step:.0f}")


def _newest(reg: Path) -> str:
    return sorted(p.stem for p in (reg / "models").glob("fb-walker-*.h5"))[-1]


def bisection(paper_reg: Path | None, cpu_reg: Path, probe_points: int) -> None:
    from fbconstrain.inference.search.precision import with_precision
    from fbconstrain.inference.session import Session
    from fbconstrain.inference.spec import CalibrateSpec, SessionSpec
    from fbconstrain.registry import Registry

    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    if paper_reg is not None:
        for device in devices:
            for n in (1024, 256):
                session = Session(Registry(paper_reg), "walker_run",
                                  SessionSpec(samples=2000, device=device, model=_newest(paper_reg), precision="fp32"),
                                  init_states=n)
                fp32_model = session.model
                # An untrained Ĉ need not fall with λ: Λ = the probe point of lowest Ĉ, η′ half-way (a real search).
                lams = np.concatenate([[0.0, 100.0], 100.0 / 4.0 ** np.arange(1, 9)])
                est = session.problem(CalibrateSpec(budget=100)).estimate(lams)
                low = int(np.argmin(est.cost[1:])) + 1
                lam_max, thr = float(lams[low]), 0.5 * float(est.cost[0] + est.cost[low])
                base = None
                for precision in ("fp32", "bf16") if n == 1024 else ("fp32",):
                    session.model = with_precision(fp32_model, precision)
                    for search in ("bisect", "itp"):
                        problem = session.problem(CalibrateSpec(budget=100, search=search, lambda_max=lam_max,
                                                                probe_points=probe_points))
                        t0 = time.perf_counter()
                        res = problem.bisect(thr)
                        if device == "cuda":
                            torch.cuda.synchronize()
                        dt = time.perf_counter() - t0
                        base = base or dt
                        print(f"paper {device} {n:4d} states {search:6s} {precision}: {dt:.2f} s ({res.evaluations} "
                              f"latent evaluations, {dt / max(res.evaluations, 1) * 1e3:.0f} ms each; λ {res.lam:.5f}; "
                              f"{base / dt:.2f}x the fp32 bisection; target < 1 s)")
                session.model = fp32_model
    # Statistical error of fewer initial states, on the trained cpu walker (a real Ĉ_latent): the same model and
    # embedding, the initial-state batch redrawn; η′ half-way between Ĉ(0) and Ĉ(Λ) so that the search runs.
    from fbconstrain.evaluate import initial_observations
    from fbconstrain.inference.search.latent import latent_values

    session = Session(Registry(cpu_reg), "walker_run", SessionSpec(model="fb-walker-cpu-v1"), init_states=1024)
    lo, hi = session.problem(CalibrateSpec(budget=100)).span()
    thr = 0.5 * (lo + hi)
    draws = 6
    for n in (64, 256, 1024):
        lams, ses = [], []
        for k in range(draws):
            session.init_obs = initial_observations("walker_run", n, 1000 + k)
            problem = session.problem(CalibrateSpec(budget=100, init_states=n))
            res = problem.bisect(thr)
            lams.append(res.lam)
            _, qc = latent_values(problem.model, problem.z_r, problem.z_c, problem.init_obs, [res.lam])
            ses.append(float(qc.double().std()) / np.sqrt(n))
        print(f"cpu walker_run, {n:4d} initial states, {draws} independent draws, η′ = {thr:.1f} (Ĉ from {hi:.1f} "
              f"at λ = 0 to {lo:.1f} at Λ): λ {np.mean(lams):.4f} ± {np.std(lams):.4f} (spread over draws), "
              f"standard error of Ĉ_latent {np.mean(ses):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2, help="torch threads of this process (bisection)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds of the whole-command timings")
    ap.add_argument("--skip-paper", action="store_true", help="only the cpu preset (faster)")
    ap.add_argument("--probe-points", type=int, default=8)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    tmp = Path(tempfile.mkdtemp(prefix="fbc-bench-"))
    try:
        cpu_reg = tmp / "cpu"
        (cpu_reg / "models").mkdir(parents=True)
        shutil.copy(ROOT / "checkpoints" / "models" / "fb-walker-cpu-v1.h5", cpu_reg / "models")
        registries = {"cpu": cpu_reg}
        paper_reg = None
        if not args.skip_paper:
            from fbconstrain.data.collect import CollectSpec, collect
            from fbconstrain.fb.spec import resolve_spec
            from fbconstrain.fb.train import pretrain
            from fbconstrain.registry import Registry

            paper_reg = tmp / "paper"
            reg = Registry(paper_reg)
            collect(reg, CollectSpec(domain="walker", agent="random", episodes=2, seed=0, workers=1))
            pretrain(reg, "walker", resolve_spec("walker", preset="paper",
                                                 overrides={"steps": 1, "device": "cpu", "sample_rows": 2000}))
            registries["paper"] = paper_reg
        env = _env()
        whole_commands(registries, env, args.rounds)
        torch.set_num_threads(1)  # as the rollouts run (evaluate.one_torch_thread)
        per_step(registries)
        torch.set_num_threads(args.threads)
        bisection(paper_reg, cpu_reg, args.probe_points)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
