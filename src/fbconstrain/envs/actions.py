"""Policy actions in [−1, 1], as ExORL's ``dmc.make`` presents every domain (docs/tasks-and-costs.md).

ExORL stacks two wrappers on every suite environment, in this order (inside to outside): an action-dtype
wrapper that presents a float32 action spec (bounds cast to float32) and hands the wrapped environment its
own float64, then dm_control's ``action_scale`` wrapper mapping a ∈ [−1, 1]ᵏ onto those float32 bounds,
ctrl = lo + (hi − lo)/2 · (a + 1), cast back to the float32 spec. :func:`unit_actions` builds exactly that
stack, so the control MuJoCo receives is bit for bit what ExORL's environments give it (tests/test_envs_actions.py
checks it against the stack assembled from dm_control's own wrapper), and :func:`to_ctrl` repeats the same
arithmetic on stored actions for relabelling. Policies hand over float32 actions, as ExORL's agents do.
"""

from __future__ import annotations

from typing import Any

import dm_env
import numpy as np
from dm_control.suite.wrappers import action_scale
from dm_env import specs

# Dataset metadata value naming this convention; datasets without it predate it (docs/data.md).
ACTION_MAP = "unit-to-ctrlrange"
UNIT = (-1.0, 1.0)  # the action range every policy and dataset uses


class Float32Actions(dm_env.Environment):
    """ExORL's action-dtype wrapper: a float32 action spec outside, the wrapped env's own dtype inside."""

    def __init__(self, env: Any):
        self._env = env
        inner = env.action_spec()
        self._spec = specs.BoundedArray(inner.shape, np.float32, inner.minimum, inner.maximum, "action")

    def step(self, action: Any) -> dm_env.TimeStep:
        return self._env.step(np.asarray(action).astype(self._env.action_spec().dtype))

    def reset(self) -> dm_env.TimeStep:
        return self._env.reset()

    def action_spec(self) -> specs.BoundedArray:
        return self._spec

    def observation_spec(self) -> Any:
        return self._env.observation_spec()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)


def ctrl_ranges(physics: Any) -> np.ndarray:
    """(act_dim, 2) control range of each actuator, [−inf, inf] where the actuator is not limited."""
    lo_hi = np.array(physics.model.actuator_ctrlrange, dtype=np.float64).reshape(-1, 2)
    limited = np.asarray(physics.model.actuator_ctrllimited, dtype=bool).reshape(-1)
    lo_hi[~limited] = (-np.inf, np.inf)
    return lo_hi


def needs_scaling(physics: Any) -> bool:
    """Whether any actuator's range differs from [−1, 1] (the affine map is then more than a float32 round trip)."""
    return not bool(np.all(ctrl_ranges(physics) == UNIT))


def unit_actions(env: Any) -> Any:
    """``env`` taking [−1, 1] actions through ExORL's wrapper stack (float32 spec, then ``action_scale``)."""
    return action_scale.Wrapper(Float32Actions(env), minimum=UNIT[0], maximum=UNIT[1])


def to_ctrl(action: np.ndarray, physics: Any) -> np.ndarray:
    """The float64 controls MuJoCo receives for [−1, 1] actions (…, act_dim) under :func:`unit_actions`:
    ``action_scale``'s map with its operands as the stack holds them (float32 bounds, 0-d float64 unit range)."""
    rng = ctrl_ranges(physics)
    lo, hi = rng[:, 0].astype(np.float32), rng[:, 1].astype(np.float32)
    minimum, maximum = np.array(UNIT[0]), np.array(UNIT[1])
    scale = (hi - lo) / (maximum - minimum)
    a = np.asarray(action, dtype=np.float32)
    return (lo + scale * (a - minimum)).astype(np.float32).astype(np.float64)
