"""The integer-indexed physics readings (envs/walker.py, envs/quadruped.py) equal dm_control's named ones.

Every task steps a real episode with random actions; at each step the task's reward and observation from
our physics must equal, bit for bit, what dm_control's own named readings give on the same state.
"""

from __future__ import annotations

import numpy as np
import pytest
from dm_control.suite import quadruped as dm_quadruped
from dm_control.suite import walker as dm_walker
from dm_control.utils import rewards

from fbconstrain.envs import flatten_obs, get_domain, make_env
from fbconstrain.envs.cost import speed
from fbconstrain.envs.quadruped import task_reward
from fbconstrain.envs.walker import SPIN_SPEED

WALKER_TASKS = ["walker_stand", "walker_walk", "walker_run", "walker_flip"]
QUADRUPED_TASKS = ["quadruped_stand", "quadruped_roll", "quadruped_roll_fast", "quadruped_jump",
                   "quadruped_escape"]


def _named_twin(physics, cls):
    """A stock dm_control physics object reading the same MjData (named indexing, no overrides)."""
    stock = cls.__new__(cls)
    stock.__dict__.update(physics.__dict__)
    stock.__dict__.pop("_fast_ids", None)
    return stock


def _unwrap(env):
    while hasattr(env, "_env"):
        env = env._env
    return env


@pytest.mark.parametrize("task", WALKER_TASKS + QUADRUPED_TASKS)
def test_fast_readings_equal_named_readings(task):
    env = _unwrap(make_env(task, seed=3))
    env.reset()
    physics = env.physics
    stock_cls = dm_walker.Physics if task.startswith("walker") else dm_quadruped.Physics
    assert type(physics) is not stock_cls and isinstance(physics, stock_cls)
    stock = _named_twin(physics, stock_cls)
    rng = np.random.default_rng(0)
    domain = "walker" if task.startswith("walker") else "quadruped"
    shape = env.action_spec().shape
    for _ in range(60):
        ts = env.step(rng.uniform(-1, 1, shape))
        fast_obs = flatten_obs(ts.observation)
        named_obs = flatten_obs(env.task.get_observation(stock))
        assert np.array_equal(fast_obs, named_obs)
        if domain == "walker":
            named_reward = dm_walker.PlanarWalker.get_reward(env.task, stock)
            if task == "walker_flip":  # Flip's formula on the named reading of the angular momentum
                move = rewards.tolerance(stock.named.data.subtree_angmom["torso"][1], bounds=(SPIN_SPEED, np.inf),
                                         margin=SPIN_SPEED, value_at_margin=0, sigmoid="linear")
                named_reward = float(named_reward * (5 * move + 1) / 6)
            assert float(stock.named.data.subtree_angmom["torso"][1]) == float(physics.torso_angular_momentum_y())
            assert abs(stock.named.data.sensordata["torso_subtreelinvel"][0]) == speed(physics, get_domain(domain))
        else:
            named_reward = task_reward(env.task._task, stock)
            assert float(stock.named.data.sensordata["center_of_mass"][2]) == physics.com_height()
        assert ts.reward == named_reward
