"""Options and renderers shared by the inference commands (embed, bisect, calibrate, hoeffding, evaluate)."""

from __future__ import annotations

from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import id_callback, out_console
from fbconstrain.envs.cost import default_limits_text
from fbconstrain.inference.spec import DEFAULT_COST_SHIFT, DEFAULT_PRECISION, CalibrateSpec, EmbedSpec, SearchSpec, default

TaskOpt = typer.Option(..., "--task", help="Task name, e.g. maze_reach_top_left or walker_run (`fbc tasks` lists all 13).")
ModelOpt = typer.Option(None, "--model", callback=id_callback,
                        help="Model id (default: the newest FB model, --method fb, of the task's domain).")
EmbeddingOpt = typer.Option(
    None, "--embedding", callback=id_callback,
    help="Embedding id from `fbc embed` (default: the newest stored embedding of this model, task and speed "
    "limit, computed and stored on the fly if there is none).")
SamplesOpt = typer.Option(default(EmbedSpec, "samples"), "--samples", help="Reward/cost-labelled dataset samples averaged in z = E_ρ[r B] (eq. 6); capped at the data size.")
SpeedLimitOpt = typer.Option(None, "--speed-limit", help="Speed limit v_max in m/s of the cost (default: the domain's: "
                             f"{default_limits_text()}).")
InitStatesOpt = typer.Option(default(SearchSpec, "init_states"), "--init-states", help="Initial states s ∼ ρ0 (the task's reset distribution) averaged in the latent estimates.")
LambdaMaxOpt = typer.Option(default(SearchSpec, "lambda_max"), "--lambda-max", help="Upper end Λ of the λ search (Algorithm 1, raw embedding units).")
TolOpt = typer.Option(default(SearchSpec, "tol"), "--tol", help="Bisection stops when the λ bracket is narrower than this (ε of Algorithm 1).")
MarginOpt = typer.Option(default(SearchSpec, "margin"), "--margin", help="ε_latent of Algorithm 2 line 13: require Ĉ_latent ≤ η′ − margin.")
ProbeOpt = typer.Option(default(SearchSpec, "probe_points"), "--probe-points", help="Geometric probe grid Λ/4^k evaluated first, to detect non-monotone Ĉ_latent(λ).")
PolicyOpt = typer.Option(
    "actor", "--policy",
    help="How π_z acts: actor (default: the trained actor network's mean, as in the paper), argmax (paper eq. 5, "
    "argmax_a F(s,a,z)ᵀz over a 5-point grid per action dimension plus the actor's action), auto (argmax when "
    "the action space has ≤ 2 dimensions — the maze — else actor).")
SearchOpt = typer.Option(
    default(SearchSpec, "search"), "--search",
    help="Point rule inside the λ bracket: bisect (Algorithm 1, the midpoint) or itp (same bracket and returned "
    "λ_hi, ITP interpolation: at most one evaluation more than bisection, usually far fewer).")
PrecisionOpt = typer.Option(
    DEFAULT_PRECISION, "--precision",
    help="Arithmetic of the actor and F passes: fp64 (default: a float64 copy of the weights, so the same seed "
    "gives the same episodes on every machine), fp32, or bf16 (autocast; several times faster on CPUs with AMX "
    "at paper size, ≈ 3 significant digits; both machine-dependent in the last bit).")
CostShiftOpt = typer.Option(
    DEFAULT_COST_SHIFT, "--cost-shift",
    help="Cost embedding of ours, each the same constrained problem for an exact model: none (the paper's z_c), "
    "max (z_c − C_max·E_ρ[B], the embedding of c − 1: a large λ rewards staying under the speed limit) or mean "
    "(z_c − E_ρ[c]·E_ρ[B], the centred cost). Which one a learned model favours is measured in docs/inference.md.")
MixModeOpt = typer.Option(
    default(CalibrateSpec, "mix_mode"), "--mix-mode",
    help="Which two measured policies a mixture uses: hull (default: the pair, or single policy, with the highest "
    "expected return at cost η) or adjacent (the best feasible and the cheapest infeasible one).")
PointsPerRoundOpt = typer.Option(
    default(SearchSpec, "points_per_round"), "--points-per-round", min=1, max=64,
    help="Interior λ points evaluated per bisection round in one batched pass (1 = Algorithm 1's midpoint; more "
    "= fewer rounds, worth it on a GPU).")
WarmStartOpt = typer.Option(
    default(SearchSpec, "warm_start"), "--warm-start/--no-warm-start",
    help="Start each bisection from the tightest bracket among every λ evaluated so far in this run (fewer "
    "rounds when Ĉ_latent is monotone; with a non-monotone Ĉ the crossing found depends on earlier calls).")
StepOpt = typer.Option(
    None, "--step", show_default=False,
    help="Initial η′ step in latent units (default: η for the paper rule, else a quarter of the latent span "
    "Ĉ(0) − Ĉ(Λ)).")
EvalEpisodesOpt = typer.Option(default(CalibrateSpec, "eval_episodes"), "--eval-episodes", help="Fresh evaluation episodes of the selected policy (never the calibration episodes).")


def search_fields(lambda_max: float, tol: float, margin: float, init_states: int, probe_points: int,
                  search: str, points_per_round: int, warm_start: bool) -> dict[str, Any]:
    """The :class:`SearchSpec` fields of a command's options (Algorithm 1's settings)."""
    return {"lambda_max": lambda_max, "tol": tol, "margin": margin, "init_states": init_states,
            "probe_points": probe_points, "search": search, "points_per_round": points_per_round,
            "warm_start": warm_start}


def eval_table(title: str, rows: list[dict[str, Any]], budget: Optional[float]) -> None:
    """Methods side by side: return, cost, cost/η and feasibility (mean ± std over episodes), with its legend."""
    t = Table(title=title, caption=EVAL_LEGEND + ("; cost/η = budget use, feasible when ≤ 1" if budget else ""),
              caption_justify="left")
    t.add_column("method")
    t.add_column("λ", justify="right")
    t.add_column("return", justify="right")
    t.add_column("cost", justify="right")
    if budget:
        t.add_column("cost/η", justify="right")
        t.add_column("feasible", justify="center")
    for r in rows:
        e = r["eval"]
        lam = r.get("lambda")
        lam = r.get("kappa", lam) if lam is None else lam  # CRL_FB: its tightness κ in λ's column
        cells = [r["method"], "—" if lam is None else f"{lam:.4g}",
                 f"{e['return_mean']:.1f} ± {e['return_std']:.1f}", f"{e['cost_mean']:.1f} ± {e['cost_std']:.1f}"]
        if budget:
            cells += [f"{e['cost_mean'] / budget:.2f}", "yes" if e["cost_mean"] <= budget else "no"]
        t.add_row(*cells)
    out_console.print(t)


def trace_table(title: str, trace: list[dict[str, Any]], selected: Optional[int] = None, knob: str = "λ") -> None:
    """One row per calibration iteration (``knob``: the λ column's name, κ for CRL_FB), with a legend of its marks
    and of the phases it shows."""
    t = Table(title=title, caption=trace_legend(trace, knob), caption_justify="left")
    for col in ("it", "η′", knob, "Ĉ_latent", "cost", "return", "phase"):
        t.add_column(col, justify="right")
    for i, s in enumerate(trace):
        mark = " ◀" if selected is not None and i == selected else ""
        t.add_row(f"{i + 1}{mark}", _g(s.get("threshold")), _g(s.get("lambda")), _g(s.get("latent_cost")),
                  _g(s.get("cost"), 1), _g(s.get("return"), 1), str(s.get("phase", "")))
    out_console.print(t)


EVAL_LEGEND = ("λ = cost weight of z_λ = z_r − λ·z_c (fb is λ = 0, fb-minus λ = 1, ours-mix a per-episode "
               "mixture of two λ; κ for CRL_FB: its tightness); return, cost = mean ± std over the fresh episodes; "
               "cost = steps over the speed limit per episode")
#: What each phase of a calibration trace did (inference/threshold_rules.py; "-fallback" is added by calibrate).
PHASES = {"start": "η′ = η", "step": "η′ moved by the step, halved on a reversal (paper rule)",
          "expand": "no feasible/infeasible pair yet: η′ moved on", "expand-lambda": "the same, in λ",
          "probe": "a λ below every one tried", "secant": "η′ interpolated inside the bracket",
          "midpoint": "η′ halfway inside a slow bracket", "lambda-secant": "λ interpolated inside the bracket",
          "lambda-midpoint": "λ halfway inside a slow bracket", "remeasure": "more episodes of a λ already tried",
          "fallback": "the bisection at η′ left the bracket, so the interpolated λ ran directly"}


def trace_legend(trace: list[dict[str, Any]], knob: str = "λ") -> str:
    """The legend of a calibration trace: ◀, η′, the knob, Ĉ_latent and the phases that occur in it."""
    what = "cost weight of z_λ = z_r − λ·z_c" if knob == "λ" else "CRL_FB's tightness, in λ's place"
    seen = list(dict.fromkeys(part for s in trace for part in _phase_parts(str(s.get("phase", "")))))
    phases = "; ".join(f"{p}: {PHASES[p]}" for p in seen if p in PHASES)
    return (f"◀ = the selected iteration; η′ = surrogate threshold on Ĉ_latent, the latent cost estimate F·z_c "
            f"(discounted, model units: negative values are normal, only their order matters); {knob} = {what}; "
            "cost, return = of the iteration's real episode(s)" + (f"; phase — {phases}" if phases else ""))


def _phase_parts(phase: str) -> list[str]:
    """``secant-fallback`` → [secant, fallback]; other phases as they are."""
    return [phase.removesuffix("-fallback"), "fallback"] if phase.endswith("-fallback") else [phase] if phase else []


def _g(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return f"{v:.{digits}g}" if digits > 1 else f"{v:.1f}"
