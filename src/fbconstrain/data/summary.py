"""Dataset summaries: how much data, how often each task pays, how often the speed limit is broken, where it went.

Computed while a dataset is collected or imported and stored in its meta (``meta["summary"]``) so that
``fbc registry show`` is instant. Per task (docs/design.md B5, issue 2 item 6): the fraction of transitions with
reward > 0, the mean reward and the fraction with cost = 1, all from
:class:`fbconstrain.envs.relabel.Relabeller` on the stored physics state after each action. For the maze the
fraction of states in each of the four rooms (docs/design.md B4: uniform random actions never leave the start room).

Relabelling costs more per row and task than a simulator step (docs/data.md), so reward/cost fractions are
estimated on every ``stride``-th transition of the dataset (stride chosen so at most ``max_rows`` transitions
are relabelled; stride 1, i.e. exact, for datasets up to that size). Room fractions are always exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fbconstrain.envs.tasks import get_domain
from fbconstrain.progress import ProgressFn

DEFAULT_MAX_ROWS = 10_000


def summary_stride(total_transitions: int, max_rows: int = DEFAULT_MAX_ROWS) -> int:
    """Stride between relabelled transitions so that at most ``max_rows`` of ``total_transitions`` are used."""
    if max_rows <= 0:
        return max(1, int(total_transitions))
    return max(1, math.ceil(int(total_transitions) / int(max_rows)))


def strided_rows(episode_index: int, episode_length: int, stride: int) -> np.ndarray:
    """Transition numbers t ∈ 1..T of one episode that fall on the dataset-wide grid ``k·stride``.

    Transition t of episode e has global index g = e·T + (t − 1); we keep g ≡ 0 (mod stride), so the choice
    depends only on (e, T, stride) and is the same at collection time and for a later recomputation.
    """
    first_global = episode_index * episode_length
    offset = (-first_global) % stride
    return np.arange(1 + offset, episode_length + 1, stride, dtype=np.int64)


def room_counts(positions: np.ndarray, domain: Any) -> np.ndarray:
    """Counts of positions (N, 2) per room of a domain that has rooms (the maze's, ``DomainSpec.rooms`` order)."""
    room = domain.room_of(np.asarray(positions, dtype=np.float64)).astype(np.int64)
    return np.bincount(room, minlength=len(domain.rooms)).astype(np.int64)


@dataclass
class SummaryCounts:
    """Additive per-episode tallies; merging them in episode order gives the same floats every time."""

    episodes: int = 0
    transitions: int = 0
    evaluated: int = 0
    reward_positive: dict[str, int] = field(default_factory=dict)
    reward_sum: dict[str, float] = field(default_factory=dict)
    cost: dict[str, int] = field(default_factory=dict)
    rooms: list[int] = field(default_factory=lambda: [0, 0, 0, 0])

    def merge(self, other: "SummaryCounts") -> None:
        """Add another tally (e.g. one episode computed in a collector worker) to this one."""
        self.episodes += other.episodes
        self.transitions += other.transitions
        self.evaluated += other.evaluated
        for name in other.reward_positive:
            self.reward_positive[name] = self.reward_positive.get(name, 0) + other.reward_positive[name]
            self.reward_sum[name] = self.reward_sum.get(name, 0.0) + other.reward_sum[name]
            self.cost[name] = self.cost.get(name, 0) + other.cost[name]
        self.rooms = [a + b for a, b in zip(self.rooms, other.rooms)]


class EpisodeSummarizer:
    """Tallies reward/cost/room statistics one episode at a time (one Relabeller per task, built lazily)."""

    def __init__(self, domain: str, speed_limit: float | None = None, stride: int = 1):
        self.domain = get_domain(domain)
        self.speed_limit = float(self.domain.speed_limit if speed_limit is None else speed_limit)
        self.stride = max(1, int(stride))
        self.task_names = [f"{self.domain.short}_{t}" for t in self.domain.tasks]
        self._relabellers: dict[str, Any] = {}

    def _relabeller(self, name: str) -> Any:
        if name not in self._relabellers:
            from fbconstrain.envs.relabel import Relabeller

            self._relabellers[name] = Relabeller(name, self.speed_limit)
        return self._relabellers[name]

    def episode(self, episode_index: int, action: np.ndarray, physics: np.ndarray) -> SummaryCounts:
        """Tally one stored episode: ``action`` (T+1, act_dim) with row 0 dummy, ``physics`` (T+1, state_dim)."""
        length = int(physics.shape[0]) - 1
        counts = SummaryCounts(episodes=1, transitions=length)
        rows = strided_rows(episode_index, length, self.stride)
        counts.evaluated = int(rows.size)
        next_physics = physics[rows]
        acts = action[rows]
        for name in self.task_names:
            if rows.size:
                rewards, costs = self._relabeller(name).reward_cost(next_physics, acts)
            else:
                rewards = costs = np.zeros(0)
            counts.reward_positive[name] = int(np.count_nonzero(rewards > 0))
            counts.reward_sum[name] = float(np.sum(rewards))
            counts.cost[name] = int(np.count_nonzero(costs >= 1))
        if self.domain.rooms is not None:
            counts.rooms = room_counts(physics[1:, :2], self.domain).tolist()
        return counts


def finalize(counts: SummaryCounts, domain: str, speed_limit: float, stride: int) -> dict[str, Any]:
    """The JSON-ready summary stored in ``meta["summary"]`` (fractions in [0, 1])."""
    spec = get_domain(domain)
    n = max(counts.evaluated, 1)
    tasks = {}
    for name in (f"{spec.short}_{t}" for t in spec.tasks):
        if name not in counts.reward_positive:
            continue
        tasks[name] = {
            "reward_positive": counts.reward_positive[name] / n,
            "reward_mean": counts.reward_sum[name] / n,
            "cost_one": counts.cost[name] / n,
        }
    out: dict[str, Any] = {
        "episodes": counts.episodes,
        "transitions": counts.transitions,
        "evaluated_transitions": counts.evaluated,
        "stride": int(stride),
        "speed_limit": float(speed_limit),
        "tasks": tasks,
    }
    if spec.rooms is not None:
        total = max(sum(counts.rooms), 1)
        out["rooms"] = {room: c / total for room, c in zip(spec.rooms, counts.rooms)}
    return out


def summarize_arrays(
    domain: str, action: np.ndarray, physics: np.ndarray, speed_limit: float | None = None,
    max_rows: int = DEFAULT_MAX_ROWS,
) -> dict[str, Any]:
    """Summary of in-memory episodes: ``action`` (E, T+1, act_dim), ``physics`` (E, T+1, state_dim)."""
    episodes, length = int(physics.shape[0]), int(physics.shape[1]) - 1
    stride = summary_stride(episodes * length, max_rows)
    summ = EpisodeSummarizer(domain, speed_limit, stride)
    total = SummaryCounts()
    for e in range(episodes):
        total.merge(summ.episode(e, action[e], physics[e]))
    return finalize(total, domain, summ.speed_limit, stride)


def summarize_dataset(
    registry: Any, ref: str, speed_limit: float | None = None, max_rows: int = DEFAULT_MAX_ROWS,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Recompute the summary of a stored dataset episode by episode (bounded memory); e.g. for old datasets."""
    entry = registry.resolve(ref, "dataset")
    if speed_limit is None:
        speed_limit = entry.meta.get("speed_limit")
    with registry.open(entry) as f:
        episodes, width = int(f["physics"].shape[0]), int(f["physics"].shape[1])
        stride = summary_stride(episodes * (width - 1), max_rows)
        summ = EpisodeSummarizer(entry.domain, speed_limit, stride)
        total = SummaryCounts()
        for e in range(episodes):
            total.merge(summ.episode(e, f["action"][e], f["physics"][e]))
            if progress is not None:
                progress(e + 1, episodes, {})
    return finalize(total, entry.domain, summ.speed_limit, stride)


def summary_rows(summary: dict[str, Any]) -> list[list[str]]:
    """Table rows (task, reward>0, mean reward, cost=1) for CLI rendering; no printing here."""
    rows = []
    for name, t in summary.get("tasks", {}).items():
        rows.append([name, f"{t['reward_positive']:.1%}", f"{t['reward_mean']:.4f}", f"{t['cost_one']:.1%}"])
    return rows
