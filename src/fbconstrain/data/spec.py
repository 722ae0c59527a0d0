"""The spec of a reward-free collection (``fbc collect``): each field is its command-line option
(``fbconstrain.options``), stored with the dataset."""

from __future__ import annotations

from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from fbconstrain.data.rnd import RNDConfig
from fbconstrain.data.summary import DEFAULT_MAX_ROWS
from fbconstrain.envs.tasks import default_limits_text, get_domain
from fbconstrain.options import option
from fbconstrain.seeds import SEED_HELP, Seed


class CollectSpec(BaseModel):
    """What to collect; stored as the dataset's spec."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    domain: str = option("Domain: walker, quadruped or maze (= point_mass_maze).", default="maze")
    agent: Literal["random", "rnd"] = option(
        "Exploration agent: random (uniform actions in [-1, 1]) or rnd (Random Network Distillation driving a "
        "TD3-style actor-critic, as ExORL collected its data; ~5 s of CPU per episode).", default="random")
    episodes: int = option("Episodes to collect, 1000 control steps each.", default=20, ge=1)
    seed: Seed = option(SEED_HELP, default=0)
    workers: Optional[int] = option("Worker processes (default: the cores available). The random agent's data does "
                                    "not depend on it; rnd runs one learner per worker, so it does.", default=None,
                                    ge=1)
    speed_limit: Optional[float] = option("Speed limit v_max in m/s for the cost summary, stored with the dataset "
                                          f"(default: the domain's: {default_limits_text()}).", default=None, gt=0)
    hold: tuple[int, int] = option(
        "random agent: hold each random action for K control steps, or for K drawn uniformly from LO-HI per action "
        "(e.g. 1-40); every step is still stored. 1 = a fresh action every step.", default=(1, 1),
        metavar="<K|LO-HI>", aliases=("--action-repeat",), shown="1")
    rest_share: float = option("random agent: probability in [0, 1] that a fresh action is zero, held like the "
                               "others, so the damped mass comes to rest (gives the data slow states at the goals; "
                               "e.g. 0.25).", default=0.0, ge=0.0, le=1.0)
    start: Literal["default", "uniform"] = option(
        "Reset distribution: default (the domain's own; maze: the top-left room) or uniform (maze only: anywhere in "
        "the free area, a stand-in for exploration).", default="default")
    episode_length: Optional[int] = Field(None, ge=1, description="steps per episode (None: domain's, 1000)")
    summary_rows: int = Field(DEFAULT_MAX_ROWS, ge=0, description="max transitions relabelled for the summary")
    rnd: RNDConfig = Field(default_factory=RNDConfig)

    @field_validator("hold", mode="before")
    @classmethod
    def _hold(cls, v: Any) -> Any:
        """``"K"`` → (K, K), ``"LO-HI"`` → (LO, HI), as ``--hold`` reads."""
        if isinstance(v, int):
            return (v, v)
        if not isinstance(v, str):
            return v
        parts = v.strip().split("-")
        try:
            values = [int(p) for p in parts]
        except ValueError:
            values = []
        if len(values) not in (1, 2):
            raise ValueError(f"must be K or LO-HI with 1 ≤ LO ≤ HI (steps), got {v!r}")
        return values[0], values[-1]

    @field_validator("hold")
    @classmethod
    def _hold_range(cls, v: tuple[int, int]) -> tuple[int, int]:
        if v[0] < 1 or v[1] < v[0]:
            raise ValueError(f"must be K or LO-HI with 1 ≤ LO ≤ HI (steps), got {v[0]}-{v[1]}")
        return v

    @field_validator("domain")
    @classmethod
    def _known_domain(cls, v: str) -> str:
        return get_domain(v).name  # UnknownTaskError (an FbcError) passes through pydantic unchanged

    @model_validator(mode="after")
    def _check(self) -> "CollectSpec":
        if self.start == "uniform" and get_domain(self.domain).make_uniform is None:
            raise ValueError("start 'uniform' exists only for the maze domain")
        full = get_domain(self.domain).episode_length
        if self.episode_length is not None and self.episode_length > full:
            raise ValueError(f"episode_length {self.episode_length} exceeds the domain's {full} steps")
        return self
