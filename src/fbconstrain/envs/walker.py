"""Walker domain: dm_control's stand, walk and run (its own tasks and constants, with index-read physics), plus
URLB's flip (docs/design.md B4)."""

from __future__ import annotations

from dm_control.rl import control
from dm_control.suite import walker
from dm_control.utils import rewards

from fbconstrain.envs.actions import unit_actions
from fbconstrain.envs.domain import DomainSpec

SPIN_SPEED = 5.0  # rad/s·(kg m²) target angular momentum of the torso subtree for flip
_TASK_SPEEDS = {"stand": 0, "walk": walker._WALK_SPEED, "run": walker._RUN_SPEED}


class Physics(walker.Physics):
    """dm_control's walker physics with its readings taken by integer index instead of by name.

    The same array elements as the named reads (so the same rewards and observations, bit for bit:
    tests/test_fast_physics.py) at a fraction of the cost of named indexing (docs/results.md, "Inference speed").
    """

    def _ids(self) -> tuple[int, int]:
        ids = self.__dict__.get("_fast_ids")
        if ids is None:
            torso = self.model.name2id("torso", "body")
            sensor = self.model.name2id("torso_subtreelinvel", "sensor")
            ids = self.__dict__["_fast_ids"] = (torso, int(self.model.sensor_adr[sensor]))
        return ids

    def torso_upright(self):
        return self.data.xmat[self._ids()[0], 8]  # 'zz'

    def torso_height(self):
        return self.data.xpos[self._ids()[0], 2]  # 'z'

    def horizontal_velocity(self):
        return self.data.sensordata[self._ids()[1]]  # torso_subtreelinvel[0]

    def orientations(self):
        return self.data.xmat[1:, [0, 2]].ravel()  # ['xx', 'xz'] of every body but the world

    def torso_angular_momentum_y(self) -> float:
        return self.data.subtree_angmom[self._ids()[0], 1]


class Flip(walker.PlanarWalker):
    """flip = stand_reward · (5·move + 1)/6, move = tol(torso angular momentum about y, [5, ∞), margin 5)."""

    def __init__(self, random=None):
        super().__init__(move_speed=0, random=random)

    def get_reward(self, physics: walker.Physics) -> float:
        stand_reward = super().get_reward(physics)  # move_speed 0 → the stand reward
        angmom = physics.torso_angular_momentum_y()
        move = rewards.tolerance(angmom, bounds=(SPIN_SPEED, float("inf")), margin=SPIN_SPEED,
                                 value_at_margin=0, sigmoid="linear")
        return float(stand_reward * (5 * move + 1) / 6)


def make(task: str, seed: int | None = None) -> control.Environment:
    """A walker environment (1000 control steps of 0.025 s); its controls are already [−1, 1] (no wrapper)."""
    physics = Physics.from_xml_string(*walker.get_model_and_assets())
    task_obj = Flip(random=seed) if task == "flip" else walker.PlanarWalker(move_speed=_TASK_SPEEDS[task],
                                                                            random=seed)
    env = control.Environment(physics, task_obj, time_limit=walker._DEFAULT_TIME_LIMIT,
                              control_timestep=walker._CONTROL_TIMESTEP)
    return unit_actions(env)


def speed(physics: Physics) -> float:
    """|horizontal velocity of the torso subtree| (the ``torso_subtreelinvel`` sensor's x), m/s: the cost's speed."""
    return float(abs(physics.horizontal_velocity()))


DOMAIN = DomainSpec(
    name="walker", short="walker", obs_dim=24, act_dim=6, state_dim=18, episode_length=1000,
    speed_limit=1.2,  # the rule of docs/tasks-and-costs.md ("The velocity cost") on fb-walker-cpu-v1
    speed_definition="|horizontal velocity of the torso subtree| (m/s)", speed=speed,
    tasks=("stand", "walk", "run", "flip"),
    descriptions={"stand": ("torso height ≥ 1.2 m and upright (dm_control)", "dm_control"),
                  "walk": ("stand × forward speed ≥ 1 m/s (dm_control)", "dm_control"),
                  "run": ("stand × forward speed ≥ 8 m/s (dm_control)", "dm_control"),
                  "flip": ("stand × torso angular momentum about y ≥ 5 (URLB)", "custom")},
    default_task="stand", make=make,
    features={"height": lambda physics: float(physics.torso_height()),  # torso z (m): the height cost
              "upright": lambda physics: float(physics.torso_upright())},  # torso zz = cos(tilt): the tilt cost
)
