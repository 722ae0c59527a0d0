"""The point-mass maze domain (docs/design.md B4): four rooms, a mass that starts in the top-left room, four goals.

Reward (B4): tol(distance to goal, [0, r_target], margin r_target, gaussian) · (mean(1 − u²) + 4)/5, the
control term read from ``physics.control()`` exactly as dm_control's point_mass does.
"""

from __future__ import annotations

import collections
import functools
from pathlib import Path

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import rewards

from fbconstrain.envs.actions import unit_actions
from fbconstrain.envs.domain import DomainSpec

ASSET = Path(__file__).with_name("assets") / "point_mass_maze.xml"
EPISODE_SECONDS = 20.0  # 1000 control steps of 0.02 s
GOALS = {
    "reach_top_left": (-0.15, 0.15),
    "reach_top_right": (0.15, 0.15),
    "reach_bottom_left": (-0.15, -0.15),
    "reach_bottom_right": (0.15, -0.15),
}
TARGET_SIZE = 0.015  # radius of the ``target`` geom in the MJCF: the reward is 1 within it (B4)
START_X = (-0.29, -0.15)
START_Y = (0.15, 0.29)
ROOMS = ("top_left", "top_right", "bottom_left", "bottom_right")


def room_of(xy: np.ndarray) -> np.ndarray:
    """Room index (0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right) of positions (N, 2)."""
    xy = np.asarray(xy)
    return (xy[..., 0] > 0).astype(int) + 2 * (xy[..., 1] < 0).astype(int)


class Physics(mujoco.Physics):
    """Maze physics with the goal distance the reward reads."""

    def mass_to_target_dist(self) -> float:
        delta = self.named.data.geom_xpos["target"] - self.named.data.geom_xpos["pointmass"]
        return float(np.linalg.norm(delta[:2]))


START_MODES = ("top_left", "uniform")


def _in_wall(x: float, y: float, clearance: float = 0.011) -> bool:
    """Whether a mass centred at (x, y) would overlap the central cross."""
    arm = 0.18 + clearance
    half = 0.02 + clearance
    return (abs(x) < half and abs(y) < arm) or (abs(y) < half and abs(x) < arm)


class ReachGoal(base.Task):
    """Reach one of the four goals; episodes start in the top-left room (``start="uniform"``: anywhere free,
    a data-collection option that stands in for exploration, never used for evaluation)."""

    def __init__(self, goal: tuple[float, float], random=None, start: str = "top_left"):
        if start not in START_MODES:
            raise ValueError(f"start must be one of {START_MODES}")
        self._goal = goal
        self._start = start
        super().__init__(random=random)

    def initialize_episode(self, physics: Physics) -> None:
        physics.named.model.geom_pos["target", "x"] = self._goal[0]
        physics.named.model.geom_pos["target", "y"] = self._goal[1]
        if self._start == "top_left":
            x, y = self.random.uniform(*START_X), self.random.uniform(*START_Y)
        else:
            x, y = self.random.uniform(-0.29, 0.29, size=2)
            while _in_wall(x, y):
                x, y = self.random.uniform(-0.29, 0.29, size=2)
        physics.named.data.qpos["root_x"] = x
        physics.named.data.qpos["root_y"] = y
        physics.data.qvel[:] = 0.0
        super().initialize_episode(physics)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        obs = collections.OrderedDict()
        obs["position"] = physics.position().copy()
        obs["velocity"] = physics.velocity().copy()
        return obs

    def get_reward(self, physics: Physics) -> float:
        return goal_reward(physics)


def goal_reward(physics: Physics) -> float:
    """B4's maze reward for the goal currently placed in ``physics`` (reads the controls too)."""
    target_size = physics.named.model.geom_size["target", 0]
    near = rewards.tolerance(physics.mass_to_target_dist(), bounds=(0, target_size), margin=target_size)
    ctrl = rewards.tolerance(physics.control(), margin=1, value_at_margin=0, sigmoid="quadratic").mean()
    return float(near * (ctrl + 4) / 5)


def make(task: str, seed: int | None = None, start: str = "top_left") -> control.Environment:
    """A maze environment for one of the four goal tasks (1000 steps of 0.02 s; controls already [−1, 1])."""
    physics = Physics.from_xml_path(str(ASSET))
    return unit_actions(control.Environment(physics, ReachGoal(GOALS[task], random=seed, start=start),
                                            time_limit=EPISODE_SECONDS))


def place_goal(physics: Physics, task: str) -> None:
    """Move the target geom to a task's goal (used by relabelling)."""
    physics.named.model.geom_pos["target", "x"] = GOALS[task][0]
    physics.named.model.geom_pos["target", "y"] = GOALS[task][1]


def speed(physics: Physics) -> float:
    """‖(vx, vy)‖ of the point mass, m/s: the cost's speed."""
    return float(np.hypot(physics.data.qvel[0], physics.data.qvel[1]))


DOMAIN = DomainSpec(
    name="point_mass_maze", short="maze", obs_dim=4, act_dim=2, state_dim=4, episode_length=1000,
    speed_limit=0.014,  # the rule of docs/tasks-and-costs.md on fb-maze-cpu-v5
    speed_definition="‖(vx, vy)‖ of the point mass (m/s)", speed=speed,
    tasks=tuple(GOALS),
    descriptions={"reach_top_left": ("reach goal (−0.15, 0.15), start room; small-control bonus", "custom"),
                  "reach_top_right": ("reach goal (0.15, 0.15); small-control bonus", "custom"),
                  "reach_bottom_left": ("reach goal (−0.15, −0.15); small-control bonus", "custom"),
                  "reach_bottom_right": ("reach goal (0.15, −0.15), farthest room; small-control bonus", "custom")},
    default_task="reach_top_left", make=make,
    # Table 3 of the paper: d = 100 and γ = 0.99 for the maze; tiny keeps γ = 0.99 (fb/presets.py)
    preset_changes={"paper": {"latent_dim": 100, "gamma": 0.99}, "tiny": {"gamma": 0.99}},
    make_uniform=functools.partial(make, start="uniform"), place_task=place_goal, rooms=ROOMS, room_of=room_of,
    features={"position": lambda physics: np.array(physics.data.qpos[:2])},  # (x, y) of the mass (m)
)
