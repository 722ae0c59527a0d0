"""Environments and costs: the 13 paper tasks, custom dm_control tasks, the velocity cost, relabelling."""

from fbconstrain.envs.tasks import (
    DOMAINS,
    DomainSpec,
    TaskSpec,
    all_tasks,
    flatten_obs,
    get_domain,
    get_task,
    make_env,
)

__all__ = [
    "DOMAINS",
    "DomainSpec",
    "TaskSpec",
    "all_tasks",
    "flatten_obs",
    "get_domain",
    "get_task",
    "make_env",
]
