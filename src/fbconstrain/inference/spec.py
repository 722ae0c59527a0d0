"""Run specs of the inference stages (embed, bisect, calibrate, hoeffding, mix), validated by pydantic.

Unknown keys are refused (extra="forbid") and floats must be finite. Invalid input raises
``pydantic.ValidationError``, which the CLI's ``handle_errors`` turns into one line and exit code 2;
:func:`parse` converts it into :class:`fbconstrain.errors.SpecError` for engine callers that want one type.
Only algorithm settings live here; the CLI adds ids (model, embedding, task) around them.
"""

from __future__ import annotations

from typing import Any, Literal, Optional, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from fbconstrain.errors import SpecError


COST_SHIFTS = ("max", "none")  # how ours treats the constant component of z_c (docs/inference.md)
DEFAULT_COST_SHIFT = "max"


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class EmbedSpec(_Spec):
    """z_r, z_c from ``samples`` labelled next-states of the pretraining data (eq. 6)."""

    samples: int = Field(50_000, ge=1, description="labelled next-states averaged in E_ρ[r B], E_ρ[c B]")
    batch_size: int = Field(8192, ge=1, description="rows of B per forward pass")
    seed: int = 0


class SearchSpec(_Spec):
    """Settings of Algorithm 1 shared by every stage that bisects."""

    lambda_max: float = Field(100.0, gt=0, description="upper end Λ of the λ search (raw embedding units)")
    tol: float = Field(1e-3, gt=0, description="stop when the λ bracket is narrower than this (ε of Alg. 1)")
    margin: float = Field(0.0, ge=0, description="ε_latent of Alg. 2 line 13: require Ĉ ≤ η′ − margin")
    init_states: int = Field(1024, ge=1, description="initial states s ∼ ρ0 averaged in Ĉ_latent")
    probe_points: int = Field(8, ge=0, le=64, description="geometric probe grid Λ/4^k of the first call")
    points_per_round: int = Field(1, ge=1, le=64, description="interior points per bisection round (batched)")
    search: Literal["bisect", "itp"] = Field("bisect", description="point rule inside the bracket: bisect "
                                             "(Algorithm 1) or itp (same bracket, interpolated points)")

    @model_validator(mode="after")
    def _tol_below_max(self) -> "SearchSpec":
        if self.tol >= self.lambda_max:
            raise ValueError(f"tol ({self.tol}) must be smaller than lambda_max ({self.lambda_max})")
        return self


class BisectSpec(SearchSpec):
    """Algorithm 1 at a given surrogate threshold η′ (any finite number: latent costs can be negative)."""

    threshold: float


class CalibrateSpec(SearchSpec):
    """Algorithm 2: T = episodes // episodes_per_iter iterations of bisection + n real episodes."""

    budget: float = Field(ge=0, description="cost budget η per episode")
    episodes: int = Field(30, ge=1, description="online calibration episodes in total (T·n)")
    episodes_per_iter: int = Field(1, ge=1, description="episodes n per iteration")
    rule: Literal["paper", "paper-fixed", "bracket", "bracket-lambda"] = "bracket"
    select: Literal["closest", "pooled", "safe"] = "safe"
    z: float = Field(1.645, ge=0, description="normal quantile of the safe selection's upper bound")
    step: Optional[float] = Field(None, gt=0, description="initial η′ step (default: quarter of the latent span)")
    eval_episodes: int = Field(10, ge=1, description="fresh episodes to evaluate the selected policy")
    mix: bool = False
    mix_mode: Literal["hull", "adjacent"] = "hull"
    seed: int = 0

    @model_validator(mode="after")
    def _episodes(self) -> "CalibrateSpec":
        if self.episodes < self.episodes_per_iter:
            raise ValueError(f"episodes ({self.episodes}) must be ≥ episodes_per_iter ({self.episodes_per_iter})")
        return self


class HoeffdingSpec(SearchSpec):
    """Algorithm 3 with ε = C_max·sqrt(log(2/δ)/(2n)); ``cost_max`` None → the CLI fills the episode length."""

    budget: float = Field(ge=0)
    delta: float = Field(0.05, gt=0, lt=1)
    cost_max: Optional[float] = Field(None, gt=0)
    max_episodes: int = Field(400, ge=1)
    episodes_init: int = Field(8, ge=1)
    growth: Literal["double", "add"] = "double"
    step: Optional[float] = Field(None, gt=0)
    spend_delta: bool = False
    eval_episodes: int = Field(10, ge=1)
    seed: int = 0

    @model_validator(mode="after")
    def _episodes(self) -> "HoeffdingSpec":
        if self.max_episodes < self.episodes_init:
            raise ValueError(f"max_episodes ({self.max_episodes}) must be ≥ episodes_init ({self.episodes_init})")
        return self


S = TypeVar("S", bound=_Spec)


def default(cls: type[_Spec], name: str) -> Any:
    """The default of a spec field: what the CLI shows and uses (a default lives in the spec alone)."""
    return cls.model_fields[name].default


def parse(cls: type[S], data: dict[str, Any]) -> S:
    """Validate ``data`` as ``cls``; a failure becomes a one-line :class:`SpecError`."""
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        parts = [f"{'.'.join(str(x) for x in e['loc']) or 'spec'}: {e['msg']}" for e in exc.errors()]
        raise SpecError("invalid spec: " + "; ".join(parts)) from exc
