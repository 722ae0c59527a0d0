"""Walker domain: dm_control's stand, walk and run unchanged, plus URLB's flip (docs/design.md B4)."""

from __future__ import annotations

from dm_control.rl import control
from dm_control.suite import walker
from dm_control.utils import rewards

from fbconstrain.envs.actions import unit_actions

SPIN_SPEED = 5.0  # rad/s·(kg m²) target angular momentum of the torso subtree for flip


class Flip(walker.PlanarWalker):
    """flip = stand_reward · (5·move + 1)/6, move = tol(torso angular momentum about y, [5, ∞), margin 5)."""

    def __init__(self, random=None):
        super().__init__(move_speed=0, random=random)

    def get_reward(self, physics: walker.Physics) -> float:
        stand_reward = super().get_reward(physics)  # move_speed 0 → the stand reward
        angmom = physics.named.data.subtree_angmom["torso"][1]
        move = rewards.tolerance(angmom, bounds=(SPIN_SPEED, float("inf")), margin=SPIN_SPEED,
                                 value_at_margin=0, sigmoid="linear")
        return float(stand_reward * (5 * move + 1) / 6)


def make(task: str, seed: int | None = None) -> control.Environment:
    """A walker environment (1000 control steps of 0.025 s); its controls are already [−1, 1] (no wrapper)."""
    if task == "flip":
        physics = walker.Physics.from_xml_string(*walker.get_model_and_assets())
        env = control.Environment(physics, Flip(random=seed), time_limit=walker._DEFAULT_TIME_LIMIT,
                                  control_timestep=walker._CONTROL_TIMESTEP)
    else:
        env = getattr(walker, task)(random=seed)
    return unit_actions(env)
