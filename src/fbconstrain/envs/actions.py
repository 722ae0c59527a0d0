"""Policy actions in [−1, 1], as ExORL's ``dmc.make`` presents every domain (docs/tasks-and-costs.md).

ExORL wraps each environment in dm_control's ``action_scale`` wrapper, so an action a ∈ [−1, 1]ᵏ reaches
MuJoCo as ctrl = lo + (a + 1)·(hi − lo)/2 per actuator (its ``ctrlrange``). We apply the same wrapper where
it changes something (the quadruped: hips [−1, 1.1], knees [−0.8, 0.8]) and leave an environment whose
ranges are all [−1, 1] unwrapped, so that there the stored float32 action is bit for bit what the physics
sees (the relabel-vs-live tests rely on that; the wrapper would add float64 rounding, −1 + (a + 1)).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.suite.wrappers import action_scale

# Dataset metadata value naming this convention; datasets without it predate it (docs/data.md).
ACTION_MAP = "unit-to-ctrlrange"


def ctrl_ranges(physics: Any) -> np.ndarray:
    """(act_dim, 2) control range of each actuator, [−inf, inf] where the actuator is not limited."""
    lo_hi = np.array(physics.model.actuator_ctrlrange, dtype=np.float64).reshape(-1, 2)
    limited = np.asarray(physics.model.actuator_ctrllimited, dtype=bool).reshape(-1)
    lo_hi[~limited] = (-np.inf, np.inf)
    return lo_hi


def _is_unit(ranges: np.ndarray) -> bool:
    return bool(np.all(ranges == (-1.0, 1.0)))


def needs_scaling(physics: Any) -> bool:
    """Whether any actuator's range differs from [−1, 1] (then [−1, 1] actions must be mapped onto it)."""
    return not _is_unit(ctrl_ranges(physics))


def unit_actions(env: Any) -> Any:
    """``env`` taking actions in [−1, 1] mapped affinely onto the control ranges (ExORL's dmc.make)."""
    if not needs_scaling(env.physics):
        return env
    return action_scale.Wrapper(env, minimum=-1.0, maximum=1.0)


def to_ctrl(action: np.ndarray, physics: Any) -> np.ndarray:
    """The control MuJoCo receives for a [−1, 1] action under :func:`unit_actions` (the same affine map)."""
    rng = ctrl_ranges(physics)
    a = np.asarray(action, dtype=np.float64)
    if _is_unit(rng):
        return a
    return rng[:, 0] + (rng[:, 1] - rng[:, 0]) / 2.0 * (a + 1.0)
