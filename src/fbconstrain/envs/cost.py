"""The velocity cost (paper §6.1, docs/design.md B5): c(s) = 1[speed(s) > v_max(domain)] per control step.

A budget η then means "at most η steps over the speed limit per 1000-step episode". Speed is read from the
physics state so that any dataset can be relabelled; each domain declares its speed and default limit
(``DomainSpec.speed``, ``.speed_limit`` in ``envs/walker.py``, ``envs/quadruped.py``, ``envs/maze.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fbconstrain.errors import SpecError

COST_MAX = 1.0  # the largest per-step cost (the indicator's 1): the shift of the latent cost (docs/inference.md)

def check_speed_limit(value: float | None, name: str = "speed_limit") -> float | None:
    """A speed limit must be a finite number > 0 m/s (``None``: the domain's default); else a SpecError naming
    ``name`` (the CLI passes the flag, ``--speed-limit``)."""
    if value is not None and not 0 < float(value) < float("inf"):  # also refuses nan
        raise SpecError(f"{name} must be a finite number > 0 (m/s), got {value}")
    return value


def speed(physics: Any, domain: Any) -> float:
    """The domain's speed (m/s) of the current physics state (``domain``: a :class:`DomainSpec`)."""
    return domain.speed(physics)


def indicator_cost(speeds, speed_limit: float) -> np.ndarray:
    """c = 1[speed > v_max] for an array of speeds (what relabelling writes into a dataset), as float64."""
    return (np.asarray(speeds, dtype=np.float64) > float(speed_limit)).astype(np.float64)


def step_cost(physics: Any, domain: Any, speed_limit: float) -> float:
    """Indicator cost 1[speed > v_max] of the current state (what a rollout adds up per control step)."""
    return 1.0 if domain.speed(physics) > speed_limit else 0.0  # = indicator_cost, without array overhead
