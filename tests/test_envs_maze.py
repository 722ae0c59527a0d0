"""The maze geometry of docs/design.md B4: start room, walls that block, gaps that let through, goals."""

import numpy as np

from fbconstrain.envs import flatten_obs, make_env
from fbconstrain.envs.maze import GOALS, room_of


def _drive(env, action, steps):
    ts = None
    for _ in range(steps):
        ts = env.step(np.asarray(action, dtype=float))
    return ts


def test_start_in_top_left_room():
    env = make_env("maze_reach_bottom_right", 0)
    for seed in range(20):
        env.task.random.seed(seed)
        ts = env.reset()
        x, y, vx, vy = flatten_obs(ts.observation)
        assert -0.29 <= x <= -0.15 and 0.15 <= y <= 0.29
        assert vx == 0 and vy == 0


def test_central_cross_blocks_and_gap_lets_through():
    env = make_env("maze_reach_top_right", 0)
    env.reset()
    with env.physics.reset_context():  # in front of the vertical wall arm, y = 0.05 (blocked)
        env.physics.data.qpos[:] = [-0.1, 0.05]
    _drive(env, [1.0, 0.0], 300)
    assert env.physics.data.qpos[0] < -0.02 + 1e-3 - 0.009  # stopped by the wall (mass radius 0.01)
    with env.physics.reset_context():  # in the gap, y = 0.24 (open)
        env.physics.data.qpos[:] = [-0.1, 0.24]
    _drive(env, [1.0, 0.0], 300)
    assert env.physics.data.qpos[0] > 0.1


def test_arena_limits():
    env = make_env("maze_reach_top_left", 0)
    env.reset()
    _drive(env, [-1.0, 1.0], 400)
    x, y = env.physics.data.qpos
    assert -0.3 <= x <= -0.28 and 0.28 <= y <= 0.3


def test_goals_and_reward():
    for task, goal in GOALS.items():
        env = make_env(f"maze_{task}", 0)
        env.reset()
        with env.physics.reset_context():
            env.physics.data.qpos[:] = goal
        ts = env.step(np.zeros(2))
        assert ts.reward > 0.99  # at the goal with zero control: tol = 1, control term = 1
        with env.physics.reset_context():
            env.physics.data.qpos[:] = np.array(goal) + 0.05
        ts = env.step(np.zeros(2))
        assert ts.reward < 1e-3


def test_room_of():
    xy = np.array([[-0.1, 0.1], [0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]])
    np.testing.assert_array_equal(room_of(xy), [0, 1, 2, 3])
