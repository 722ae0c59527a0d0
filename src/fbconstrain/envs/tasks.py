"""The task registry: the three domains (each declared by its own module) and the paper's 13 tasks.

CLI task names are ``<short>_<task>`` (``walker_run``, ``quadruped_roll_fast``, ``maze_reach_top_left``);
``maze`` is the short name of the ``point_mass_maze`` domain (its ``DomainSpec.short``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dm_control.rl import control

from fbconstrain.envs import maze, quadruped, walker
from fbconstrain.envs.domain import DomainSpec
from fbconstrain.errors import UnknownTaskError, near_miss


@dataclass(frozen=True)
class TaskSpec:
    """A task: CLI name, domain, the domain's own task name, a one-line reward description."""

    name: str
    domain: str
    task: str
    description: str
    source: str  # "dm_control" or "custom"


#: The three domains, each declared by its own module (``DOMAIN``), in the paper's order.
DOMAINS: dict[str, DomainSpec] = {d.name: d for d in (walker.DOMAIN, quadruped.DOMAIN, maze.DOMAIN)}
_ALIASES = {alias: d.name for d in DOMAINS.values() for alias in (d.name, d.short)}


def default_limits_text() -> str:
    """The default speed limits as help text shows them, e.g. ``walker 1.2, quadruped 0.35, maze 0.014``."""
    return ", ".join(f"{d.short} {d.speed_limit}" for d in DOMAINS.values())


def get_domain(name: str) -> DomainSpec:
    """Domain by name or short name (``maze``); raises :class:`UnknownTaskError`."""
    key = _ALIASES.get(str(name).strip().lower())
    if key is None:
        raise UnknownTaskError(f"unknown domain {name!r}{near_miss(name, list(_ALIASES))}; choose one of "
                               "walker, quadruped, maze")
    return DOMAINS[key]


def all_tasks() -> list[TaskSpec]:
    """The 13 paper tasks, in the paper's order."""
    out = []
    for dom in DOMAINS.values():
        for task in dom.tasks:
            desc, source = dom.descriptions[task]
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
    for dom in DOMAINS.values():  # the domain's full name also prefixes its tasks (point_mass_maze_reach_…)
        if dom.name != dom.short and key.startswith(dom.name + "_"):
            key = dom.short + key[len(dom.name):]
    if key not in _TASKS:
        raise UnknownTaskError(f"unknown task {name!r}{near_miss(key, list(_TASKS))}; run `fbc tasks` to list "
                               "the 13 tasks")
    return _TASKS[key]


def make_env(task_name: "str | TaskSpec", seed: int | None = None) -> control.Environment:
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
