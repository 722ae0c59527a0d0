"""Batched rollouts in the real environment: per-episode (undiscounted) return and cost (envs/costs.py).

All episodes of a call step in lockstep and the policy sees one batch per control step (one forward pass
for all environments). Episode ``i`` is seeded from ``(seed, i)`` whatever the batch size, so the same seed
gives the same initial states for every method compared — FB, FB(z_r − z_c) and ours see the same episodes.
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from fbconstrain.envs import TaskSpec, flatten_obs, get_domain, get_task, make_env
from fbconstrain.envs.cost import speed
from fbconstrain.envs.costs import Cost, StepCosts, velocity_cost
from fbconstrain.progress import ProgressFn
from fbconstrain.seeds import INIT_STATES_SEED_OFFSET, episode_seed

Policy = Callable[[np.ndarray], np.ndarray]  # (N, obs_dim) float32 → (N, act_dim) in [-1, 1]


@dataclass
class EpisodeStats:
    """Per-episode undiscounted returns and costs (the sum of the per-step cost) of n deployed episodes.

    What every deploy callable of Algorithms 2 and 3 returns; ``speed_limit`` is the velocity cost's limit
    (``None`` for another cost, NaN where no simulator ran).
    """

    returns: np.ndarray
    costs: np.ndarray
    speed_limit: float | None = float("nan")
    seeds: list[int] = field(default_factory=list)
    speeds: np.ndarray | None = None  # (episodes, steps) speed per control step, when the rollout recorded it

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


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run torch on one intra-op thread inside the block (restored after): rollouts pass batches of ≤ 16
    observations, and with more threads every op wakes the others; one thread is faster and gives the same
    numbers to the last digit (docs/results.md, "Inference speed"). No-op without torch."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class RolloutPool:
    """A pool of environments of one task reused across calls (building a MuJoCo model is not free); ``cost``
    is what each step costs (default: the domain's velocity cost; a number is its speed limit)."""

    def __init__(self, task_name: str, cost: "Cost | float | None" = None, batch: int = 16):
        self.task = get_task(task_name)
        self.domain = get_domain(self.task.domain)
        self.cost = cost if isinstance(cost, Cost) else velocity_cost(self.domain, cost)
        self.speed_limit = self.cost.speed_limit
        self._step_costs = StepCosts(self.cost)
        self.batch = max(1, int(batch))
        self._envs: list = []

    def _env(self, i: int):
        while len(self._envs) <= i:
            self._envs.append(make_env(self.task, seed=0))
        return self._envs[i]

    def run(self, policy: Policy, episodes: int, seed: int, indices: list[int] | None = None,
            progress: ProgressFn | None = None, record_speeds: bool = False) -> EpisodeStats:
        """Run ``episodes`` episodes in batches; episode k is seeded from (seed, indices[k]) (default k).

        ``record_speeds`` also keeps every step's speed (what a speed limit is chosen from, docs/tasks-and-costs.md).
        """
        indices = list(range(episodes)) if indices is None else [int(i) for i in indices]
        if len(indices) != episodes:
            raise ValueError("indices must have one entry per episode")
        returns = np.zeros(episodes)
        costs = np.zeros(episodes)
        seeds = [episode_seed(seed, i) for i in indices]
        speeds = np.zeros((episodes, self.domain.episode_length)) if record_speeds else None
        with one_torch_thread():
            self._rollouts(policy, episodes, seeds, returns, costs, speeds, progress)
        return EpisodeStats(returns, costs, self.speed_limit, seeds, speeds)

    def _rollouts(self, policy: Policy, episodes: int, seeds: list[int], returns: np.ndarray, costs: np.ndarray,
                  speeds: np.ndarray | None, progress: ProgressFn | None) -> None:
        """Step every batch of episodes in lockstep, filling ``returns``, ``costs`` (and ``speeds``) in place."""
        length = self.domain.episode_length
        done_steps, total_steps = 0, episodes * length
        for start in range(0, episodes, self.batch):
            idx = list(range(start, min(episodes, start + self.batch)))
            envs = [self._env(j) for j in range(len(idx))]
            obs = np.empty((len(idx), self.domain.obs_dim), dtype=np.float32)
            for k, (env, i) in enumerate(zip(envs, idx)):
                env.task.random.seed(seeds[i])
                obs[k] = flatten_obs(env.reset().observation)
            physics = [env.physics for env in envs]
            for t in range(length):
                actions = np.asarray(policy(obs), dtype=np.float32)  # an ExORL agent's action (envs/actions.py)
                for k, (env, i) in enumerate(zip(envs, idx)):
                    ts = env.step(actions[k])
                    returns[i] += ts.reward or 0.0
                    if speeds is not None:
                        speeds[i, t] = speed(env.physics, self.domain)
                    obs[k] = flatten_obs(ts.observation)
                step = self._step_costs(physics, actions)  # the state after each action, as relabelling reads it
                for k, i in enumerate(idx):
                    costs[i] += step[k]
                done_steps += len(idx)
                if progress is not None and (t + 1) % 100 == 0:
                    progress(done_steps, total_steps, {})


def latent_policy(model, z_projected, device=None) -> Policy:
    """π_z(s) of an FB model as a numpy batch policy (one forward pass per control step, no grad).

    FB models run :func:`fbconstrain.fb.fused_actor.fused_actor` (the actor's own ATen ops without module
    dispatch, bit-identical; one host copy of the actions per step, which the CPU physics needs); anything
    else runs ``model.policy``.
    """
    import torch

    param = next(iter(model.parameters()))
    dev = torch.device(device) if device is not None else param.device
    dtype = param.dtype if param.is_floating_point() else torch.float32  # fp64 inference: the observations too
    z = torch.as_tensor(z_projected, device=dev).to(dtype).reshape(1, -1)
    from fbconstrain.fb.fused_actor import fused_actor
    from fbconstrain.fb.model import FBModel

    if isinstance(model, FBModel):  # any device: plain ATen ops, no host sync inside the pass
        forward = fused_actor(model.actor)
        expanded: dict[int, torch.Tensor] = {}

        def act_fused(obs: np.ndarray) -> np.ndarray:
            o = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
            if dev.type != "cpu":
                o = o.to(dev, non_blocking=True)
            if dtype != torch.float32:
                o = o.to(dtype)
            n = o.shape[0]
            if n not in expanded:  # one contiguous (n, d) copy of z per batch size
                expanded[n] = z.expand(n, -1).contiguous()
            return forward(o, expanded[n]).cpu().numpy()

        return act_fused

    @torch.no_grad()
    def act(obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(obs, dtype=torch.float32, device=dev).to(dtype)
        return model.policy(o, z.expand(o.shape[0], -1)).cpu().numpy()

    return act


def initial_observations(task_name: "str | TaskSpec", n: int, seed: int) -> np.ndarray:
    """``n`` observations from the task's own reset distribution ρ0 (for the latent estimates, Alg. 1)."""
    env = make_env(task_name, seed=0)
    out = np.empty((n, get_domain(get_task(task_name).domain).obs_dim), dtype=np.float32)
    for i in range(n):
        env.task.random.seed(episode_seed(seed + INIT_STATES_SEED_OFFSET, i))
        out[i] = flatten_obs(env.reset().observation)
    return out
