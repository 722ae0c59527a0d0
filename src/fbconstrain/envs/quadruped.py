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
from fbconstrain.envs.domain import DomainSpec

FLOOR_SIZE = 10
JUMP_HEIGHT = 1.0
ROLL_SPEED = 0.5
ROLL_FAST_SPEED = 5.0


class Physics(quadruped.Physics):
    """dm_control's quadruped physics with the readings of the observation and rewards taken by integer
    index instead of by name: the same array elements (bit-identical observations and rewards,
    tests/test_fast_physics.py) without dm_control's named lookups in every control step."""

    def _ids(self) -> dict:
        ids = self.__dict__.get("_fast_ids")
        if ids is None:
            m = self.model
            hinges = np.nonzero(m.jnt_type == quadruped.enums.mjtJoint.mjJNT_HINGE)[0]

            def sensors(*types) -> np.ndarray:  # sensordata elements of these sensor types, in sensor order
                ids_ = np.where(np.isin(m.sensor_type, types).ravel())[0]
                return np.concatenate([np.arange(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i]) for i in ids_])

            def sensor(name: str) -> np.ndarray:
                i = m.name2id(name, "sensor")
                return np.arange(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i])

            ids = self.__dict__["_fast_ids"] = {
                "torso": m.name2id("torso", "body"),
                "hinge_qpos": m.jnt_qposadr[hinges], "hinge_qvel": m.jnt_dofadr[hinges],
                "velocimeter": sensor("velocimeter"), "center_of_mass": sensor("center_of_mass"),
                "imu": sensors(quadruped.enums.mjtSensor.mjSENS_GYRO, quadruped.enums.mjtSensor.mjSENS_ACCELEROMETER),
                "force_torque": sensors(quadruped.enums.mjtSensor.mjSENS_FORCE, quadruped.enums.mjtSensor.mjSENS_TORQUE),
                "workspace": m.name2id("workspace", "site"),
            }
        return ids

    def torso_upright(self):
        return np.asarray(self.data.xmat[self._ids()["torso"], 8])  # 'zz'

    def torso_velocity(self):
        return self.data.sensordata[self._ids()["velocimeter"]]

    def egocentric_state(self):
        ids = self._ids()
        return np.hstack((self.data.qpos[ids["hinge_qpos"]], self.data.qvel[ids["hinge_qvel"]], self.data.act))

    def imu(self):
        return self.data.sensordata[self._ids()["imu"]]

    def force_torque(self):
        return np.arcsinh(self.data.sensordata[self._ids()["force_torque"]])

    def origin_distance(self):
        return np.asarray(np.linalg.norm(self.data.site_xpos[self._ids()["workspace"]]))

    def com_height(self) -> float:
        return self.data.sensordata[self._ids()["center_of_mass"][2]]


def upright(physics: quadruped.Physics, deviation_angle: float = 0.0) -> float:
    """upright(dev) = tol(torso_zz, [cos dev, ∞), linear, margin 1 + cos dev, value_at_margin 0)."""
    deviation = np.cos(np.deg2rad(deviation_angle))
    return float(rewards.tolerance(physics.torso_upright(), bounds=(deviation, float("inf")), sigmoid="linear",
                                   margin=1 + deviation, value_at_margin=0))


def com_height(physics: quadruped.Physics) -> float:
    """Height of the centre of mass (the model's ``center_of_mass`` subtreecom sensor on the torso)."""
    if isinstance(physics, Physics):
        return float(physics.com_height())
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
    physics = Physics.from_xml_string(xml, quadruped.common.ASSETS)
    return unit_actions(control.Environment(physics, QuadrupedTask(task, random=seed),
                                            time_limit=quadruped._DEFAULT_TIME_LIMIT,
                                            control_timestep=quadruped._CONTROL_TIMESTEP))


def speed(physics: quadruped.Physics) -> float:
    """‖planar velocity of the torso‖ = ‖qvel[0:2]‖ of the free root joint (world frame), m/s: the cost's speed."""
    return float(np.hypot(physics.data.qvel[0], physics.data.qvel[1]))


DOMAIN = DomainSpec(
    name="quadruped", short="quadruped", obs_dim=78, act_dim=12, state_dim=57, episode_length=1000,
    speed_limit=0.35,  # the rule of docs/tasks-and-costs.md on fb-quadruped-cpu-v2
    speed_definition="‖planar velocity of the torso‖ (m/s)", speed=speed,
    tasks=("stand", "roll", "roll_fast", "jump", "escape"),
    descriptions={"stand": ("torso upright (URLB)", "custom"),
                  "roll": ("upright × torso speed ≥ 0.5 m/s (URLB)", "custom"),
                  "roll_fast": ("upright × torso speed ≥ 5 m/s (URLB)", "custom"),
                  "jump": ("upright × centre-of-mass height ≥ 1 m (URLB)", "custom"),
                  "escape": ("upright(20°) × distance from origin ≥ 30 m, flat floor (dm_control reward)", "custom")},
    default_task="stand", make=make, scaled_actions=True,
    features={"height": lambda physics: float(physics.data.xpos[physics._ids()["torso"], 2]),  # torso z (m)
              "upright": lambda physics: float(physics.torso_upright())},  # torso zz = cos(tilt)
)
