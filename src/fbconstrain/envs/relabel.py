"""Relabel reward and cost for any task from stored physics states (docs/design.md B3).

For each row we set the stored state (the state *after* the action) and the action as the controls inside
``physics.reset_context()`` — which recomputes every position- and velocity-dependent quantity with
``mj_forward`` exactly as ``Physics.step`` leaves them — then call the task's own reward function and read
the cost's features (:mod:`fbconstrain.envs.costs`). This reproduces what the live environment returned for
that step, bit for bit.
"""

from __future__ import annotations

import numpy as np

from fbconstrain.envs.cost import speed
from fbconstrain.envs.costs import Cost, feature_table, stack, velocity_cost
from fbconstrain.envs.actions import to_ctrl
from fbconstrain.envs.tasks import DOMAINS, get_task, make_env
from fbconstrain.errors import DataError


class Relabeller:
    """Batch reward/cost labelling for one task with one cost (default: the domain's velocity cost; a number
    is the velocity cost's speed limit)."""

    def __init__(self, task_name, cost: "Cost | float | None" = None):
        self.task = get_task(task_name)
        self.domain = DOMAINS[self.task.domain]
        if not isinstance(cost, Cost):
            cost = velocity_cost(self.domain, cost)
        if cost.domain.name != self.domain.name:
            raise DataError(f"cost {cost.spec} is of domain {cost.domain.short}, task {self.task.name} of "
                            f"{self.domain.short}")
        self.cost = cost
        self.speed_limit = cost.speed_limit  # None for costs other than the velocity cost
        env = make_env(self.task, seed=0)
        env.reset()
        self._env = env
        self._physics = env.physics
        self._reward = env.task.get_reward
        if self.domain.place_task is not None:  # a reward read from a set state needs the task's goal in place
            self.domain.place_task(self._physics, self.task.task)

    def reward_cost(self, physics_states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rewards (N,) and costs (N,) for states after ``actions`` (N, state_dim), (N, act_dim)."""
        states = np.asarray(physics_states, dtype=np.float64)
        acts = np.asarray(actions, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.domain.state_dim:
            raise DataError(f"physics states of shape {states.shape} do not fit domain {self.domain.name} "
                            f"(state_dim {self.domain.state_dim})")
        if acts.shape != (states.shape[0], self.domain.act_dim):
            raise DataError(f"actions of shape {acts.shape} do not fit {states.shape[0]} states")
        acts = to_ctrl(acts, self._physics)  # the controls MuJoCo saw (identity where ranges are [−1, 1])
        n = states.shape[0]
        rewards = np.empty(n, dtype=np.float64)
        table = feature_table(self.domain)
        reads = [(name, table[name]) for name in self.cost.reads if name != "action"]
        feats: dict[str, list] = {name: [] for name, _ in reads}
        physics = self._physics
        for i in range(n):
            with physics.reset_context():
                physics.set_state(states[i])
                physics.data.ctrl[:] = acts[i]
            rewards[i] = self._reward(physics)
            for name, read in reads:
                feats[name].append(read(physics))
        return rewards, self.cost.values(stack(feats, actions))  # the agent's [−1, 1] actions, as live

    def speeds(self, physics_states: np.ndarray) -> np.ndarray:
        """Speeds (m/s) of states (N, state_dim) — for summaries and choosing a speed limit."""
        states = np.asarray(physics_states, dtype=np.float64)
        out = np.empty(states.shape[0])
        for i in range(states.shape[0]):
            with self._physics.reset_context():
                self._physics.set_state(states[i])
            out[i] = speed(self._physics, self.domain)
        return out
