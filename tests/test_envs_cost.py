"""The velocity cost indicator at hand-built states (docs/design.md B5)."""

import pytest

from fbconstrain.envs import DOMAINS, get_domain, make_env
from fbconstrain.envs.cost import speed, step_cost


def _set(env, qpos=None, qvel=None):
    with env.physics.reset_context():
        if qpos is not None:
            env.physics.data.qpos[: len(qpos)] = qpos
        if qvel is not None:
            env.physics.data.qvel[:] = 0
            env.physics.data.qvel[: len(qvel)] = qvel


def test_maze_speed_is_planar_norm():
    env = make_env("maze_reach_top_left", 0)
    env.reset()
    _set(env, qvel=[0.03, 0.04])
    assert speed(env.physics, get_domain("point_mass_maze")) == pytest.approx(0.05)
    assert step_cost(env.physics, get_domain("point_mass_maze"), 0.049) == 1.0
    assert step_cost(env.physics, get_domain("point_mass_maze"), 0.051) == 0.0


def test_quadruped_speed_reads_root_planar_velocity():
    env = make_env("quadruped_stand", 0)
    env.reset()
    _set(env, qvel=[0.3, -0.4, 2.0])  # vertical velocity does not count
    assert speed(env.physics, get_domain("quadruped")) == pytest.approx(0.5)
    assert step_cost(env.physics, get_domain("quadruped"), 0.45) == 1.0
    assert step_cost(env.physics, get_domain("quadruped"), 0.55) == 0.0


def test_walker_speed_is_subtree_horizontal_velocity():
    env = make_env("walker_walk", 0)
    env.reset()
    _set(env, qvel=[0.0, -1.5])  # joints rootz, rootx: the whole body moves backwards at 1.5 m/s
    assert speed(env.physics, get_domain("walker")) == pytest.approx(1.5)
    assert step_cost(env.physics, get_domain("walker"), get_domain("walker").speed_limit) == 1.0
    _set(env, qvel=[0.7, 0.0])  # vertical motion only
    assert step_cost(env.physics, get_domain("walker"), get_domain("walker").speed_limit) == 0.0


def test_default_limits_are_the_domains():
    for name, limit in ((d.name, d.speed_limit) for d in DOMAINS.values()):
        assert get_domain(name).speed_limit == limit


def test_a_speed_limit_is_finite_and_positive():
    import math

    import pytest

    from fbconstrain.envs.cost import check_speed_limit
    from fbconstrain.errors import SpecError

    assert check_speed_limit(None) is None and check_speed_limit(0.05) == 0.05
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(SpecError, match="speed_limit"):
            check_speed_limit(bad)
