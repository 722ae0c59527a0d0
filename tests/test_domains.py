"""Each domain declares its facts once, in its own module (envs/walker.py, envs/quadruped.py, envs/maze.py)."""

import numpy as np
import pytest

from fbconstrain.data.summary import room_counts
from fbconstrain.envs import DOMAINS, all_tasks, get_domain, get_task, make_env
from fbconstrain.envs import maze, quadruped, walker
from fbconstrain.envs.cost import speed, step_cost
from fbconstrain.envs.tasks import default_limits_text
from fbconstrain.fb.presets import describe, preset_values
from fbconstrain.registry import Registry


def test_the_domains_are_the_modules_own_declarations_in_the_papers_order():
    assert list(DOMAINS.values()) == [walker.DOMAIN, quadruped.DOMAIN, maze.DOMAIN]
    assert [t.name for t in all_tasks()][:4] == ["walker_stand", "walker_walk", "walker_run", "walker_flip"]
    assert len(all_tasks()) == 13
    for dom in DOMAINS.values():
        assert set(dom.descriptions) == set(dom.tasks)  # every task described, nothing else
        assert get_domain(dom.short) is dom and get_domain(dom.name) is dom


def test_an_id_names_the_domain_by_its_short_name():
    for dom in DOMAINS.values():
        assert Registry.new_id("model", dom.name).startswith(f"fb-{dom.short}-")


def test_a_task_is_parsed_once_and_its_full_domain_name_is_a_prefix_too():
    task = get_task("maze_reach_top_left")
    assert get_task(task) is task  # an object passes through
    assert get_task("point_mass_maze_reach_top_left") is task


def test_the_speed_is_the_domains_own_and_the_limits_text_lists_each_default():
    env = make_env("maze_reach_top_left", seed=0)
    env.reset()
    with env.physics.reset_context():
        env.physics.data.qvel[:2] = (0.03, 0.04)
    dom = get_domain("maze")
    assert speed(env.physics, dom) == pytest.approx(0.05) == dom.speed(env.physics)
    assert step_cost(env.physics, dom, 0.049) == 1.0 and step_cost(env.physics, dom, 0.051) == 0.0
    assert default_limits_text() == "walker 1.2, quadruped 0.35, maze 0.014"


def test_presets_depart_where_a_domain_declares_it():
    assert (preset_values("paper", "maze")["latent_dim"], preset_values("paper", "maze")["gamma"]) == (100, 0.99)
    assert (preset_values("paper", "walker")["latent_dim"], preset_values("paper", "walker")["gamma"]) == (50, 0.98)
    assert preset_values("tiny", "maze")["gamma"] == 0.99 and preset_values("tiny", "quadruped")["gamma"] == 0.98
    assert preset_values("cpu", "maze")["gamma"] == 0.98 and preset_values("cpu", "maze")["latent_dim"] == 50
    assert describe("latent_dim", 50) == "Presets: paper 50 (maze 100); cpu 50; tiny 8."


def test_room_counts_read_the_domains_rooms():
    xy = np.array([[-0.1, 0.1], [0.1, 0.1], [-0.1, -0.1], [0.1, -0.1], [0.2, -0.2]])
    assert room_counts(xy, get_domain("maze")).tolist() == [1, 1, 1, 2]
    assert get_domain("walker").rooms is None
