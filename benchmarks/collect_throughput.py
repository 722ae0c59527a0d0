"""Random-agent collection throughput vs bare dm_control stepping (issue 2 quality bar).

For each domain, in one run:
  bare      — one process: env.reset() + 1000 × env.step(uniform action), nothing stored;
  1 worker  — the collector in-process (ExORL arrays filled, physics state copied), summaries off;
  W workers — the collector with W spawned workers streaming whole episodes to the parent;
              reported end to end (process start-up included) and in steady state (after the first round);
  collect() — the full command path with W workers: HDF5 writing (gzip) and the dataset summary (relabelling);
  ceiling   — W independent bare-stepping processes at once: what this machine can really do in parallel.
Target: W-worker steady-state rate ≥ 0.8 × W × bare single-process rate.

Usage: python benchmarks/collect_throughput.py [--domains maze walker quadruped] [--seconds 4] [--workers W]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time

import numpy as np


def bare_rate(domain: str, episodes: int) -> float:
    """Steps/s of plain dm_control stepping with uniform random actions (single process)."""
    from fbconstrain.envs.tasks import get_domain, make_domain_env

    dom = get_domain(domain)
    env = make_domain_env(domain, seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (dom.episode_length, dom.act_dim)).astype(np.float32)
    env.reset()
    for a in actions[:50]:  # warm-up
        env.step(a)
    start = time.perf_counter()
    for _ in range(episodes):
        env.reset()
        for a in actions:
            env.step(a)
    return episodes * dom.episode_length / (time.perf_counter() - start)


def _bare_worker(domain: str, episodes: int, barrier, out) -> None:
    from fbconstrain.envs.tasks import make_domain_env

    env = make_domain_env(domain, seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (1000, env.action_spec().shape[0])).astype(np.float32)
    barrier.wait()
    for _ in range(episodes):
        env.reset()
        for a in actions:
            env.step(a)
    out.put(time.perf_counter())


def parallel_bare_rate(domain: str, episodes: int, workers: int) -> float:
    """Aggregate steps/s of ``workers`` independent bare-stepping processes started together: the machine's
    real ceiling for any W-process collector (on shared or hyper-threaded cores it is below W × bare)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(workers + 1), ctx.Queue()
    procs = [ctx.Process(target=_bare_worker, args=(domain, episodes, barrier, out)) for _ in range(workers)]
    for p in procs:
        p.start()
    barrier.wait()
    start = time.perf_counter()
    ends = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return workers * episodes * 1000 / (max(ends) - start)


def collector_rate(domain: str, episodes: int, workers: int) -> tuple[float, float]:
    """(end-to-end steps/s, steady-state steps/s) of the collector's episode stream, summaries off."""
    from fbconstrain.data.collect import CollectSpec, iter_episodes
    from fbconstrain.envs.tasks import get_domain

    length = get_domain(domain).episode_length
    spec = CollectSpec(domain=domain, episodes=episodes, seed=0, workers=workers)
    start = time.perf_counter()
    arrivals = [time.perf_counter() - start for _ in iter_episodes(spec, summarize=False)]
    total = arrivals[-1]
    first_round = arrivals[workers - 1] if episodes > workers else 0.0
    steady_eps = episodes - workers if episodes > workers else episodes
    steady = steady_eps * length / max(total - first_round, 1e-9)
    return episodes * length / total, steady


def full_collect_rate(domain: str, episodes: int, workers: int) -> float:
    """Steps/s of collect(): collection + HDF5 writing + summary, end to end."""
    from fbconstrain.data.collect import CollectSpec, collect
    from fbconstrain.envs.tasks import get_domain
    from fbconstrain.registry import Registry

    length = get_domain(domain).episode_length
    with tempfile.TemporaryDirectory() as root:
        start = time.perf_counter()
        collect(Registry(root), CollectSpec(domain=domain, episodes=episodes, seed=0, workers=workers))
        return episodes * length / (time.perf_counter() - start)


def main() -> None:
    from fbconstrain.data.collect import available_cores

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domains", nargs="+", default=["maze", "walker", "quadruped"])
    parser.add_argument("--seconds", type=float, default=4.0, help="rough length of each measurement (s)")
    parser.add_argument("--workers", type=int, default=available_cores(), help="default: cores available")
    parser.add_argument("--json", action="store_true", help="also print the figures as one JSON line")
    args = parser.parse_args()
    w = args.workers
    rows = []
    print(f"cores available: {available_cores()}, workers: {w}")
    for domain in args.domains:
        probe = bare_rate(domain, 1)
        per_worker = max(2, math.ceil(args.seconds * probe / 1000))
        bare = bare_rate(domain, per_worker)
        one, _ = collector_rate(domain, per_worker, 1)
        ceiling = parallel_bare_rate(domain, per_worker, w)
        all_e2e, all_steady = collector_rate(domain, per_worker * w, w)
        full = full_collect_rate(domain, per_worker * w, w)
        row = {
            "domain": domain, "episodes_per_worker": per_worker, "bare_steps_s": round(bare),
            "collector_1_worker_steps_s": round(one), "ratio_1_worker": round(one / bare, 3),
            f"collector_{w}_workers_steps_s": round(all_e2e),
            f"collector_{w}_workers_steady_steps_s": round(all_steady),
            "ratio_all_vs_workers_x_bare": round(all_steady / (w * bare), 3),
            "ratio_all_e2e_vs_workers_x_bare": round(all_e2e / (w * bare), 3),
            f"bare_{w}_processes_steps_s": round(ceiling), "machine_scaling": round(ceiling / bare, 3),
            "ratio_all_vs_parallel_bare": round(all_steady / ceiling, 3),
            f"collect_{w}_workers_with_write_and_summary_steps_s": round(full),
        }
        rows.append(row)
        print(f"{domain:10s} bare {bare:8.0f} steps/s | 1 worker {one:8.0f} ({one / bare:.2f}× bare) | "
              f"{w} workers {all_steady:8.0f} steady, {all_e2e:8.0f} end-to-end "
              f"({all_steady / (w * bare):.2f}× / {all_e2e / (w * bare):.2f}× of {w}×bare; target ≥ 0.80) | "
              f"collect() with write+summary {full:8.0f}", flush=True)
        print(f"{'':10s} machine ceiling: {w} bare processes together {ceiling:8.0f} steps/s = {ceiling / bare:.2f}× "
              f"one (ideal {w}); collector at {all_steady / ceiling:.2f}× of that ceiling", flush=True)
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
