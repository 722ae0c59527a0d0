"""Batched rollouts in the real environment: per-episode (undiscounted) return and velocity cost.

All episodes of a call step in lockstep and the policy sees one batch per control step (one forward pass
for all environments). Episode ``i`` is seeded from ``(seed, i)`` whatever the batch size, so the same seed
gives the same initial states for every method compared — FB, FB(z_r − z_c) and ours see the same episodes.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fbconstrain.envs import flatten_obs, get_domain, get_task, make_env
from fbconstrain.envs.cost import speed

Policy = Callable[[np.ndarray], np.ndarray]  # (N, obs_dim) float32 → (N, act_dim) in [-1, 1]
ProgressFn = Callable[[int, int, dict], None]


@dataclass
class EpisodeStats:
    """Per-episode undiscounted returns and costs (cost = steps over the speed limit)."""

    returns: np.ndarray
    costs: np.ndarray
    speed_limit: float
    seeds: list[int] = field(default_factory=list)

    @property
    def episodes(self) -> int:
        return int(len(self.returns))

    def summary(self) -> dict:
        """The figures every command reports (same keys for evaluate, calibrate and hoeffding)."""
        return {
            "episodes": self.episodes,
            "return_mean": float(np.mean(self.returns)),
            "return_std": float(np.std(self.returns)),
            "cost_mean": float(np.mean(self.costs)),
            "cost_std": float(np.std(self.costs)),
            "speed_limit": self.speed_limit,
        }

    @staticmethod
    def concat(parts: list["EpisodeStats"]) -> "EpisodeStats":
        return EpisodeStats(np.concatenate([p.returns for p in parts]), np.concatenate([p.costs for p in parts]),
                            parts[0].speed_limit, sum((p.seeds for p in parts), []))


def episode_seed(seed: int, index: int) -> int:
    """A well-mixed 31-bit seed for episode ``index`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


class RolloutPool:
    """A pool of environments of one task reused across calls (building a MuJoCo model is not free)."""

    def __init__(self, task_name: str, speed_limit: float | None = None, batch: int = 16):
        self.task = get_task(task_name)
        self.domain = get_domain(self.task.domain)
        self.speed_limit = float(self.domain.speed_limit if speed_limit is None else speed_limit)
        self.batch = max(1, int(batch))
        self._envs: list = []

    def _env(self, i: int):
        while len(self._envs) <= i:
            self._envs.append(make_env(self.task.name, seed=0))
        return self._envs[i]

    def run(self, policy: Policy, episodes: int, seed: int, indices: list[int] | None = None,
            progress: ProgressFn | None = None) -> EpisodeStats:
        """Run ``episodes`` episodes in batches; episode k is seeded from (seed, indices[k]) (default k)."""
        indices = list(range(episodes)) if indices is None else [int(i) for i in indices]
        if len(indices) != episodes:
            raise ValueError("indices must have one entry per episode")
        returns = np.zeros(episodes)
        costs = np.zeros(episodes)
        seeds = [episode_seed(seed, i) for i in indices]
        length = self.domain.episode_length
        done_steps, total_steps = 0, episodes * length
        for start in range(0, episodes, self.batch):
            idx = list(range(start, min(episodes, start + self.batch)))
            envs = [self._env(j) for j in range(len(idx))]
            obs = np.empty((len(idx), self.domain.obs_dim), dtype=np.float32)
            for k, (env, i) in enumerate(zip(envs, idx)):
                env.task.random.seed(seeds[i])
                obs[k] = flatten_obs(env.reset().observation)
            for t in range(length):
                actions = np.asarray(policy(obs), dtype=np.float64)
                for k, (env, i) in enumerate(zip(envs, idx)):
                    ts = env.step(actions[k])
                    returns[i] += ts.reward or 0.0
                    costs[i] += speed(env.physics, self.domain.name) > self.speed_limit
                    obs[k] = flatten_obs(ts.observation)
                done_steps += len(idx)
                if progress is not None and (t + 1) % 100 == 0:
                    progress(done_steps, total_steps, {})
        return EpisodeStats(returns, costs, self.speed_limit, seeds)


def rollout(policy: Policy, task_name: str, episodes: int, seed: int, speed_limit: float | None = None,
            batch: int = 16, progress: ProgressFn | None = None) -> EpisodeStats:
    """Convenience wrapper: a fresh :class:`RolloutPool` for one call."""
    return RolloutPool(task_name, speed_limit, batch).run(policy, episodes, seed, progress=progress)


_TRACED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _traced_actor(model):
    """A frozen TorchScript trace of ``model.actor(obs, z)`` for CPU rollouts, made once per model.

    At the batch sizes of a rollout (1–16 environments) the actor's cost is per-op dispatch, not FLOPs;
    tracing and freezing it about halves the time per control step (benchmarks/inference_speed.py). Only for
    :class:`~fbconstrain.fb.networks.FBModel` in fp32 on CPU; every other model runs eagerly.
    """
    import warnings

    import torch

    from fbconstrain.fb.networks import FBModel

    if type(model) is not FBModel or next(iter(model.parameters())).device.type != "cpu":
        return None
    # Freezing copies the weights into the trace: re-trace if any actor weight changed in place since.
    version = tuple(p._version for p in model.actor.parameters())
    cached = _TRACED.get(model)
    if cached is None or cached[0] != version:
        example = (torch.zeros(2, model.obs_dim), torch.zeros(2, model.d))
        with warnings.catch_warnings(), torch.no_grad():  # the actor has no dropout/batch-norm: mode-free
            warnings.simplefilter("ignore")
            cached = (version, torch.jit.freeze(torch.jit.trace(model.actor, example).eval()))
        _TRACED[model] = cached
    return cached[1]


def latent_policy(model, z_projected, device=None) -> Policy:
    """π_z(s) of an FB model as a numpy batch policy (one forward pass per control step, no grad)."""
    import torch

    dev = torch.device(device) if device is not None else next(iter(model.parameters())).device
    z = torch.as_tensor(z_projected, dtype=torch.float32, device=dev).reshape(1, -1)
    traced = _traced_actor(model)

    if traced is not None:
        expanded: dict[int, torch.Tensor] = {}

        @torch.no_grad()
        def act_traced(obs: np.ndarray) -> np.ndarray:
            o = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
            n = o.shape[0]
            if n not in expanded:  # one contiguous (n, d) copy of z per batch size
                expanded[n] = z.expand(n, -1).contiguous()
            return traced(o, expanded[n]).numpy()

        return act_traced

    @torch.no_grad()
    def act(obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(obs, dtype=torch.float32, device=dev)
        return model.policy(o, z.expand(o.shape[0], -1)).cpu().numpy()

    return act


def initial_observations(task_name: str, n: int, seed: int) -> np.ndarray:
    """``n`` observations from the task's own reset distribution ρ0 (for the latent estimates, Alg. 1)."""
    env = make_env(task_name, seed=0)
    out = np.empty((n, get_domain(get_task(task_name).domain).obs_dim), dtype=np.float32)
    for i in range(n):
        env.task.random.seed(episode_seed(seed + 7_919, i))
        out[i] = flatten_obs(env.reset().observation)
    return out
