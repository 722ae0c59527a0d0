"""Reward-free data collection: episodes of the domain's length (1000 steps) stored in the ExORL layout (B3).

Agents
- ``random``: uniform actions in [−1, 1]; with ``hold = (lo, hi)`` each fresh random action is held for k
  steps, k drawn uniformly from lo..hi (every step is still stored). docs/design.md B4: uniform random actions
  (hold 1) never leave the maze's start room; holding them helps a little. With ``rest_share`` p each fresh
  action is zero with probability p, so the damped mass comes (nearly) to rest: without it a maze dataset holds
  almost no slow states at a goal with near-zero actions, which is what staying on a goal is made of.
- ``rnd``: Random Network Distillation driving a TD3-style actor-critic (:mod:`fbconstrain.data.rnd`), as
  ExORL collected its data.

Parallelism and seeds
- ``workers`` processes (spawn context: torch and MuJoCo are not fork-safe) share the episodes round-robin:
  episode i is run by worker i mod W. Each worker sends whole episodes back through its own bounded queue;
  the parent reads episode 0, 1, 2, … in order, so the dataset order is deterministic and memory bounded.
- random agent: episode i's reset and actions are seeded from (seed, i) alone, so the dataset does not
  even depend on the number of workers.
- rnd agent: worker w runs its own learner (networks and replay buffer of its own episodes) seeded from
  (seed, w); the same seed and the same number of workers give the same dataset.
- Each worker also tallies the summary statistics of its episodes (:mod:`fbconstrain.data.summary`), so
  relabelling runs in parallel too.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue as queue_mod
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Optional

import numpy as np

from fbconstrain.data.dataset import create_dataset
from fbconstrain.data.rnd import RNDAgent
from fbconstrain.data.spec import CollectSpec
from fbconstrain.data.summary import EpisodeSummarizer, SummaryCounts, finalize, summary_stride
from fbconstrain.envs.tasks import get_domain, make_domain_env
from fbconstrain.errors import DataError, FbcError, SpecError
from fbconstrain.registry import Registry
from fbconstrain.progress import ProgressFn

_QUEUE_DEPTH = 3  # episodes a worker may run ahead of the writer
_POLL_S = 0.5


def available_cores() -> int:
    """CPU cores this process may run on (respects affinity masks / container CPU sets)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class Episode:
    """One collected episode in the ExORL layout, with its summary tally."""

    index: int
    observation: np.ndarray  # (T+1, obs_dim) float32
    action: np.ndarray  # (T+1, act_dim) float32, row 0 zeros
    physics: np.ndarray  # (T+1, state_dim) float64
    discount: np.ndarray  # (T+1,) float32
    counts: Optional[SummaryCounts] = None
    info: Optional[dict[str, float]] = None


@dataclass
class CollectResult:
    """What :func:`collect` wrote: dataset id, its summary and full meta."""

    id: str
    summary: dict[str, Any]
    meta: dict[str, Any]


def resolve_workers(requested: Optional[int], episodes: int) -> int:
    """Worker count: requested (default: cores available), never more than there are episodes."""
    want = available_cores() if requested is None else int(requested)
    return max(1, min(want, int(episodes)))


def _episode_seeds(seed: int, index: int) -> tuple[int, np.random.Generator]:
    """(env reset seed, action generator) for episode ``index``: a function of (seed, index) only."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(0, int(index)))
    env_seed = int(ss.generate_state(1)[0])
    return env_seed, np.random.default_rng(ss.spawn(1)[0])


def _worker_seed(seed: int, worker: int) -> int:
    """Seed of worker ``worker``'s RND learner and exploration noise: a function of (seed, worker) only."""
    return int(np.random.SeedSequence(int(seed), spawn_key=(1, int(worker))).generate_state(1)[0])


def _held_actions(rng: np.random.Generator, length: int, act_dim: int, hold: tuple[int, int],
                  rest_share: float = 0.0) -> np.ndarray:
    """``length`` uniform actions in [−1, 1], each fresh one repeated k ~ U{lo..hi} steps (vectorised) and
    zeroed with probability ``rest_share`` (drawn after the rest, so rest_share 0 keeps older datasets)."""
    lo, hi = hold
    if hi == 1:
        fresh = rng.uniform(-1.0, 1.0, (length, act_dim)).astype(np.float32)
        seg_of_step = None
    else:
        holds = rng.integers(lo, hi + 1, size=length)  # at least `length` segments of length ≥ 1
        starts = np.cumsum(holds) - holds
        n_seg = int(np.searchsorted(starts, length))
        fresh = rng.uniform(-1.0, 1.0, (n_seg, act_dim)).astype(np.float32)
        seg_of_step = np.repeat(np.arange(n_seg), holds[:n_seg])[:length]
    if rest_share > 0:
        fresh[rng.random(len(fresh)) < rest_share] = 0.0
    return fresh if seg_of_step is None else fresh[seg_of_step]


class _Rollout:
    """Steps one environment through an episode into preallocated ExORL arrays (minimal per-step work).

    Observations are copied key by key into their row slice (the same float32 values as ``flatten_obs``)
    and the physics state as qpos | qvel | act slices (what ``physics.get_state()`` concatenates), which
    avoids two array allocations per step; the tests check both against the library functions.
    """

    def __init__(self, env: Any, length: int, obs_dim: int, act_dim: int, state_dim: int):
        self.env, self.physics = env, env.physics
        self.length, self.dims = length, (obs_dim, act_dim, state_dim)
        self._obs_slices: list[tuple[str, slice, bool]] | None = None

    def _state_slices(self) -> list[tuple[np.ndarray, slice]] | None:
        """(array view, row slice) for qpos, qvel, act; None → use get_state() (plugins, odd layout)."""
        data = self.physics.data
        parts = [data.qpos, data.qvel, data.act]
        if self.physics.model.nplugin > 0 or sum(x.size for x in parts) != self.dims[2]:
            return None
        bounds = np.cumsum([0] + [x.size for x in parts])
        return [(x, slice(int(a), int(b))) for x, a, b in zip(parts, bounds[:-1], bounds[1:])]

    def _layout(self, observation: dict) -> list[tuple[str, slice, bool]]:
        """(key, row slice, needs ravel) per observation entry, in the dict's order (as ``flatten_obs``)."""
        out, start = [], 0
        for key, value in observation.items():
            size = int(np.size(value))
            out.append((key, slice(start, start + size), np.ndim(value) > 1))
            start += size
        if start != self.dims[0]:
            raise DataError(f"environment observation has {start} values, expected {self.dims[0]}")
        return out

    def run(self, choose: Callable[[int, np.ndarray], np.ndarray], after_step: Callable[[], None] | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Reset, then ``length`` steps with ``choose(t, previous_obs)`` giving action t (float32)."""
        T, (od, ad, sd) = self.length, self.dims
        obs = np.empty((T + 1, od), dtype=np.float32)
        act = np.zeros((T + 1, ad), dtype=np.float32)
        phys = np.empty((T + 1, sd), dtype=np.float64)
        disc = np.ones(T + 1, dtype=np.float32)
        env, physics = self.env, self.physics
        ts = env.reset()
        if self._obs_slices is None:
            self._obs_slices = self._layout(ts.observation)
        obs_slices, state_slices = self._obs_slices, self._state_slices()
        for t in range(T + 1):
            if t > 0:
                act[t] = choose(t, obs[t - 1])
                ts = env.step(act[t])  # the stored float32 action is what the physics sees (relabel parity)
                disc[t] = ts.discount
                if after_step is not None:
                    after_step()
                if ts.last() and t < T:
                    raise DataError(f"environment ended its episode after {t} of {T} steps")
            row, o = obs[t], ts.observation
            for key, sl, flat in obs_slices:  # 0-d and 1-d values assign directly (no ravel copy)
                row[sl] = o[key].ravel() if flat else o[key]
            if state_slices is None:
                phys[t] = physics.get_state()
            else:
                prow = phys[t]
                for x, sl in state_slices:
                    prow[sl] = x
        return obs, act, phys, disc


def _make_env(domain: str, start: str) -> Any:
    """The collection environment: the domain's default task, or its uniform-start variant (the maze's)."""
    if start == "uniform":
        dom = get_domain(domain)
        return dom.make_uniform(dom.default_task, 0)
    return make_domain_env(domain, seed=0)


def _worker_episodes(spec: CollectSpec, worker: int, workers: int, stride: int, summarize: bool = True
                     ) -> Iterator[Episode]:
    """Episodes worker, ``worker`` of ``workers``, is responsible for (indices worker, worker+W, …)."""
    dom = get_domain(spec.domain)
    length = spec.episode_length or dom.episode_length
    env = _make_env(dom.name, spec.start)
    roll = _Rollout(env, length, dom.obs_dim, dom.act_dim, dom.state_dim)
    summ = EpisodeSummarizer(dom.name, spec.speed_limit, stride) if summarize else None
    indices = range(worker, spec.episodes, workers)
    agent = None
    if spec.agent == "rnd":
        agent = RNDAgent(dom.obs_dim, dom.act_dim, length, spec.rnd, _worker_seed(spec.seed, worker))
    for i in indices:
        env_seed, rng = _episode_seeds(spec.seed, i)
        env.task.random.seed(env_seed)  # the reset distribution of episode i depends on (seed, i) only
        if agent is None:
            actions = _held_actions(rng, length, dom.act_dim, spec.hold, spec.rest_share)
            obs, act, phys, disc = roll.run(lambda t, _o: actions[t - 1])
            info = None
        else:
            obs, act, phys, disc = roll.run(lambda _t, o: agent.act(o), agent.step_done)
            agent.add_episode(obs, act)
            info = dict(agent.metrics, updates=float(agent.updates))
        counts = summ.episode(i, act, phys) if summ is not None else None
        yield Episode(i, obs, act, phys, disc, counts, info)


class _ParentGone(Exception):
    pass


def _send(out: Any, msg: tuple) -> None:
    """Put a message on the worker's bounded queue; give up if the parent died (no orphan blocks forever)."""
    parent = mp.parent_process()
    if parent is not None and not parent.is_alive():  # checked at every episode, not only on a full queue
        raise _ParentGone
    while True:
        try:
            out.put(msg, timeout=_POLL_S)
            return
        except queue_mod.Full:
            if parent is not None and not parent.is_alive():
                raise _ParentGone from None


def _worker_main(spec_dict: dict, worker: int, workers: int, stride: int, summarize: bool, out: Any) -> None:
    """Entry point of a spawned worker: run its episodes and put each one on its queue."""
    try:
        spec = CollectSpec.model_validate(spec_dict)
        if spec.agent == "rnd":
            import torch

            torch.set_num_threads(max(1, available_cores() // workers))
        for ep in _worker_episodes(spec, worker, workers, stride, summarize):
            _send(out, ("episode", ep))
    except _ParentGone:
        out.cancel_join_thread()  # nobody will read what is still buffered
    except BaseException as exc:  # noqa: BLE001 - report everything to the parent, then exit
        try:
            _send(out, ("error", type(exc).__name__, str(exc), isinstance(exc, FbcError), traceback.format_exc()))
        except _ParentGone:
            out.cancel_join_thread()


def _reraise(kind: str, message: str, is_fbc: bool, tb: str, worker: int) -> None:
    if is_fbc:
        import fbconstrain.errors as errors

        cls = getattr(errors, kind, FbcError)
        raise cls(message)
    err = RuntimeError(f"collector worker {worker} failed: {kind}: {message}")
    err.add_note(tb)
    raise err


def iter_episodes(spec: CollectSpec, *, workers: int | None = None, stride: int = 1, summarize: bool = True
                  ) -> Iterator[Episode]:
    """Collect episodes 0..E−1 and yield them in index order (parallel when ``workers`` > 1)."""
    n_workers = resolve_workers(spec.workers if workers is None else workers, spec.episodes)
    if n_workers == 1:
        yield from _worker_episodes(spec, 0, 1, stride, summarize)
        return
    ctx = mp.get_context("spawn")
    queues = [ctx.Queue(maxsize=_QUEUE_DEPTH) for _ in range(n_workers)]
    procs = [ctx.Process(target=_worker_main, name=f"fbc-collect-{w}", daemon=True,
                         args=(spec.model_dump(), w, n_workers, stride, summarize, queues[w]))
             for w in range(n_workers)]
    try:
        for p in procs:
            p.start()
        for i in range(spec.episodes):
            w = i % n_workers
            while True:
                try:
                    msg = queues[w].get(timeout=_POLL_S)
                    break
                except queue_mod.Empty:
                    if not procs[w].is_alive():
                        raise RuntimeError(f"collector worker {w} died (exit code {procs[w].exitcode}) "
                                           f"before sending episode {i}") from None
            if msg[0] == "error":
                _reraise(*msg[1:], worker=w)
            ep = msg[1]
            if ep.index != i:  # pragma: no cover - protocol invariant
                raise RuntimeError(f"worker {w} sent episode {ep.index}, expected {i}")
            yield ep
        for p in procs:
            p.join(timeout=30)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            if p.pid is not None:
                p.join(timeout=5)
        for q in queues:
            q.cancel_join_thread()
            q.close()


def collect(registry: Registry, spec: CollectSpec, progress: ProgressFn | None = None) -> CollectResult:
    """Collect a reward-free dataset into the registry (atomic) and return its id, summary and meta."""
    if not isinstance(spec, CollectSpec):
        raise SpecError("collect() needs a CollectSpec")
    dom = get_domain(spec.domain)
    length = spec.episode_length or dom.episode_length
    n_workers = resolve_workers(spec.workers, spec.episodes)
    stride = summary_stride(spec.episodes * length, spec.summary_rows)
    speed_limit = float(dom.speed_limit if spec.speed_limit is None else spec.speed_limit)
    agent_params: dict[str, Any] = (
        {"hold": list(spec.hold), "rest_share": spec.rest_share} if spec.agent == "random"
        else spec.rnd.model_dump()
    )
    meta: dict[str, Any] = {
        "source": "collect", "domain": dom.name, "agent": spec.agent, "seed": spec.seed,
        "speed_limit": speed_limit, "workers": n_workers, "agent_params": agent_params, "start": spec.start,
    }
    started = time.perf_counter()
    total = SummaryCounts()
    with create_dataset(registry, dom.name, episode_length=length, spec=spec.model_dump(mode="json"),
                        seed=spec.seed, meta=meta) as (ds_id, writer, w_meta):
        with contextlib.closing(iter_episodes(spec, workers=n_workers, stride=stride)) as episodes:
            for ep in episodes:
                writer.append(ep.observation, ep.action, ep.physics, ep.discount)
                if ep.counts is not None:
                    total.merge(ep.counts)
                if progress is not None:
                    elapsed = time.perf_counter() - started
                    info: dict[str, Any] = {"steps/s": (ep.index + 1) * length / max(elapsed, 1e-9)}
                    if ep.info:
                        info.update({k: v for k, v in ep.info.items() if k == "intrinsic"})
                    progress(ep.index + 1, spec.episodes, info)
        summary = finalize(total, dom.name, speed_limit, stride)
        w_meta["summary"] = summary
        w_meta["wall_seconds"] = round(time.perf_counter() - started, 3)
    return CollectResult(id=ds_id, summary=summary, meta=dict(w_meta))
