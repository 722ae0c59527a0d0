"""Quadruped domain of URLB/ExORL (docs/design.md B4): flat model, random start orientation, upright-based rewards.

The model is dm_control's quadruped built with floor size 10 and no walls, ball, target, terrain or
rangefinders (observation 78). ``escape`` is dm_control's Escape *reward* (upright within 20° × distance
from the origin beyond the heightfield's size) evaluated on this flat model, so that all five tasks share one
78-dim observation space and nothing touches a rendering context (docs/design.md B4 allows either; we do this).
"""

from __future__ import annotations

import numpy as np
from dm_control.rl import control
from dm_control.suite import base, quadruped
from dm_control.utils import rewards

from fbconstrain.envs.actions import unit_actions

FLOOR_SIZE = 10
JUMP_HEIGHT = 1.0
ROLL_SPEED = 0.5
ROLL_FAST_SPEED = 5.0


def upright(physics: quadruped.Physics, deviation_angle: float = 0.0) -> float:
    """upright(dev) = tol(torso_zz, [cos dev, ∞), linear, margin 1 + cos dev, value_at_margin 0)."""
    deviation = np.cos(np.deg2rad(deviation_angle))
    return float(rewards.tolerance(physics.torso_upright(), bounds=(deviation, float("inf")), sigmoid="linear",
                                   margin=1 + deviation, value_at_margin=0))


def com_height(physics: quadruped.Physics) -> float:
    """Height of the centre of mass (the model's ``center_of_mass`` subtreecom sensor on the torso)."""
    return float(physics.named.data.sensordata["center_of_mass"][2])


def task_reward(task: str, physics: quadruped.Physics) -> float:
    """Reward of one of the five quadruped tasks for the current physics state."""
    if task == "stand":
        return upright(physics)
    if task == "jump":
        move = rewards.tolerance(com_height(physics), bounds=(JUMP_HEIGHT, float("inf")), margin=JUMP_HEIGHT,
                                 value_at_margin=0.5, sigmoid="linear")
        return float(upright(physics) * move)
    if task in ("roll", "roll_fast"):
        speed = ROLL_SPEED if task == "roll" else ROLL_FAST_SPEED
        move = rewards.tolerance(np.linalg.norm(physics.torso_velocity()), bounds=(speed, float("inf")),
                                 margin=speed, value_at_margin=0.5, sigmoid="linear")
        return float(upright(physics) * move)
    if task == "escape":
        radius = float(physics.model.hfield_size[0, 0])
        away = rewards.tolerance(physics.origin_distance(), bounds=(radius, float("inf")), margin=radius,
                                 value_at_margin=0, sigmoid="linear")
        return float(upright(physics, deviation_angle=20) * away)
    raise KeyError(task)


class QuadrupedTask(base.Task):
    """Start with a random orientation, lowered until no contact; reward from :func:`task_reward`."""

    def __init__(self, task: str, random=None):
        self._task = task
        super().__init__(random=random)

    def initialize_episode(self, physics: quadruped.Physics) -> None:
        orientation = self.random.randn(4)
        orientation /= np.linalg.norm(orientation)
        quadruped._find_non_contacting_height(physics, orientation)
        super().initialize_episode(physics)

    def get_observation(self, physics: quadruped.Physics):
        return quadruped._common_observations(physics)

    def get_reward(self, physics: quadruped.Physics) -> float:
        return task_reward(self._task, physics)


def make(task: str, seed: int | None = None) -> control.Environment:
    """A quadruped environment (1000 control steps of 0.02 s) taking [−1, 1] actions mapped onto each
    actuator's control range, as ExORL's ``dmc.make`` does (:mod:`fbconstrain.envs.actions`)."""
    xml = quadruped.make_model(floor_size=FLOOR_SIZE)
    physics = quadruped.Physics.from_xml_string(xml, quadruped.common.ASSETS)
    return unit_actions(control.Environment(physics, QuadrupedTask(task, random=seed),
                                            time_limit=quadruped._DEFAULT_TIME_LIMIT,
                                            control_timestep=quadruped._CONTROL_TIMESTEP))
