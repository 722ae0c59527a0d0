"""Which registry dataset a pretraining run trains on."""

from __future__ import annotations

from typing import Any

import numpy as np

from fbconstrain.errors import DataError, DomainMismatchError
from fbconstrain.registry import Entry, Registry


class NoDatasetError(DataError):
    """The registry has no dataset of the domain to train on (``domain``: the domain's short name)."""

    def __init__(self, message: str, domain: str):
        super().__init__(message)
        self.domain = domain


def lookup_domain(name: str) -> Any:
    """The domain ``name`` names (any alias :func:`fbconstrain.envs.get_domain` takes), importing the envs lazily."""
    from fbconstrain.envs import get_domain

    return get_domain(name)


def find_dataset(registry: Registry, domain: str, dataset: str | None = None) -> Entry:
    """The dataset entry to train on: ``dataset`` if given (must be of ``domain``), else the domain's newest."""
    from fbconstrain.data.dataset import latest_dataset

    dom = lookup_domain(domain)
    if dataset is not None:
        entry = registry.resolve(dataset, "dataset")
        if entry.domain != dom.name:
            raise DomainMismatchError(f"dataset {entry.id} is of domain {entry.domain}, not {dom.name}")
        return entry
    entry = latest_dataset(registry, dom.name)
    if entry is None:
        raise NoDatasetError(f"no {dom.short} dataset in registry {registry.root}", dom.short)
    return entry


def relative_speeds(domain: str, data: Any) -> np.ndarray:
    """Each transition's next-state speed over the domain's default speed limit, from its stored physics (what
    CRL_FB's family z_c compares with its drawn limits; the same speed the velocity cost reads)."""
    from fbconstrain.envs.relabel import Relabeller

    dom = lookup_domain(domain)
    physics = getattr(data, "next_physics", None)
    if physics is None:
        raise DataError("CRL_FB's family z_c needs the dataset's physics states (next_physics) for the speeds")
    return Relabeller(f"{dom.short}_{dom.default_task}").speeds(physics) / float(dom.speed_limit)
