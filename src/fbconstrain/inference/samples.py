"""Reward- and cost-labelled samples of ρ for the task embeddings (eq. 6), relabelled from physics.

The samples come from the model's training dataset when it is in the registry, else from the
reward-inference sample stored inside the model checkpoint (group ``sample``: next_obs, action,
next_physics), so a shipped model works on a fresh clone without its dataset.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from fbconstrain.data.dataset import load_dataset
from fbconstrain.envs import TaskSpec, get_task
from fbconstrain.envs.costs import Cost
from fbconstrain.envs.relabel import Relabeller
from fbconstrain.errors import DataError, DomainMismatchError, RegistryError
from fbconstrain.fb.checkpoint import SAMPLE_GROUP, read_sample
from fbconstrain.inference.spec import SessionSpec, default
from fbconstrain.registry import Entry, Registry


@dataclass
class LabelledSamples:
    """Next-states with their task reward and cost."""

    next_obs: np.ndarray
    rewards: np.ndarray
    costs: np.ndarray
    source: str  # dataset id, or "<model id>/sample"
    speed_limit: Optional[float]  # the velocity cost's limit (None for another cost)
    cost: str = ""  # the cost's canonical spec (envs/costs.py)


def model_transitions(registry: Registry, model: Entry) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(next_obs, action, next_physics, source) of the model's data: its dataset when the registry has it,
    else the sample stored in the checkpoint."""
    dataset_id = next((i for i in model.inputs if i.startswith("ds-")), None)
    if dataset_id is not None:
        try:
            data = load_dataset(registry, dataset_id).transitions()
            return data.next_obs, data.action, data.next_physics, dataset_id
        except RegistryError:
            pass
    next_obs, action, next_physics = read_sample(registry, model)
    return next_obs, action, next_physics, f"{model.id}/{SAMPLE_GROUP}"


def labelled_samples(registry: Registry, model: Entry, task_name: "str | TaskSpec", *, samples: int = default(SessionSpec, "samples"),
                     cost: "Cost | float | None" = None, seed: int = 0) -> LabelledSamples:
    """Up to ``samples`` labelled next-states of the model's data distribution for one task and cost (a
    number: the velocity cost's speed limit; None: the domain's velocity cost)."""
    task = get_task(task_name)
    if task.domain != model.domain:
        raise DomainMismatchError(f"task {task.name} is of domain {task.domain}, but model {model.id} "
                                  f"was trained on {model.domain}")
    if samples < 1:
        raise DataError(f"samples must be ≥ 1, got {samples}")
    next_obs, action, next_physics, source = model_transitions(registry, model)
    rng = np.random.default_rng(seed)
    if len(next_obs) > samples:
        idx = np.sort(rng.choice(len(next_obs), size=samples, replace=False))
        next_obs, action, next_physics = next_obs[idx], action[idx], next_physics[idx]
    relabeller = Relabeller(task, cost)
    rewards, costs = relabeller.reward_cost(next_physics, action)
    return LabelledSamples(next_obs.astype(np.float32), rewards, costs, source, relabeller.speed_limit,
                           relabeller.cost.spec)
