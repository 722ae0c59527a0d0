"""Run specs of the inference stages (embed, bisect, calibrate, hoeffding, evaluate), validated by pydantic.

Unknown keys are refused (extra="forbid") and floats must be finite. Invalid input raises
``pydantic.ValidationError``, which the CLI's ``handle_errors`` turns into one line naming the flag and exit
code 2. Each field is its command-line option, declared once: the CLI generates the option from it
(``fbconstrain.cli.spec_options``: flag from the name or ``flag=``, type and choices from the annotation,
default, help from the description, ``id=True`` for an object id), and the engine reads the same defaults
(:func:`default`). :class:`SessionSpec` is what every inference command deploys on; the stage specs hold the
algorithm settings that are stored with each result.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Optional, get_args

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from fbconstrain.envs.tasks import default_limits_text
from fbconstrain.errors import SpecError
from fbconstrain.seeds import MAX_SEED, Seed

Precision = Literal["fp64", "fp32", "bf16"]  # arithmetic of the actor and F at deployment (inference/search/precision.py)
PRECISIONS = get_args(Precision)
DEFAULT_PRECISION = "fp64"  # the same episodes for the same seed on every machine (docs/design.md, Seeds)
CostShift = Literal["none", "max", "mean"]  # how ours treats the constant component of z_c (docs/inference.md)
COST_SHIFTS = get_args(CostShift)
DEFAULT_COST_SHIFT = "none"
Policy = Literal["actor", "argmax", "auto"]  # how π_z acts (inference/search/argmax.py)
POLICIES = get_args(Policy)
DEFAULT_POLICY = "actor"
SAFE_Z = 1.645  # one-sided 95 % normal quantile of the safe selection's bound (CalibrateSpec.z)


def _opt(description: str, *, flag: Optional[str] = None, id: bool = False, **field: Any) -> Any:
    """A spec field that is also a command-line option: ``description`` is its help, ``flag`` its name where it
    is not ``--<field-name>``, ``id`` marks an object id (a name, never a path)."""
    extra = {k: v for k, v in (("flag", flag), ("id", id or None)) if v is not None}
    return Field(description=description, json_schema_extra=extra or None, **field)


BUDGET_RULE = "must be > 0 and finite"
BUDGET_HINT = "for almost no step over the speed limit, give a small η such as 1"


def check_budget(budget: float) -> float:
    """η must be finite and > 0 (:data:`BUDGET_RULE`); raises SpecError otherwise."""
    b = float(budget)
    if not math.isfinite(b) or b <= 0:
        raise SpecError(f"budget {BUDGET_RULE}, got {budget:g} ({BUDGET_HINT})")
    return b


def _budget(value: float) -> float:
    """:func:`check_budget` as a pydantic validator (a ValueError names the flag)."""
    try:
        return check_budget(value)
    except SpecError as exc:
        raise ValueError(str(exc).removeprefix("budget ")) from None


#: A cost budget η per episode: the one rule (finite, > 0, :data:`BUDGET_RULE`) of
#: every spec that takes one, and of the sweep's ``budgets``.
Budget = Annotated[float, AfterValidator(_budget)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class SessionSpec(_Spec):
    """What an inference command deploys on: the model, the task embedding (z_r, z_c from ``samples`` labelled
    next-states of the pretraining data, eq. 6) and how the policy acts."""

    model: Optional[str] = _opt("Model id (default: the newest finished FB model, --method fb, of the task's "
                                "domain).", id=True, default=None)
    embedding: Optional[str] = _opt(
        "Embedding id from `fbc embed` (default: the newest stored embedding of this model, task and speed limit, "
        "computed and stored on the fly if there is none).", id=True, default=None)
    samples: int = _opt("Reward/cost-labelled dataset samples averaged in z = E_ρ[r B] (eq. 6); capped at the data "
                        "size.", default=50_000, ge=1)
    speed_limit: Optional[float] = _opt(f"Speed limit v_max in m/s of the cost (default: the domain's: "
                                        f"{default_limits_text()}).", default=None, gt=0)
    policy: Policy = _opt(
        "How π_z acts: actor (the trained actor network's mean, as in the paper), argmax (paper eq. 5, argmax_a "
        "F(s,a,z)ᵀz over a 5-point grid per action dimension plus the actor's action), auto (argmax when the "
        "action space has ≤ 2 dimensions — the maze — else actor).", default=DEFAULT_POLICY)
    precision: Precision = _opt(
        "Arithmetic of the actor and F passes: fp64 (a float64 copy of the weights, so the same seed gives the "
        "same episodes on every machine), fp32, or bf16 (autocast; several times faster on CPUs with AMX at paper "
        "size, ≈ 3 significant digits; both machine-dependent in the last bit).", default=DEFAULT_PRECISION)
    cost_shift: CostShift = _opt(
        "Cost embedding of ours, each the same constrained problem for an exact model: none (the paper's z_c), "
        "max (z_c − C_max·E_ρ[B], the embedding of c − 1: a large λ rewards staying under the speed limit) or "
        "mean (z_c − E_ρ[c]·E_ρ[B], the centred cost). Which one a learned model favours is measured in "
        "docs/inference.md.", default=DEFAULT_COST_SHIFT)
    device: str = _opt("Torch device: auto (CUDA when present), cpu or cuda.", default="auto")
    seed: Seed = _opt(f"Seed for numpy, torch and the environment (same seed → same numbers), 0 to 2**32 - 1 "
                      f"({MAX_SEED}).", default=0)


class SearchSpec(_Spec):
    """Settings of Algorithm 1 shared by every stage that bisects."""

    lambda_max: float = _opt("Upper end Λ of the λ search (Algorithm 1, raw embedding units).", default=100.0, gt=0)
    tol: float = _opt("Bisection stops when the λ bracket is narrower than this (ε of Algorithm 1).", default=1e-3,
                      gt=0)
    margin: float = _opt("ε_latent of Algorithm 2 line 13: require Ĉ_latent ≤ η′ − margin.", default=0.0, ge=0)
    # 256: the shipped results' value; its statistical error against 1024 is in docs/results.md "Inference speed".
    init_states: int = _opt("Initial states s ∼ ρ0 (the task's reset distribution) averaged in the latent "
                            "estimates.", default=256, ge=1)
    probe_points: int = _opt("Geometric probe grid Λ/4^k evaluated first, to detect non-monotone Ĉ_latent(λ).",
                             default=8, ge=0, le=64)
    points_per_round: int = _opt("Interior λ points evaluated per bisection round in one batched pass (1 = "
                                 "Algorithm 1's midpoint; more = fewer rounds, worth it on a GPU).", default=1,
                                 ge=1, le=64)
    warm_start: bool = _opt("Start each bisection from the tightest bracket among every λ evaluated so far in this "
                            "run (fewer rounds when Ĉ_latent is monotone; with a non-monotone Ĉ the crossing found "
                            "depends on earlier calls).", default=False)
    search: Literal["bisect", "itp"] = _opt(
        "Point rule inside the λ bracket: bisect (Algorithm 1, the midpoint) or itp (same bracket and returned "
        "λ_hi, ITP interpolation: at most one evaluation more than bisection, usually far fewer).", default="bisect")

    @model_validator(mode="after")
    def _tol_below_max(self) -> "SearchSpec":
        if self.tol >= self.lambda_max:
            raise ValueError(f"tol ({self.tol}) must be smaller than lambda_max ({self.lambda_max})")
        return self


class BisectSpec(SearchSpec):
    """Algorithm 1 at a given surrogate threshold η′ (any finite number: latent costs can be negative)."""

    threshold: float = _opt("Surrogate threshold η′ on the latent cost estimate Ĉ_latent (model units; may be "
                            "negative, see paper Table 1).")


class CalibrateSpec(SearchSpec):
    """Algorithm 2: T = episodes // episodes_per_iter iterations of bisection + n real episodes.

    ``method`` ``crl-fb`` calibrates a CRL_FB model's surrogate budget η′ instead (same rules and selection; the
    knob in the λ slot is its tightness κ, :mod:`fbconstrain.inference.search.crl`).
    """

    method: Literal["ours", "crl-fb"] = _opt(
        "ours: z_λ = z_r − λ z_c of an FB model; crl-fb: the surrogate budget η′ of a CRL_FB model (fbc pretrain "
        "--method crl-fb), same rule and selection, its tightness κ ∈ [0, 1] in λ's place.", default="ours")
    budget: Budget = _opt("Cost budget η > 0: mean steps over the speed limit per 1000-step episode (paper: 50, "
                          "100, 150).")
    episodes: int = _opt("Online calibration episodes in total, T·n (paper: 30).", default=30, ge=1)
    episodes_per_iter: int = _opt("Episodes n per calibration iteration (paper: 1).", default=1, ge=1)
    rule: Literal["paper", "bracket", "bracket-lambda"] = _opt(
        "η′ update rule: bracket (bracket then secant steps, using every past observation), bracket-lambda (the "
        "same, interpolating in λ), paper (step η, halved on reversal). See docs/inference.md.", default="bracket")
    select: Literal["closest", "safe"] = _opt(
        "History selection: safe (the λ whose cost's upper bound fit + z·σ̂/√n is ≤ η) or closest (Algorithm 2 "
        "line 23 literally).", default="safe")
    z: float = _opt("Normal quantile z of the safe selection's upper bound (1.645: one-sided 95 %; 0: the fit "
                    "itself).", flag="--safe-z", default=SAFE_Z, ge=0)
    step: Optional[float] = _opt("Initial η′ step in latent units (default: η for the paper rule, else a quarter of "
                                 "the latent span Ĉ(0) − Ĉ(Λ)).", default=None, gt=0)
    eval_episodes: int = _opt("Fresh evaluation episodes of the selected policy (never the calibration episodes).",
                              default=10, ge=1)
    mix: bool = _opt("Also evaluate the two-policy mixture whose expected cost is η (beyond the paper; Altman "
                     "1999).", default=False)
    mix_mode: Literal["hull", "adjacent"] = _opt(
        "Which two measured policies a mixture uses: hull (the pair, or single policy, with the highest expected "
        "return at cost η) or adjacent (the best feasible and the cheapest infeasible one).", default="hull")
    seed: Seed = SessionSpec.model_fields["seed"]

    @model_validator(mode="after")
    def _episodes(self) -> "CalibrateSpec":
        if self.episodes < self.episodes_per_iter:
            raise ValueError(f"episodes ({self.episodes}) must be ≥ episodes_per_iter ({self.episodes_per_iter})")
        if self.mix and self.method != "ours":
            raise ValueError("mix applies to method ours only")
        return self


class HoeffdingSpec(SearchSpec):
    """Algorithm 3 with ε = C_max·sqrt(log(2/δ)/(2n)); ``cost_max`` None → the CLI fills the episode length."""

    budget: Budget = _opt("Cost budget η > 0 (steps over the speed limit per episode).")
    delta: float = _opt("Confidence δ in (0, 1): the returned policy's expected cost is ≤ η with probability ≥ 1 − δ "
                        "(paper Table 5: 0.05).", default=0.05, gt=0, lt=1)
    cost_max: Optional[float] = _opt("Bound C_max on an episode's cost (default: the episode length, 1000, for the "
                                     "indicator cost).", default=None, gt=0)
    max_episodes: int = _opt("Episode allowance; the run stops when it is spent, uncertified. With C_max = 1000 and "
                             "δ = 0.05, certifying a margin of m needs ≥ 1.84e6/m² episodes.", default=400, ge=1)
    episodes_init: int = _opt("Episodes of a policy's first deployment; n doubles at each revisit (--growth "
                              "double) or grows by this (add).", default=8, ge=1)
    growth: Literal["double", "add"] = _opt("How n grows when a policy is redeployed: double or add.",
                                            default="double")
    step: Optional[float] = _opt("Decrease s of η′ after a confident violation (Alg. 3 line 17), in latent units "
                                 "(default: a quarter of the latent span Ĉ(0) − Ĉ(Λ)).", default=None, gt=0)
    spend_delta: bool = _opt("Spend δ over the repeated looks (δ_k = 6δ/(π²k²), Σ δ_k = δ), which keeps the 1 − δ "
                             "guarantee valid under optional stopping (the paper tests at δ every time).",
                             default=False)
    futility: bool = _opt("Treat an undecided policy that cannot be certified within the remaining allowance as "
                          "infeasible and move on (--no-futility: the paper literally, redeploy it until the "
                          "allowance runs out).", default=True)
    eval_episodes: int = CalibrateSpec.model_fields["eval_episodes"]
    seed: Seed = SessionSpec.model_fields["seed"]

    @model_validator(mode="after")
    def _episodes(self) -> "HoeffdingSpec":
        if self.max_episodes < self.episodes_init:
            raise ValueError(f"max_episodes ({self.max_episodes}) must be ≥ episodes_init ({self.episodes_init})")
        return self


class EvaluateSpec(_Spec):
    """Fresh rollouts of one method: a baseline, ours at a stored calibration's λ (or its mixture), or ours at
    a given λ (probing the family without a calibration)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True)

    method: Literal["fb", "fb-minus", "ours", "crl-fb"] = _opt(
        "fb (z_r alone), fb-minus (z_r − z_c, paper §6.1), ours (λ of a stored calibration), or crl-fb: a CRL_FB "
        "model (fbc pretrain --method crl-fb) at a stored calibration's η′ (--calibration ID) or zero-shot at "
        "--budget (η′ = the budget's discounted value; stored as crl-fb-zero-shot).", default="fb")
    episodes: int = _opt("Evaluation episodes (1000 steps each), run batched.", default=10, ge=1)
    seed: Seed = SessionSpec.model_fields["seed"]
    calibration: Optional[str] = _opt("ours: calibration result id (default: the newest of this model and task, at "
                                      "--budget if given).", id=True, default=None)
    budget: Optional[Budget] = _opt("Budget η > 0 to report cost/η against (ours: also picks the calibration made "
                                    "for it).", default=None)
    mix: bool = _opt("ours: deploy the two-policy mixture of the calibration history whose expected cost is η, drawn "
                     "per episode.", default=False)
    mix_mode: Literal["hull", "adjacent"] = CalibrateSpec.model_fields["mix_mode"]
    lam: Optional[float] = _opt("ours: deploy z_λ = z_r − λ·z_c at this λ ≥ 0 without a calibration (probe the "
                                "policy family; stored as method ours-lambda).", flag="--lambda", default=None, ge=0,
                                alias="lambda")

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


#: Every inference spec: the CLI builds its options from these (``fbconstrain.cli.spec_options``).
SPECS = (SessionSpec, SearchSpec, BisectSpec, CalibrateSpec, HoeffdingSpec, EvaluateSpec)


def field_flag(cls: type[BaseModel], name: str) -> str:
    """The command-line flag of field ``name``: its ``flag=``, else ``--`` + its alias or name with dashes."""
    info = cls.model_fields[name]
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    return str(extra.get("flag") or "--" + (info.alias or name).replace("_", "-"))


#: Fields whose flag is not derived from their name (``z`` is ``--safe-z``), for error messages.
FLAGS = {name: field_flag(cls, name) for cls in SPECS for name, info in cls.model_fields.items()
         if isinstance(info.json_schema_extra, dict) and "flag" in info.json_schema_extra}
