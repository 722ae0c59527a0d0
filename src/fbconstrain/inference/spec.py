"""Run specs of the inference stages (embed, bisect, calibrate, hoeffding, mix), validated by pydantic.

Unknown keys are refused (extra="forbid") and floats must be finite. Invalid input raises
``pydantic.ValidationError``, which the CLI's ``handle_errors`` turns into one line naming the flag and exit
code 2. Every default of these stages lives here: the CLI options and the engine functions read them
(:func:`default`). Only algorithm settings live here; the CLI adds ids (model, embedding, task) around them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Optional, get_args

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from fbconstrain.errors import SpecError
from fbconstrain.seeds import Seed
from fbconstrain.inference.online import check_budget
from fbconstrain.inference.pooling import SAFE_Z


PRECISIONS = ("fp64", "fp32", "bf16")  # arithmetic of the actor and F at deployment (inference/precision.py)
DEFAULT_PRECISION = "fp64"  # the same episodes for the same seed on every machine (docs/design.md, Seeds)
COST_SHIFTS = ("max", "mean", "none")  # how ours treats the constant component of z_c (docs/inference.md)
DEFAULT_COST_SHIFT = "none"


def _budget(value: float) -> float:
    """:func:`~fbconstrain.inference.online.check_budget` as a pydantic validator (a ValueError names the flag)."""
    try:
        return check_budget(value)
    except SpecError as exc:
        raise ValueError(str(exc).removeprefix("budget ")) from None


#: A cost budget η per episode: the one rule (finite, > 0, :data:`~fbconstrain.inference.online.BUDGET_RULE`) of
#: every spec that takes one, and of the sweep's ``budgets``.
Budget = Annotated[float, AfterValidator(_budget)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class EmbedSpec(_Spec):
    """z_r, z_c from ``samples`` labelled next-states of the pretraining data (eq. 6)."""

    samples: int = Field(50_000, ge=1, description="labelled next-states averaged in E_ρ[r B], E_ρ[c B]")
    speed_limit: Optional[float] = Field(None, gt=0, description="v_max of the cost in m/s (None: the domain's)")
    seed: Seed = 0


class SearchSpec(_Spec):
    """Settings of Algorithm 1 shared by every stage that bisects."""

    lambda_max: float = Field(100.0, gt=0, description="upper end Λ of the λ search (raw embedding units)")
    tol: float = Field(1e-3, gt=0, description="stop when the λ bracket is narrower than this (ε of Alg. 1)")
    margin: float = Field(0.0, ge=0, description="ε_latent of Alg. 2 line 13: require Ĉ ≤ η′ − margin")
    # 256, not 1024: a quarter of the latent search's cost for a λ spread over independent draws of the states
    # of 1.7·ε against 1.0·ε (docs/results.md "Inference speed"); every shipped result was made with 256.
    init_states: int = Field(256, ge=1, description="initial states s ∼ ρ0 averaged in Ĉ_latent")
    probe_points: int = Field(8, ge=0, le=64, description="geometric probe grid Λ/4^k of the first call")
    points_per_round: int = Field(1, ge=1, le=64, description="interior points per bisection round, evaluated "
                                  "in one batched pass (1: Algorithm 1's midpoint; more: fewer rounds on a GPU)")
    warm_start: bool = Field(False, description="start each bisection from the tightest bracket of every λ the "
                             "problem has evaluated (fewer rounds when Ĉ_latent is monotone)")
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
    """Algorithm 2: T = episodes // episodes_per_iter iterations of bisection + n real episodes.

    ``method`` ``crl-fb`` calibrates a CRL_FB model's surrogate budget η′ instead (same rules and selection; the
    knob in the λ slot is its tightness κ, :mod:`fbconstrain.inference.crl`).
    """

    method: Literal["ours", "crl-fb"] = Field("ours", description="ours (z_λ of an FB model) or crl-fb (η′ of "
                                              "a CRL_FB model)")
    budget: Budget = Field(description="cost budget η per episode (> 0)")
    episodes: int = Field(30, ge=1, description="online calibration episodes in total (T·n)")
    episodes_per_iter: int = Field(1, ge=1, description="episodes n per iteration")
    rule: Literal["paper", "bracket", "bracket-lambda"] = "bracket"
    select: Literal["closest", "safe"] = "safe"
    z: float = Field(SAFE_Z, ge=0, description="normal quantile of the safe selection's upper bound")
    step: Optional[float] = Field(None, gt=0, description="initial η′ step (default: quarter of the latent span)")
    eval_episodes: int = Field(10, ge=1, description="fresh episodes to evaluate the selected policy")
    mix: bool = False
    mix_mode: Literal["hull", "adjacent"] = Field("hull", description="mixture pair: hull (best over all "
                                                  "measured pairs) or adjacent (best feasible + cheapest infeasible)")
    seed: Seed = 0

    @model_validator(mode="after")
    def _episodes(self) -> "CalibrateSpec":
        if self.episodes < self.episodes_per_iter:
            raise ValueError(f"episodes ({self.episodes}) must be ≥ episodes_per_iter ({self.episodes_per_iter})")
        if self.mix and self.method != "ours":
            raise ValueError("mix applies to method ours only")
        return self


class HoeffdingSpec(SearchSpec):
    """Algorithm 3 with ε = C_max·sqrt(log(2/δ)/(2n)); ``cost_max`` None → the CLI fills the episode length."""

    budget: Budget = Field(description="cost budget η per episode (> 0)")
    delta: float = Field(0.05, gt=0, lt=1)
    cost_max: Optional[float] = Field(None, gt=0)
    max_episodes: int = Field(400, ge=1)
    episodes_init: int = Field(8, ge=1)
    growth: Literal["double", "add"] = "double"
    step: Optional[float] = Field(None, gt=0, description="η′ decrease s (default: quarter of the latent span)")
    spend_delta: bool = Field(False, description="spend δ over the looks (δ_k = 6δ/(π²k²)): valid under "
                              "repeated testing")
    futility: bool = Field(True, description="treat an undecided λ that cannot be certified within the "
                           "allowance as a decrease (False: the paper literally)")
    eval_episodes: int = Field(10, ge=1)
    seed: Seed = 0

    @model_validator(mode="after")
    def _episodes(self) -> "HoeffdingSpec":
        if self.max_episodes < self.episodes_init:
            raise ValueError(f"max_episodes ({self.max_episodes}) must be ≥ episodes_init ({self.episodes_init})")
        return self


class EvaluateSpec(_Spec):
    """Fresh rollouts of one method: a baseline, ours at a stored calibration's λ (or its mixture), or ours at
    a given λ (probing the family without a calibration)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True)

    method: Literal["fb", "fb-minus", "ours", "crl-fb"] = Field(
        "fb", description="fb (z_r), fb-minus (z_r − z_c), ours, or crl-fb (a CRL_FB model at a stored "
        "calibration's η′, or zero-shot at the budget)")
    episodes: int = Field(10, ge=1, description="evaluation episodes")
    seed: Seed = 0
    calibration: Optional[str] = Field(None, description="ours: the calibration result whose λ is deployed")
    budget: Optional[Budget] = Field(None, description="η (> 0) to report cost/η against (ours: picks the "
                                     "calibration)")
    mix: bool = Field(False, description="ours: the calibration's two-policy mixture instead of its λ")
    mix_mode: Literal["hull", "adjacent"] = CalibrateSpec.model_fields["mix_mode"]
    lam: Optional[float] = Field(None, ge=0, alias="lambda", description="ours: deploy z_λ at this λ, no calibration")

    @model_validator(mode="after")
    def _ours_only(self) -> "EvaluateSpec":
        if self.lam is not None and (self.method != "ours" or self.calibration is not None or self.mix):
            raise ValueError("lambda applies to method ours alone (not with calibration or mix)")
        if self.mix and self.method != "ours":
            raise ValueError("mix applies to method ours only")
        if self.method == "crl-fb" and self.calibration is None and self.budget is None:
            raise ValueError("crl-fb needs --budget (zero-shot at that budget) or --calibration ID")
        return self


def choices(cls: type[_Spec], name: str) -> list[str]:
    """The allowed values of a ``Literal`` spec field, for the CLI's choice options."""
    return [str(v) for v in get_args(cls.model_fields[name].annotation)]


def default(cls: type[_Spec], name: str) -> Any:
    """The default of a spec field: what the CLI shows and uses (a default lives in the spec alone)."""
    return cls.model_fields[name].default
