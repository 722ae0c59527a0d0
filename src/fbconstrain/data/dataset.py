"""Reward-free transition datasets in the registry, stored episode by episode as ExORL lays them out (B3).

Per episode of length T: ``observation`` (T+1, obs_dim) f32, ``action`` (T+1, act_dim) f32 with row 0 a
dummy, ``physics`` (T+1, state_dim) f64 from ``physics.get_state()``, ``discount`` (T+1,) f32. The HDF5
datasets stack episodes on axis 0. Transition t = 1..T is (observation[t−1], action[t], observation[t],
discount[t]) and ``physics[t]`` is the state *after* action t, which is what relabelling reads.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import h5py
import numpy as np

from fbconstrain.envs import get_domain
from fbconstrain.envs.actions import ACTION_MAP
from fbconstrain.errors import DataError
from fbconstrain.registry import Entry, Registry

ARRAYS = ("observation", "action", "physics", "discount")


@dataclass
class Transitions:
    """Flat transition arrays (N rows) for training and relabelling."""

    obs: np.ndarray  # (N, obs_dim) float32
    action: np.ndarray  # (N, act_dim) float32
    next_obs: np.ndarray  # (N, obs_dim) float32
    discount: np.ndarray  # (N,) float32
    next_physics: np.ndarray  # (N, state_dim) float64, state after `action`

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def subset(self, idx: np.ndarray) -> "Transitions":
        return Transitions(self.obs[idx], self.action[idx], self.next_obs[idx], self.discount[idx], self.next_physics[idx])


@dataclass
class Dataset:
    """A whole dataset in memory: per-episode arrays plus the registry header."""

    entry: Entry
    observation: np.ndarray  # (E, T+1, obs_dim)
    action: np.ndarray  # (E, T+1, act_dim)
    physics: np.ndarray  # (E, T+1, state_dim)
    discount: np.ndarray  # (E, T+1)

    @property
    def id(self) -> str:
        return self.entry.id

    @property
    def domain(self) -> str:
        return self.entry.domain

    @property
    def episodes(self) -> int:
        return int(self.observation.shape[0])

    @property
    def num_transitions(self) -> int:
        return int(self.observation.shape[0] * (self.observation.shape[1] - 1))

    def transitions(self) -> Transitions:
        """All transitions, episode-major (B3: t = 1..T of each episode)."""
        o, a, p, d = self.observation, self.action, self.physics, self.discount
        od, ad, pd = o.shape[-1], a.shape[-1], p.shape[-1]
        return Transitions(
            obs=np.ascontiguousarray(o[:, :-1].reshape(-1, od)),
            action=np.ascontiguousarray(a[:, 1:].reshape(-1, ad)),
            next_obs=np.ascontiguousarray(o[:, 1:].reshape(-1, od)),
            discount=np.ascontiguousarray(d[:, 1:].reshape(-1)),
            next_physics=np.ascontiguousarray(p[:, 1:].reshape(-1, pd)),
        )


class DatasetWriter:
    """Appends whole episodes to a dataset being written inside :meth:`Registry.create`; ``check`` (the
    writer's :meth:`~fbconstrain.registry.Writer.check`) runs after each episode, so that a full disk stops
    the collection at once with one :class:`~fbconstrain.errors.StorageError`."""

    def __init__(self, f: h5py.File, domain: str, episode_length: int, check: Callable[[], None] | None = None):
        self._check = check
        spec = get_domain(domain)
        self.domain = spec.name
        self.length = episode_length
        self.episodes = 0
        dims = {"observation": spec.obs_dim, "action": spec.act_dim, "physics": spec.state_dim}
        self._dims = dims
        for name, dim in dims.items():
            dtype = np.float64 if name == "physics" else np.float32
            f.create_dataset(
                name, shape=(0, episode_length + 1, dim), maxshape=(None, episode_length + 1, dim),
                dtype=dtype, chunks=(1, episode_length + 1, dim), compression="gzip", compression_opts=4,
            )
        f.create_dataset(
            "discount", shape=(0, episode_length + 1), maxshape=(None, episode_length + 1), dtype=np.float32,
            chunks=(1, episode_length + 1), compression="gzip", compression_opts=4,
        )
        self.f = f

    def append(self, observation: np.ndarray, action: np.ndarray, physics: np.ndarray, discount: np.ndarray) -> None:
        """Add one episode; shapes are checked against the domain (raises :class:`DataError`)."""
        arrays = {"observation": observation, "action": action, "physics": physics}
        for name, arr in arrays.items():
            want = (self.length + 1, self._dims[name])
            if arr.shape != want:
                raise DataError(f"{name} has shape {arr.shape}, expected {want} for domain {self.domain}")
        discount = np.asarray(discount, dtype=np.float32).reshape(-1)
        if discount.shape != (self.length + 1,):
            raise DataError(f"discount has shape {discount.shape}, expected ({self.length + 1},)")
        e = self.episodes
        for name, arr in list(arrays.items()) + [("discount", discount)]:
            ds = self.f[name]
            ds.resize(e + 1, axis=0)
            ds[e] = arr
        self.episodes += 1
        if self._check is not None:
            self._check()


@contextlib.contextmanager
def create_dataset(
    registry: Registry,
    domain: str,
    *,
    episode_length: int,
    spec: dict[str, Any],
    seed: int | None,
    meta: dict[str, Any],
    inputs: list[str] | None = None,
) -> Iterator[tuple[str, DatasetWriter, dict[str, Any]]]:
    """Open an atomic dataset write; yields (id, writer, meta dict that is saved on commit)."""
    name = get_domain(domain).name
    meta = {**meta, "action_map": ACTION_MAP}  # stored actions are [−1, 1] policy actions (docs/data.md)
    with registry.create("dataset", domain=name, spec=spec, seed=seed, inputs=inputs, meta=meta) as w:
        writer = DatasetWriter(w.file, name, episode_length, check=w.check)
        yield w.id, writer, w.meta
        if writer.episodes == 0:
            raise DataError("dataset has no episodes; nothing written")
        w.meta.update(episodes=writer.episodes, episode_length=episode_length,
                      transitions=writer.episodes * episode_length)


def load_dataset(registry: Registry, ref: str, max_episodes: int | None = None) -> Dataset:
    """Load a dataset (all episodes, or the first ``max_episodes``) with its header; validates shapes."""
    entry = registry.resolve(ref, "dataset")
    check_action_map(entry)
    with registry.open(entry) as f:
        missing = [k for k in ARRAYS if k not in f]
        if missing:
            raise DataError(f"dataset {entry.id} lacks arrays: {', '.join(missing)}")
        sl = slice(None) if max_episodes is None else slice(0, max_episodes)
        arrays = {k: f[k][sl] for k in ARRAYS}
    spec = get_domain(entry.domain)
    if arrays["observation"].shape[-1] != spec.obs_dim or arrays["action"].shape[-1] != spec.act_dim:
        raise DataError(f"dataset {entry.id} does not match domain {entry.domain} dimensions")
    return Dataset(entry=entry, **arrays)


def check_action_map(entry: Entry) -> None:
    """Refuse a dataset whose stored actions are raw MuJoCo controls where the domain maps [−1, 1] actions onto
    other control ranges (quadruped datasets collected before the ExORL action map; docs/data.md)."""
    stored = entry.meta.get("action_map")
    if stored == ACTION_MAP or (stored is None and not get_domain(entry.domain).scaled_actions):
        return  # where every range is [−1, 1] the two conventions are the same actions
    what = "raw MuJoCo controls (collected before actions were mapped onto the control ranges)" if stored is None \
        else f"action convention {stored!r}"
    raise DataError(f"dataset {entry.id} stores {what}, not this version's [−1, 1] actions mapped onto each "
                    f"actuator's range as ExORL does; collect it again (fbc collect --domain {get_domain(entry.domain).short}) "
                    "or import the ExORL buffer")


def latest_dataset(registry: Registry, domain: str) -> Entry | None:
    """Newest dataset of a domain, or ``None``."""
    return registry.latest("dataset", get_domain(domain).name)
