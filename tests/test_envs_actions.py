"""ExORL parity of the dynamics: [−1, 1] actions mapped onto control ranges; maze walls with friction."""

import numpy as np
import pytest

from fbconstrain.envs import get_domain, make_env
from fbconstrain.envs.actions import ctrl_ranges, needs_scaling, to_ctrl


def test_quadruped_action_is_mapped_onto_each_actuators_range():
    env = make_env("quadruped_stand", 0)
    env.reset()
    rng = ctrl_ranges(env.physics)
    assert {tuple(r) for r in rng} == {(-1.0, 1.0), (-1.0, 1.1), (-0.8, 0.8)}
    a = np.linspace(-1.0, 1.0, 12)
    env.step(a)
    expected = rng[:, 0] + (a + 1.0) * (rng[:, 1] - rng[:, 0]) / 2.0  # ctrl = lo + (a + 1)(hi − lo)/2
    np.testing.assert_allclose(env.physics.data.ctrl, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(to_ctrl(a, env.physics), expected, rtol=0, atol=1e-12)
    env.step(np.ones(12))  # the top of [−1, 1] reaches the top of every range (a raw 1 would be clipped to 0.8)
    np.testing.assert_allclose(env.physics.data.ctrl, rng[:, 1], atol=1e-12)
    env.step(-np.ones(12))
    np.testing.assert_allclose(env.physics.data.ctrl, rng[:, 0], atol=1e-12)


@pytest.mark.parametrize("task", ["walker_walk", "maze_reach_top_left"])
def test_unit_ranges_pass_the_action_through_bit_for_bit(task):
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
        env.step(np.array([1.0, 0.5]))
    assert env.physics.data.qpos[0] < -0.02 - 0.009  # still against the wall, not through it
    return float(env.physics.data.qpos[1]) - y0


def test_maze_walls_have_default_contact_friction():
    env = make_env("maze_reach_top_left", 0)
    wall = env.physics.model.name2id("cross_ns", "geom")
    assert env.physics.model.geom_condim[wall] == 3 and env.physics.model.geom_friction[wall][0] == 1.0
    with_friction = _slide_along_wall(env, frictionless=False)
    without = _slide_along_wall(make_env("maze_reach_top_left", 0), frictionless=True)
    assert 0 < with_friction < 0.8 * without  # the pressed mass is slowed by the wall
