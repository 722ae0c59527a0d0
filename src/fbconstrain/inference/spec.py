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

from typing import Any, Literal, Optional, get_args

from pydantic import BaseModel, ConfigDict, field_validator, model_validator

from fbconstrain.envs.tasks import default_limits_text
from fbconstrain.options import custom_flags, option, parse_budgets
from fbconstrain.results import DEFAULT_COST_SHIFT, Budget, CostShift
from fbconstrain.seeds import SEED_HELP, Seed

Precision = Literal["fp64", "fp32", "bf16"]  # arithmetic of the actor and F at deployment (inference/search/precision.py)
PRECISIONS = get_args(Precision)
DEFAULT_PRECISION = "fp64"  # the same episodes for the same seed on every machine (docs/design.md, Seeds)
Policy = Literal["actor", "argmax", "auto"]  # how π_z acts (inference/search/argmax.py)
POLICIES = get_args(Policy)
DEFAULT_POLICY = "actor"
Selection = Literal["closest", "safe", "best"]  # Algorithm 2 line 23's rules (inference/calibration/pooling.py)
SAFE_Z = 1.645  # one-sided 95 % normal quantile of the safe selection's bound (CalibrateSpec.z)
COST_HELP = ("Cost c ∈ [0, 1] per step, posed at deployment: velocity:L (the default, at the domain's limit), "
             "height:H, tilt:DEG, effort:E (walker, quadruped; effort also maze), region:NAME, disc:X,Y,R (maze), "
             "or a Python callable module:function[:p1,p2] (docs/tasks-and-costs.md, \"Costs\"). `fbc tasks "
             "--costs` lists them.")


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class SessionSpec(_Spec):
    """What an inference command deploys on: the model, the cost, the task embedding (z_r, z_c from ``samples``
    labelled next-states of the pretraining data, eq. 6) and how the policy acts."""

    model: Optional[str] = option("Model id (default: the newest finished FB model, --method fb, of the task's "
                                "domain).", id=True, default=None)
    embedding: Optional[str] = option(
        "Embedding id from `fbc embed` (default: the newest stored embedding of this model, task and speed limit, "
        "computed and stored on the fly if there is none).", id=True, default=None)
    samples: int = option("Reward/cost-labelled dataset samples averaged in z = E_ρ[r B] (eq. 6); capped at the data "
                        "size.", default=50_000, ge=1)
    speed_limit: Optional[float] = option(f"Speed limit v_max in m/s of the velocity cost, shorthand for --cost "
                                        f"velocity:L (default: the domain's: {default_limits_text()}).",
                                        default=None, gt=0)
    cost: Optional[str] = option(COST_HELP, default=None)
    policy: Policy = option(
        "How π_z acts: actor (the trained actor network's mean, as in the paper), argmax (paper eq. 5, argmax_a "
        "F(s,a,z)ᵀz over a 5-point grid per action dimension plus the actor's action), auto (argmax when the "
        "action space has ≤ 2 dimensions — the maze — else actor).", default=DEFAULT_POLICY)
    precision: Precision = option(
        "Arithmetic of the actor and F passes: fp64 (a float64 copy of the weights, so the same seed gives the "
        "same episodes on every machine), fp32, or bf16 (autocast; several times faster on CPUs with AMX at paper "
        "size, ≈ 3 significant digits; both machine-dependent in the last bit).", default=DEFAULT_PRECISION)
    cost_shift: CostShift = option(
        "Cost embedding of ours, each the same constrained problem for an exact model: none (the paper's z_c), "
        "max (z_c − C_max·E_ρ[B], the embedding of c − 1: a large λ rewards staying under the speed limit) or "
        "mean (z_c − E_ρ[c]·E_ρ[B], the centred cost). Which one a learned model favours is measured in "
        "docs/inference.md.", default=DEFAULT_COST_SHIFT)
    device: str = option("Torch device: auto (CUDA when present), cpu or cuda.", default="auto")
    seed: Seed = option(SEED_HELP, default=0)

    @model_validator(mode="after")
    def _one_cost(self) -> "SessionSpec":
        if self.cost is not None and self.speed_limit is not None:
            raise ValueError("give --cost or --speed-limit, not both (--speed-limit L is --cost velocity:L)")
        if self.cost is not None and not self.cost.strip():
            raise ValueError("cost must not be empty")
        return self


class SearchSpec(_Spec):
    """Settings of Algorithm 1 shared by every stage that bisects."""

    lambda_max: float = option("Upper end Λ of the λ search (Algorithm 1, raw embedding units).", default=100.0, gt=0)
    tol: float = option("Bisection stops when the λ bracket is narrower than this (ε of Algorithm 1).", default=1e-3,
                      gt=0)
    margin: float = option("ε_latent of Algorithm 2 line 13: require Ĉ_latent ≤ η′ − margin.", default=0.0, ge=0)
    # 256: the shipped results' value; its statistical error against 1024 is in docs/results.md "Inference speed".
    init_states: int = option("Initial states s ∼ ρ0 (the task's reset distribution) averaged in the latent "
                            "estimates.", default=256, ge=1)
    probe_points: int = option("Geometric probe grid Λ/4^k evaluated first, to detect non-monotone Ĉ_latent(λ).",
                             default=8, ge=0, le=64)
    points_per_round: int = option("Interior λ points evaluated per bisection round in one batched pass (1 = "
                                 "Algorithm 1's midpoint; more = fewer rounds, worth it on a GPU).", default=1,
                                 ge=1, le=64)
    warm_start: bool = option("Start each bisection from the tightest bracket among every λ evaluated so far in this "
                            "run (fewer rounds when Ĉ_latent is monotone; with a non-monotone Ĉ the crossing found "
                            "depends on earlier calls).", default=False)
    search: Literal["bisect", "itp"] = option(
        "Point rule inside the λ bracket: bisect (Algorithm 1, the midpoint) or itp (same bracket and returned "
        "λ_hi, ITP interpolation: at most one evaluation more than bisection, usually far fewer).", default="bisect")

    @model_validator(mode="after")
    def _tol_below_max(self) -> "SearchSpec":
        if self.tol >= self.lambda_max:
            raise ValueError(f"tol ({self.tol}) must be smaller than lambda_max ({self.lambda_max})")
        return self


class BisectSpec(SearchSpec):
    """Algorithm 1 at a given surrogate threshold η′ (any finite number: latent costs can be negative)."""

    threshold: float = option("Surrogate threshold η′ on the latent cost estimate Ĉ_latent (model units; may be "
                            "negative, see paper Table 1).")


class CalibrateSpec(SearchSpec):
    """Algorithm 2: T = episodes // episodes_per_iter iterations of bisection + n real episodes.

    ``method`` ``crl-fb`` calibrates a CRL_FB model's surrogate budget η′ instead (same rules and selection; the
    knob in the λ slot is its tightness κ, :mod:`fbconstrain.inference.search.crl`).
    """

    method: Literal["ours", "crl-fb"] = option(
        "ours: z_λ = z_r − λ z_c of an FB model; crl-fb: the surrogate budget η′ of a CRL_FB model (fbc pretrain "
        "--method crl-fb), same rule and selection, its tightness κ ∈ [0, 1] in λ's place.", default="ours")
    budget: Budget = option("Cost budget η > 0: mean cost per 1000-step episode — steps over the speed limit for "
                          "the velocity cost (paper: 50, 100, 150).")
    episodes: int = option("Online calibration episodes in total, T·n (paper: 30).", default=30, ge=1)
    episodes_per_iter: int = option("Episodes n per calibration iteration (paper: 1).", default=1, ge=1)
    rule: Literal["paper", "bracket", "bracket-lambda"] = option(
        "η′ update rule: bracket (bracket then secant steps, using every past observation), bracket-lambda (the "
        "same, interpolating in λ), paper (step η, halved on reversal). See docs/inference.md.", default="bracket")
    select: Optional[Selection] = option(
        "History selection: safe (the λ whose cost's upper bound fit + z·σ̂/√n is ≤ η, the one closest to η), best "
        "(the highest mean return among the λ whose own bound is ≤ η: for a family whose return is not monotone "
        "in cost) or closest (Algorithm 2 line 23 literally). Default: safe; with --frontier, best for a stored "
        "frontier and safe for a calibration's history (the measured better pick of each, docs/results.md).",
        default=None)
    z: float = option("Normal quantile z of the safe selection's upper bound (1.645: one-sided 95 %; 0: the fit "
                    "itself).", flag="--safe-z", default=SAFE_Z, ge=0)
    step: Optional[float] = option("Initial η′ step in latent units (default: η for the paper rule, else a quarter of "
                                 "the latent span Ĉ(0) − Ĉ(Λ)).", default=None, gt=0)
    eval_episodes: int = option("Fresh evaluation episodes of the selected policy (never the calibration episodes).",
                              default=10, ge=1)
    mix: bool = option("Also evaluate the two-policy mixture whose expected cost is η (beyond the paper; Altman "
                     "1999).", default=False)
    mix_mode: Literal["hull", "adjacent"] = option(
        "Which two measured policies a mixture uses: hull (the pair, or single policy, with the highest expected "
        "return at cost η) or adjacent (the best feasible and the cheapest infeasible one).", default="hull")
    frontier: Optional[str] = option(
        "Read λ off a stored frontier (fbc frontier) or a calibration result's history instead of calibrating: no "
        "calibration episode, the --select rule on those measurements (best for a frontier unless given), then "
        "--eval-episodes fresh episodes of the choice (stored as method ours-frontier).", default=None, id=True)
    seed: Seed = SessionSpec.model_fields["seed"]

    @model_validator(mode="after")
    def _episodes(self) -> "CalibrateSpec":
        if self.episodes < self.episodes_per_iter:
            raise ValueError(f"episodes ({self.episodes}) must be ≥ episodes_per_iter ({self.episodes_per_iter})")
        if self.mix and self.method != "ours":
            raise ValueError("mix applies to method ours only")
        if self.frontier is not None and (self.method != "ours" or self.mix):
            raise ValueError("--frontier reads λ for method ours, without --mix")
        return self

    @model_validator(mode="before")
    @classmethod
    def _select_default(cls, data: Any) -> Any:
        """``select`` unset: ``safe``, unless λ is read off a stored object (:meth:`reading` decides by its kind)."""
        if isinstance(data, dict) and data.get("select") is None and data.get("frontier") is None:
            data = {**data, "select": "safe"}
        return data

    def reading(self, kind: str) -> "CalibrateSpec":
        """This spec for reading λ off a stored ``kind`` (``frontier`` or a calibration ``result``): the
        selection given, else ``best`` for a frontier (10 episodes at every member) and ``safe`` for a history."""
        if self.select is not None:
            return self
        return self.model_copy(update={"select": "best" if kind == "frontier" else "safe"})


class FrontierSpec(_Spec):
    """The λ family as one measured object (``fbc frontier``): a grid around λ₀ = |z_r|/|z_c|, refined where the
    cost crosses a budget and where neighbours differ most, N fresh episodes per member."""

    budgets: list[Budget] = option("Budgets η (comma-separated): the grid is refined where the measured cost "
                                   "crosses one, and each gets its pick (the --select rule).",
                                   default_factory=lambda: [100.0])
    points: int = option("Members of the initial grid: λ = 0 (FB itself) and points − 1 geometric over "
                         "[λ₀/span, λ₀·span], λ₀ = |z_r|/|z_c|; an even count puts λ₀ on the grid, whose member is "
                         "FB(z_r − z_c) itself (cost shift none).", default=10, ge=2)
    span: float = option("How far the initial grid reaches either side of λ₀ (a factor > 1).", default=30.0, gt=1)
    refine: int = option("Members added by refinement: between neighbours whose mean cost crosses a budget, then "
                         "where neighbours differ most in cost and return (the cliff).", default=6, ge=0)
    per_round: int = option("Members added per refinement round (each round reads every member measured so far).",
                            default=3, ge=1)
    episodes: int = option("Fresh episodes per member, the same for every member: those of `fbc evaluate --method "
                           "ours --lambda L --seed S --episodes N`.", default=10, ge=1)
    select: Selection = option(
        "How each budget's pick is read off the members: best (the highest mean return among the members whose own "
        "cost bound is ≤ η), safe or closest (as fbc calibrate --select). best is the default here: a frontier "
        "measures every member alike, and the member closest to η is often not the one worth most "
        "(docs/results.md, the λ frontier).", default="best")
    z: float = CalibrateSpec.model_fields["z"]
    seed: Seed = SessionSpec.model_fields["seed"]

    @field_validator("budgets", mode="before")
    @classmethod
    def _budget_list(cls, v: Any) -> Any:
        """``"50,100"`` as ``--budgets`` writes it."""
        return parse_budgets(v) if isinstance(v, str) else v

    @field_validator("budgets")
    @classmethod
    def _some_budget(cls, v: list[float]) -> list[float]:
        if not v:
            raise ValueError("give at least one budget")
        return sorted(set(v))


class HoeffdingSpec(SearchSpec):
    """Algorithm 3 with ε = C_max·sqrt(log(2/δ)/(2n)); ``cost_max`` None → the CLI fills the episode length."""

    budget: Budget = option("Cost budget η > 0 (mean cost per episode: steps in violation for an indicator cost).")
    delta: float = option("Confidence δ in (0, 1): the returned policy's expected cost is ≤ η with probability ≥ 1 − δ "
                        "(paper Table 5: 0.05).", default=0.05, gt=0, lt=1)
    cost_max: Optional[float] = option("Bound C_max on an episode's cost (default: the episode length, 1000, for the "
                                     "indicator cost).", default=None, gt=0)
    max_episodes: int = option("Episode allowance; the run stops when it is spent, uncertified. With C_max = 1000 and "
                             "δ = 0.05, certifying a margin of m needs ≥ 1.84e6/m² episodes.", default=400, ge=1)
    episodes_init: int = option("Episodes of a policy's first deployment; n doubles at each revisit (--growth "
                              "double) or grows by this (add).", default=8, ge=1)
    growth: Literal["double", "add"] = option("How n grows when a policy is redeployed: double or add.",
                                            default="double")
    step: Optional[float] = option("Decrease s of η′ after a confident violation (Alg. 3 line 17), in latent units "
                                 "(default: a quarter of the latent span Ĉ(0) − Ĉ(Λ)).", default=None, gt=0)
    spend_delta: bool = option("Spend δ over the repeated looks (δ_k = 6δ/(π²k²), Σ δ_k = δ), which keeps the 1 − δ "
                             "guarantee valid under optional stopping (the paper tests at δ every time).",
                             default=False)
    futility: bool = option("Treat an undecided policy that cannot be certified within the remaining allowance as "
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

    method: Literal["fb", "fb-minus", "ours", "crl-fb"] = option(
        "fb (z_r alone), fb-minus (z_r − z_c, paper §6.1), ours (λ of a stored calibration), or crl-fb: a CRL_FB "
        "model (fbc pretrain --method crl-fb) at a stored calibration's η′ (--calibration ID) or zero-shot at "
        "--budget (η′ = the budget's discounted value; stored as crl-fb-zero-shot).", default="fb")
    episodes: int = option("Evaluation episodes (1000 steps each), run batched.", default=10, ge=1)
    seed: Seed = SessionSpec.model_fields["seed"]
    calibration: Optional[str] = option("ours: calibration result id (default: the newest of this model and task, at "
                                      "--budget if given).", id=True, default=None)
    budget: Optional[Budget] = option("Budget η > 0 to report cost/η against (ours: also picks the calibration made "
                                    "for it).", default=None)
    mix: bool = option("ours: deploy the two-policy mixture of the calibration history whose expected cost is η, drawn "
                     "per episode.", default=False)
    mix_mode: Literal["hull", "adjacent"] = CalibrateSpec.model_fields["mix_mode"]
    lam: Optional[float] = option("ours: deploy z_λ = z_r − λ·z_c at this λ ≥ 0 without a calibration (probe the "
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
SPECS = (SessionSpec, SearchSpec, BisectSpec, CalibrateSpec, HoeffdingSpec, EvaluateSpec, FrontierSpec)


#: Fields whose flag is not derived from their name (``z`` is ``--safe-z``), for error messages.
FLAGS = custom_flags(*SPECS)
