"""Relabelling from stored physics must agree exactly with the live environment, for all 13 tasks."""

import numpy as np
import pytest

from fbconstrain.envs import all_tasks, get_domain, make_env
from fbconstrain.envs.cost import step_cost
from fbconstrain.envs.maze import GOALS as MAZE_GOALS
from fbconstrain.envs.relabel import Relabeller


def _rollout(task_name: str, steps: int, seed: int):
    env = make_env(task_name, seed)
    env.reset()
    rng = np.random.default_rng(seed)
    domain = get_domain(task_name.split("_")[0])
    goal = None
    if domain.short == "maze":  # start next to the goal so that the sparse reward is exercised
        goal = MAZE_GOALS[task_name[len("maze_"):]]
        with env.physics.reset_context():
            env.physics.data.qpos[:] = np.array(goal) + 0.01
    states, actions, rewards, costs = [], [], [], []
    for _ in range(steps):
        a = rng.uniform(-1, 1, env.action_spec().shape)
        if goal is not None:  # hover around the goal
            a = np.clip(20 * (np.array(goal) - env.physics.data.qpos) + 0.5 * a, -1, 1)
        ts = env.step(a)
        states.append(env.physics.get_state().copy())
        actions.append(a)
        rewards.append(ts.reward)
        costs.append(step_cost(env.physics, domain, domain.speed_limit))
    return np.array(states), np.array(actions), np.array(rewards), np.array(costs)


@pytest.mark.parametrize("task", [t.name for t in all_tasks()])
def test_relabel_matches_live_env_exactly(task):
    states, actions, rewards, costs = _rollout(task, steps=150, seed=3)
    r, c = Relabeller(task).reward_cost(states, actions)
    np.testing.assert_array_equal(r, rewards)
    np.testing.assert_array_equal(c, costs)
    assert np.ptp(rewards) > 0, "rollout should exercise the reward (non-constant)"


def test_relabel_rejects_wrong_state_dim():
    from fbconstrain.errors import DataError

    with pytest.raises(DataError):
        Relabeller("walker_run").reward_cost(np.zeros((3, 4)), np.zeros((3, 6)))
