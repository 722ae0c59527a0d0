"""The task registry: three domains, the paper's 13 tasks, their dimensions, rewards and cost limits.

CLI task names are ``<domain>_<task>`` (``walker_run``, ``quadruped_roll_fast``, ``maze_reach_top_left``);
``maze`` is the short name of the ``point_mass_maze`` domain.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from dm_control.rl import control

from fbconstrain.envs import maze, quadruped, walker
from fbconstrain.envs.cost import DEFAULT_SPEED_LIMITS
from fbconstrain.errors import UnknownTaskError, near_miss


@dataclass(frozen=True)
class DomainSpec:
    """A domain: dimensions, episode length, default speed limit and its tasks."""

    name: str
    short: str
    obs_dim: int
    act_dim: int
    state_dim: int
    episode_length: int
    speed_limit: float
    speed_definition: str
    tasks: tuple[str, ...]
    default_task: str  # environment used for reward-free collection (its reset distribution)
    make: Callable[[str, int | None], control.Environment]
    scaled_actions: bool = False  # [−1, 1] actions are mapped onto control ranges other than [−1, 1] (ExORL)


@dataclass(frozen=True)
class TaskSpec:
    """A task: CLI name, domain, the domain's own task name, a one-line reward description."""

    name: str
    domain: str
    task: str
    description: str
    source: str  # "dm_control" or "custom"


_DESCRIPTIONS = {
    ("walker", "stand"): ("torso height ≥ 1.2 m and upright (dm_control)", "dm_control"),
    ("walker", "walk"): ("stand × forward speed ≥ 1 m/s (dm_control)", "dm_control"),
    ("walker", "run"): ("stand × forward speed ≥ 8 m/s (dm_control)", "dm_control"),
    ("walker", "flip"): ("stand × torso angular momentum about y ≥ 5 (URLB)", "custom"),
    ("quadruped", "stand"): ("torso upright (URLB)", "custom"),
    ("quadruped", "roll"): ("upright × torso speed ≥ 0.5 m/s (URLB)", "custom"),
    ("quadruped", "roll_fast"): ("upright × torso speed ≥ 5 m/s (URLB)", "custom"),
    ("quadruped", "jump"): ("upright × centre-of-mass height ≥ 1 m (URLB)", "custom"),
    ("quadruped", "escape"): ("upright(20°) × distance from origin ≥ 30 m, flat floor (dm_control reward)", "custom"),
    ("point_mass_maze", "reach_top_left"): ("reach goal (−0.15, 0.15), start room; small-control bonus", "custom"),
    ("point_mass_maze", "reach_top_right"): ("reach goal (0.15, 0.15); small-control bonus", "custom"),
    ("point_mass_maze", "reach_bottom_left"): ("reach goal (−0.15, −0.15); small-control bonus", "custom"),
    ("point_mass_maze", "reach_bottom_right"): ("reach goal (0.15, −0.15), farthest room; small-control bonus", "custom"),
}

DOMAINS: dict[str, DomainSpec] = {
    "walker": DomainSpec(
        name="walker", short="walker", obs_dim=24, act_dim=6, state_dim=18, episode_length=1000,
        speed_limit=DEFAULT_SPEED_LIMITS["walker"],
        speed_definition="|horizontal velocity of the torso subtree| (m/s)",
        tasks=("stand", "walk", "run", "flip"), default_task="stand", make=walker.make,
    ),
    "quadruped": DomainSpec(
        name="quadruped", short="quadruped", obs_dim=78, act_dim=12, state_dim=57, episode_length=1000,
        speed_limit=DEFAULT_SPEED_LIMITS["quadruped"],
        speed_definition="‖planar velocity of the torso‖ (m/s)",
        tasks=("stand", "roll", "roll_fast", "jump", "escape"), default_task="stand", make=quadruped.make,
        scaled_actions=True,
    ),
    "point_mass_maze": DomainSpec(
        name="point_mass_maze", short="maze", obs_dim=4, act_dim=2, state_dim=4, episode_length=1000,
        speed_limit=DEFAULT_SPEED_LIMITS["point_mass_maze"],
        speed_definition="‖(vx, vy)‖ of the point mass (m/s)",
        tasks=("reach_top_left", "reach_top_right", "reach_bottom_left", "reach_bottom_right"),
        default_task="reach_top_left", make=maze.make,
    ),
}
_ALIASES = {"maze": "point_mass_maze", "point_mass_maze": "point_mass_maze", "walker": "walker",
            "quadruped": "quadruped"}


def did_you_mean(name: object, choices: list[str]) -> str:
    """`` (did you mean 'walker_run'?)`` for a near miss among ``choices`` (difflib), else ``""``."""
    return near_miss(name, choices)


def get_domain(name: str) -> DomainSpec:
    """Domain by name or short name (``maze``); raises :class:`UnknownTaskError`."""
    key = _ALIASES.get(str(name).strip().lower())
    if key is None:
        raise UnknownTaskError(f"unknown domain {name!r}{did_you_mean(name, list(_ALIASES))}; choose one of "
                               "walker, quadruped, maze")
    return DOMAINS[key]


def all_tasks() -> list[TaskSpec]:
    """The 13 paper tasks, in the paper's order."""
    out = []
    for dom in DOMAINS.values():
        for task in dom.tasks:
            desc, source = _DESCRIPTIONS[(dom.name, task)]
            out.append(TaskSpec(name=f"{dom.short}_{task}", domain=dom.name, task=task, description=desc,
                                source=source))
    return out


_TASKS = {t.name: t for t in all_tasks()}


def get_task(name: "str | TaskSpec") -> TaskSpec:
    """Task by CLI name (``walker_run``, ``maze_reach_top_left``; ``point_mass_maze_…`` also accepted); a
    :class:`TaskSpec` is returned as it is (the name is parsed once, at the boundary)."""
    if isinstance(name, TaskSpec):
        return name
    key = str(name).strip().lower()
    if key.startswith("point_mass_maze_"):
        key = "maze_" + key[len("point_mass_maze_"):]
    if key not in _TASKS:
        raise UnknownTaskError(f"unknown task {name!r}{did_you_mean(key, list(_TASKS))}; run `fbc tasks` to list "
                               "the 13 tasks")
    return _TASKS[key]


def make_env(task_name: str, seed: int | None = None) -> control.Environment:
    """A fresh dm_control environment for a task; ``seed`` drives its reset distribution."""
    task = get_task(task_name)
    return DOMAINS[task.domain].make(task.task, seed)


def make_domain_env(domain: str, seed: int | None = None) -> control.Environment:
    """The domain's default-task environment (reward-free collection uses its reset distribution)."""
    spec = get_domain(domain)
    return spec.make(spec.default_task, seed)


def flatten_obs(observation: dict) -> np.ndarray:
    """Concatenate a dm_control observation dict (in its key order) into one float32 vector."""
    return np.concatenate([np.asarray(v, dtype=np.float32).reshape(-1) for v in observation.values()])
