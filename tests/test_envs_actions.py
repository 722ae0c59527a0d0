"""ExORL parity of the dynamics: [−1, 1] actions reach MuJoCo exactly as through ExORL's wrapper stack; maze walls
with friction."""

import dm_env
import numpy as np
import pytest
from dm_control.suite.wrappers import action_scale
from dm_env import specs

from fbconstrain.envs import get_domain, make_env
from fbconstrain.envs.actions import ctrl_ranges, needs_scaling, to_ctrl

TASKS = ["walker_walk", "quadruped_stand", "maze_reach_top_left"]


class _ExorlActionDType(dm_env.Environment):
    """ExORL dmc.py's ActionDTypeWrapper, written out here: float32 spec outside, the inner dtype inside."""

    def __init__(self, env):
        self._env = env
        inner = env.action_spec()
        self._spec = specs.BoundedArray(inner.shape, np.float32, inner.minimum, inner.maximum, "action")

    def step(self, action):
        return self._env.step(action.astype(self._env.action_spec().dtype))

    def reset(self):
        return self._env.reset()

    def action_spec(self):
        return self._spec

    def observation_spec(self):
        return self._env.observation_spec()

    def __getattr__(self, name):
        return getattr(self._env, name)


def _raw(env):
    """The bare control.Environment under our wrappers."""
    while hasattr(env, "_env"):
        env = env._env
    return env


def _exorl_stack(task):
    """A second environment of ``task`` wrapped as ExORL's dmc.make orders it (dtype, then action_scale)."""
    return action_scale.Wrapper(_ExorlActionDType(_raw(make_env(task, 0))), minimum=-1.0, maximum=+1.0)


def _actions(act_dim):
    rng = np.random.default_rng(0)
    edge = np.array([-1.0, 1.0, 0.0, -0.0, 1e-30, -1e-12, 0.99999994, -0.99999994, 3e-8, 0.5], np.float32)
    rows = [rng.uniform(-1, 1, act_dim).astype(np.float32) for _ in range(40)]
    rows += [np.resize(np.roll(edge, k), act_dim).astype(np.float32) for k in range(len(edge))]
    return rows


@pytest.mark.parametrize("task", TASKS)
def test_control_is_bit_identical_to_exorls_wrapper_stack(task):
    ours, ref = make_env(task, 0), _exorl_stack(task)
    ours.reset(), ref.reset()
    for a in _actions(ours.action_spec().shape[0]):
        with ours.physics.reset_context():  # the same state before each step: compare the control alone
            ours.physics.set_state(ref.physics.get_state())
        ours.step(a), ref.step(a)
        assert np.array_equal(ours.physics.data.ctrl, ref.physics.data.ctrl), a
        assert np.array_equal(to_ctrl(a, ours.physics), ref.physics.data.ctrl)  # relabelling's controls too


def test_quadruped_trajectory_equals_exorls_for_a_whole_episode():
    """The control used to differ by float32 rounding (≤ 3e-8) and chaotic trajectories parted after ≈ 80 steps."""
    ours, ref = make_env("quadruped_stand", 0), _exorl_stack("quadruped_stand")
    ours.task.random.seed(3), ref.task.random.seed(3)
    ours.reset(), ref.reset()
    rng = np.random.default_rng(1)
    for _ in range(300):
        a = rng.uniform(-1, 1, 12).astype(np.float32)
        ts_ours, ts_ref = ours.step(a), ref.step(a)
        assert ts_ours.reward == ts_ref.reward
    assert np.array_equal(ours.physics.get_state(), ref.physics.get_state())


def test_quadruped_action_is_mapped_onto_each_actuators_range():
    env = make_env("quadruped_stand", 0)
    env.reset()
    rng = ctrl_ranges(env.physics)
    assert {tuple(r) for r in rng} == {(-1.0, 1.0), (-1.0, 1.1), (-0.8, 0.8)}
    a = np.linspace(-1.0, 1.0, 12).astype(np.float32)
    env.step(a)
    expected = rng[:, 0] + (a + 1.0) * (rng[:, 1] - rng[:, 0]) / 2.0  # ctrl = lo + (a + 1)(hi − lo)/2
    np.testing.assert_allclose(env.physics.data.ctrl, expected, rtol=0, atol=1e-6)  # float32 bounds and result
    env.step(np.ones(12, np.float32))  # the top of [−1, 1] reaches the top of every range (a raw 1 would be 0.8)
    np.testing.assert_allclose(env.physics.data.ctrl, rng[:, 1], atol=1e-6)
    env.step(-np.ones(12, np.float32))
    np.testing.assert_allclose(env.physics.data.ctrl, rng[:, 0], atol=1e-6)


@pytest.mark.parametrize("task", ["walker_walk", "maze_reach_top_left"])
def test_unit_ranges_pass_a_float32_action_through_bit_for_bit(task):
    env = make_env(task, 0)
    env.reset()
    assert not needs_scaling(env.physics)
    a = np.random.default_rng(0).uniform(-1, 1, env.action_spec().shape).astype(np.float32)
    env.step(a)
    assert np.array_equal(env.physics.data.ctrl, a.astype(np.float64))


def test_domain_specs_know_which_domains_scale():
    for short in ("walker", "quadruped", "maze"):
        dom = get_domain(short)
        env = dom.make(dom.default_task, 0)
        assert dom.scaled_actions == needs_scaling(env.physics)


def _slide_along_wall(env, frictionless: bool) -> float:
    """y travelled by a mass pressed against the cross's vertical arm while pushed along it."""
    if frictionless:
        env.physics.model.geom_condim[:] = 1
    env.reset()
    with env.physics.reset_context():
        env.physics.data.qpos[:] = [-0.035, -0.1]
    y0 = float(env.physics.data.qpos[1])
    for _ in range(50):
        env.step(np.array([1.0, 0.5], np.float32))
    assert env.physics.data.qpos[0] < -0.02 - 0.009  # still against the wall, not through it
    return float(env.physics.data.qpos[1]) - y0


def test_maze_walls_have_default_contact_friction():
    env = make_env("maze_reach_top_left", 0)
    wall = env.physics.model.name2id("cross_ns", "geom")
    assert env.physics.model.geom_condim[wall] == 3 and env.physics.model.geom_friction[wall][0] == 1.0
    with_friction = _slide_along_wall(env, frictionless=False)
    without = _slide_along_wall(make_env("maze_reach_top_left", 0), frictionless=True)
    assert 0 < with_friction < 0.8 * without  # the pressed mass is slowed by the wall
