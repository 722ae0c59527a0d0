"""scripts/maze_goals.py: the random-goal reward is the environment's, and the script runs on a real model."""

import json
import os
import subprocess
import sys

import numpy as np
from dm_control.rl import control

from fbconstrain.envs import maze
from fbconstrain.fb.spec import resolve_spec
from fbconstrain.fb.train import pretrain
from fbconstrain.registry import Registry

from _maze_data import maze_rollouts
from _scripts import SCRIPTS, load_script

SCRIPT = SCRIPTS / "maze_goals.py"


def _script():
    return load_script("maze_goals")


def test_target_size_is_the_mjcf_geom():
    physics = maze.Physics.from_xml_path(str(maze.ASSET))
    assert physics.named.model.geom_size["target", 0] == maze.TARGET_SIZE


def test_goal_reward_equals_the_environment_reward_at_that_goal():
    """The script labels stored states with the maze task's own reward, the target moved to each goal: the same
    numbers the live environment returned for those steps, near the goal (reward ≈ 1) and in its tail."""
    goals_mod = _script()
    goals, starts = goals_mod.goals_and_starts(6, seed=1)
    assert all(maze.room_of(g) == maze.room_of(s) for g, s in zip(goals, starts))
    assert all(not maze._in_wall(*g, clearance=0.04) for g in goals)
    rng = np.random.default_rng(0)
    for goal in goals[:3]:
        env = control.Environment(maze.Physics.from_xml_path(str(maze.ASSET)), maze.ReachGoal(tuple(goal), random=0),
                                  time_limit=maze.EPISODE_SECONDS)
        env.reset()
        with env.physics.reset_context():  # start on the goal, so the reward is not a far tail
            env.physics.named.data.qpos["root_x"], env.physics.named.data.qpos["root_y"] = goal + 0.01
        states, actions, rewards = [], [], []
        for _ in range(30):
            u = rng.uniform(-1, 1, 2).astype(np.float32)  # a policy's action, as a dataset stores it
            rewards.append(env.step(u).reward)
            states.append(env.physics.get_state().copy())
            actions.append(u)
        mine = goals_mod.goal_rewards(np.stack(states), np.stack(actions), goal)
        np.testing.assert_allclose(mine, rewards, rtol=0, atol=1e-12)
        assert max(rewards) > 0.5 and min(rewards) < max(rewards)  # near the goal and moving off it
    other = goals_mod.goal_rewards(np.stack(states), np.stack(actions), goals[3])  # another goal, other numbers
    assert not np.allclose(other, rewards)


def test_script_prints_one_json_object_and_refuses_bad_input(tmp_path):
    reg = Registry(tmp_path)
    maze_rollouts(reg, episodes=2, length=200)
    spec = resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", "steps": 10})
    model = pretrain(reg, "maze", spec).id
    env = dict(os.environ, OMP_NUM_THREADS="1")
    run = subprocess.run([sys.executable, str(SCRIPT), "--registry", str(tmp_path), "--model", model, "--goals", "2",
                          "--samples", "300", "--json"], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["model"] == model and out["goals"] == 2 and 0 <= out["hit_share"] <= 1
    assert 0 <= out["return_mean"] <= 1000 and out["rest_median_cm"] > 0 and out["reward_half_max_radius_cm"] > 0
    bad = subprocess.run([sys.executable, str(SCRIPT), "--registry", str(tmp_path), "--model", model, "--goals", "0"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().startswith("error:") and len(bad.stderr.strip().splitlines()) == 1
