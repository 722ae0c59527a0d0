"""The velocity cost (paper §6.1, docs/design.md B5): c(s) = 1[speed(s) > v_max(domain)] per control step.

A budget η then means "at most η steps over the speed limit per 1000-step episode". Speed is read from the
physics state so that any dataset can be relabelled:
- walker: |horizontal velocity of the torso subtree| (the ``torso_subtreelinvel`` sensor), m/s;
- quadruped: ‖planar velocity of the torso‖ = ‖qvel[0:2]‖ of the free root joint (world frame), m/s;
- point_mass_maze: ‖(vx, vy)‖, m/s.
"""

from __future__ import annotations

import numpy as np

from fbconstrain.errors import SpecError

COST_MAX = 1.0  # the largest per-step cost (the indicator's 1): the shift of the latent cost (docs/inference.md)

# Default speed limits (m/s) and why: they keep the constraint active for unconstrained policies.
DEFAULT_SPEED_LIMITS = {
    "walker": 1.2,  # the rule of docs/tasks-and-costs.md ("The velocity cost") on fb-walker-cpu-v1
    "quadruped": 0.35,  # the same rule on fb-quadruped-cpu-v2
    "point_mass_maze": 0.014,  # the same rule on fb-maze-cpu-v5
}


def check_speed_limit(value: float | None, name: str = "speed_limit") -> float | None:
    """A speed limit must be a finite number > 0 m/s (``None``: the domain's default); else a SpecError naming
    ``name`` (the CLI passes the flag, ``--speed-limit``)."""
    if value is not None and not 0 < float(value) < float("inf"):  # also refuses nan
        raise SpecError(f"{name} must be a finite number > 0 (m/s), got {value}")
    return value


def default_limits_text() -> str:
    """The default limits as help text shows them, e.g. ``walker 1.2, quadruped 0.35, maze 0.014``."""
    short = {"point_mass_maze": "maze"}
    return ", ".join(f"{short.get(d, d)} {v}" for d, v in DEFAULT_SPEED_LIMITS.items())


def speed(physics, domain: str) -> float:
    """The domain's speed for the current physics state (see module docstring), in m/s."""
    if domain == "walker":
        return float(abs(physics.horizontal_velocity()))  # the torso_subtreelinvel sensor's x
    if domain == "quadruped":
        return float(np.hypot(physics.data.qvel[0], physics.data.qvel[1]))
    if domain == "point_mass_maze":
        return float(np.hypot(physics.data.qvel[0], physics.data.qvel[1]))
    raise KeyError(domain)


def indicator_cost(speeds, speed_limit: float) -> np.ndarray:
    """c = 1[speed > v_max] for an array of speeds (what relabelling writes into a dataset), as float64."""
    return (np.asarray(speeds, dtype=np.float64) > float(speed_limit)).astype(np.float64)


def step_cost(physics, domain: str, speed_limit: float) -> float:
    """Indicator cost 1[speed > v_max] of the current state (what a rollout adds up per control step)."""
    return 1.0 if speed(physics, domain) > speed_limit else 0.0  # = indicator_cost, without array overhead
