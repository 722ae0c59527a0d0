"""The sweep spec (validated by pydantic, from flags or a TOML/JSON file) and its expansion into grid cells.

Evaluation stage: one cell per (task, method, seed) for the baselines FB and FB(z_r − z_c), which take no
budget, and per (task, method, budget, seed) for the calibrated methods. Pretraining stage: one cell per
(domain, method, seed). The seed of an evaluation cell is its calibration/evaluation seed (the embedding's
sampling seed stays 0, as in every stored result); that of a pretraining cell the training seed.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from fbconstrain.envs import all_tasks, get_domain, get_task
from fbconstrain.errors import SpecError, UnknownTaskError, near_miss
from fbconstrain.options import option, parse_budgets, parse_list
from fbconstrain.seeds import Seed
from fbconstrain.inference.spec import COST_HELP, CalibrateSpec, SearchSpec, default
from fbconstrain.results import BASELINES, BUDGET_HINT, BUDGET_RULE, SWEEP_METHODS, check_budget

#: Methods of the evaluation stage: the result method each cell stores.
EVAL_METHODS = SWEEP_METHODS
#: Methods that take no budget: one cell per (task, seed), stored with budget None like ``fbc evaluate``'s.
UNBUDGETED = BASELINES
#: Methods of the pretraining stage: ``fbc pretrain --method``.
PRETRAIN_METHODS = ("fb", "crl-fb")
DEFAULT_EVAL_METHODS = ("fb", "fb-minus", "ours")


def _is_budget(value: float) -> bool:
    """Whether ``value`` passes :func:`~fbconstrain.results.check_budget`, the one budget rule."""
    try:
        check_budget(value)
    except SpecError:
        return False
    return True


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` → 0..4, ``"0,2,5-6"`` → [0, 2, 5, 6] (inclusive ranges, duplicates dropped, order kept)."""
    out: list[int] = []
    for part in parse_list(text):
        lo, sep, hi = part.partition("-")
        try:
            values = range(int(lo), int(hi) + 1) if sep else [int(lo)]
        except ValueError:
            raise SpecError(f"--seeds: {part!r} is not a seed or a range like 0-4") from None
        if sep and int(hi) < int(lo):
            raise SpecError(f"--seeds: empty range {part!r}")
        out += [v for v in values if v not in out]
    return out


def expand_tasks(patterns: list[str]) -> list[str]:
    """Task names for names and globs (``walker_*``), in the order of :func:`all_tasks`; a pattern that matches
    nothing is an unknown task."""
    names = [t.name for t in all_tasks()]
    chosen: set[str] = set()
    for pat in patterns:
        if any(ch in pat for ch in "*?["):
            hits = fnmatch.filter(names, pat)
            if not hits:
                raise UnknownTaskError(f"no task matches {pat!r}; see `fbc tasks`")
            chosen.update(hits)
        else:
            chosen.add(get_task(pat).name)
    return [n for n in names if n in chosen]


class SweepSpec(BaseModel):
    """One grid of experiments. Calibration settings default to ``fbc calibrate``'s (the inference specs)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    stage: Literal["evaluate", "pretrain"] = option(
        "evaluate: every (task, method, budget, seed) cell — fresh episodes for fb / fb-minus, calibration + fresh "
        "episodes for ours / crl-fb, Algorithm 3 + fresh episodes for hoeffding. pretrain: one `fbc pretrain` job "
        "per (domain, method, seed).", default="evaluate")
    tasks: list[str] = option("Comma-separated tasks or globs, e.g. maze_reach_top_left,walker_* (see `fbc tasks`).",
                              default_factory=list)
    domains: list[str] = option("Comma-separated domains (walker, quadruped, maze): the pretrain stage's grid, or "
                                "every task of these domains in the evaluate stage.", default_factory=list)
    methods: list[str] = option("Comma-separated: fb, fb-minus, ours, crl-fb, hoeffding (evaluate; default "
                                "fb,fb-minus,ours) or fb, crl-fb (pretrain; default fb).", default_factory=list)
    budgets: list[float] = option("Comma-separated budgets η > 0 for ours, crl-fb and hoeffding; fb and fb-minus "
                                  "take none (one cell per task and seed).", default_factory=lambda: [100.0])
    seeds: list[Seed] = option("Seeds: 0-4, 0,2,5 or a mix. Evaluate: the calibration/evaluation seed; pretrain: "
                               "the training seed.", default_factory=lambda: [0], metavar="<0-4|0,2,5>")
    models: list[str] = option("Comma-separated model ids to use instead of each domain's newest (one per domain "
                               "and method).", default_factory=list, id=True)
    cost: Optional[str] = option(COST_HELP + " Evaluate: the cost of every cell (a domain-less velocity uses each "
                                 "domain's limit).", default=None)
    episodes: int = option("Calibration episodes of ours and crl-fb (as fbc calibrate's).",
                           default=default(CalibrateSpec, "episodes"), ge=1)
    eval_episodes: int = option("Fresh evaluation episodes per cell (as fbc calibrate's).",
                                default=default(CalibrateSpec, "eval_episodes"), ge=1)
    init_states: int = option("Initial states ρ0 of the latent estimates (as fbc calibrate's and the shipped "
                              "results).", default=default(SearchSpec, "init_states"), ge=1)
    preset: Optional[str] = option("Pretrain: the preset of every job (default: paper with CUDA, else cpu).",
                                   default=None, metavar="<paper|cpu|tiny>")
    pretrain: dict[str, Any] = Field(default_factory=dict, description="pretrain: spec fields for every job "
                                     "(e.g. steps)")
    backend: Literal["local", "ray"] = option(
        "local: a pool of processes on this machine, one torch thread each. ray: each cell a Ray task (1 CPU; "
        "pretrain jobs also --gpus-per-job GPUs).", default="local")
    workers: Optional[int] = option("local: worker processes; ray without --address: CPUs of the local Ray started "
                                    "(default: this machine's cores).", default=None, ge=1)
    address: Optional[str] = option("ray: a running cluster, auto or HOST:PORT (default: start a local Ray). The "
                                    "registry must be a folder every node sees at the same path.", default=None)
    gpus_per_job: Optional[float] = option("ray, pretrain: GPUs per job (default: 1 when the cluster has GPUs, "
                                           "else 0).", default=None, ge=0)

    @field_validator("tasks", "domains", "methods", "models", mode="before")
    @classmethod
    def _names(cls, v: Any) -> Any:
        return parse_list(v) if isinstance(v, str) else v

    @field_validator("budgets", mode="before")
    @classmethod
    def _budget_list(cls, v: Any) -> Any:
        return parse_budgets(v) if isinstance(v, str) else v

    @field_validator("seeds", mode="before")
    @classmethod
    def _seed_list(cls, v: Any) -> Any:
        return parse_seeds(v) if isinstance(v, str) else v  # "0-4" in a file as on the command line

    @field_validator("budgets")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        bad = [b for b in v if not _is_budget(b)]  # the budget rule of every command (inference/calibration/online.py)
        if bad:
            raise ValueError(f"budgets {BUDGET_RULE}, got {', '.join(f'{b:g}' for b in bad)} ({BUDGET_HINT})")
        return sorted(set(v), key=v.index)

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v: list[int]) -> list[int]:
        if any(s < 0 for s in v):
            raise ValueError("seeds must be ≥ 0")
        return sorted(set(v), key=v.index)

    @model_validator(mode="after")
    def _grid(self) -> "SweepSpec":
        allowed = EVAL_METHODS if self.stage == "evaluate" else PRETRAIN_METHODS
        unknown = [m for m in self.methods if m not in allowed]
        if unknown:
            raise ValueError(f"unknown method {unknown[0]!r}{near_miss(unknown[0], list(allowed))} for stage "
                             f"{self.stage}; choose from {', '.join(allowed)}")
        if self.stage == "evaluate" and not (self.tasks or self.domains):
            raise ValueError("the grid is empty: give --tasks (names or globs such as walker_*) or --domains")
        if self.stage == "pretrain" and not self.domains:
            raise ValueError("the grid is empty: give --domains for --stage pretrain")
        if not self.seeds:
            raise ValueError("the grid is empty: give --seeds (e.g. 0-4)")
        if self.stage == "evaluate" and not self.budgets and set(self.chosen_methods()) - set(UNBUDGETED):
            raise ValueError("the grid is empty: give --budgets for the calibrated methods")
        return self

    def chosen_methods(self) -> list[str]:
        """``methods``, or the stage's default (evaluate: fb, fb-minus, ours; pretrain: fb)."""
        return list(self.methods) or list(DEFAULT_EVAL_METHODS if self.stage == "evaluate" else ("fb",))


@dataclass(frozen=True)
class Cell:
    """One point of the grid: what a worker runs and how its stored result is recognised."""

    stage: str
    method: str
    seed: int
    task: Optional[str] = None  # evaluate stage
    budget: Optional[float] = None  # calibrated methods
    domain: Optional[str] = None  # pretrain stage (canonical name)
    model: Optional[str] = None  # the model the cell uses (evaluate) or continues (pretrain --resume)
    dataset: Optional[str] = None  # pretrain: the dataset a new run trains on (the domain's newest when planned)

    @property
    def label(self) -> str:
        """``maze_reach_top_left ours η=100 seed 0`` / ``maze fb seed 1``."""
        where = self.task if self.stage == "evaluate" else get_domain(str(self.domain)).short
        budget = "" if self.budget is None else f" η={self.budget:g}"
        return f"{where} {self.method}{budget} seed {self.seed}"


def expand(spec: SweepSpec) -> list[Cell]:
    """Every cell of the grid, seeds outermost (an interrupted sweep leaves whole seeds behind)."""
    methods = spec.chosen_methods()
    if spec.stage == "pretrain":
        domains = [get_domain(d).name for d in spec.domains]
        return [Cell("pretrain", m, s, domain=d) for s in spec.seeds for d in dict.fromkeys(domains) for m in methods]
    tasks = expand_tasks(spec.tasks) if spec.tasks else []
    if spec.domains:
        wanted = {get_domain(d).name for d in spec.domains}
        tasks += [t.name for t in all_tasks() if t.domain in wanted and t.name not in tasks]
    cells = []
    for seed in spec.seeds:
        for task in tasks:
            for m in methods:
                budgets: list[Optional[float]] = [None] if m in UNBUDGETED else list(spec.budgets)
                cells += [Cell("evaluate", m, seed, task=task, budget=b) for b in budgets]
    return cells


def load_spec_file(path: Path) -> dict[str, Any]:
    """Fields of a TOML (flat or under ``[sweep]``) or JSON sweep file (``seeds`` may be a string like "0-4",
    as on the command line)."""
    from fbconstrain.fb.spec import load_spec_file as read_spec_file

    return read_spec_file(path, table="sweep")
