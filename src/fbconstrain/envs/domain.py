"""What a domain is: its facts in one object, declared by the domain's own module (as dm_control's suite
modules own their tasks). ``envs/walker.py``, ``envs/quadruped.py`` and ``envs/maze.py`` each define ``DOMAIN``;
``envs/tasks.py`` collects them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional

import numpy as np
from dm_control.rl import control


@dataclass(frozen=True)
class DomainSpec:
    """A domain: dimensions, episode length, its speed (the cost's) and default speed limit, its tasks with their
    reward descriptions, and where the FB presets depart for it."""

    name: str  # dm_control's domain name (``point_mass_maze``)
    short: str  # the name in task names, ids and flags (``maze``)
    obs_dim: int
    act_dim: int
    state_dim: int
    episode_length: int
    speed_limit: float  # default v_max (m/s) of the velocity cost: the rule of docs/tasks-and-costs.md
    speed_definition: str
    speed: Callable[[Any], float]  # the speed (m/s) of a physics state, what the cost compares with v_max
    tasks: tuple[str, ...]
    descriptions: Mapping[str, tuple[str, str]]  # task → (one-line reward description, dm_control or custom)
    default_task: str  # environment used for reward-free collection (its reset distribution)
    make: Callable[[str, Optional[int]], control.Environment]
    scaled_actions: bool = False  # [−1, 1] actions are mapped onto control ranges other than [−1, 1] (ExORL)
    preset_changes: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)  # preset → FB spec fields
    make_uniform: Optional[Callable[[str, Optional[int]], control.Environment]] = None  # starts anywhere (collection)
    place_task: Optional[Callable[[Any, str], None]] = None  # set a task into the physics before reading a reward
    rooms: Optional[tuple[str, ...]] = None  # named regions of the state space a dataset summary counts
    room_of: Optional[Callable[[np.ndarray], np.ndarray]] = None  # (n, 2) positions → room index
    # named readings of a physics state that costs read besides speed, state, qpos, qvel (envs/costs.py)
    features: Mapping[str, Callable[[Any], Any]] = field(default_factory=dict)
