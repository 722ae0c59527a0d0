"""Options, the session and renderers shared by the inference commands (embed, bisect, calibrate, hoeffding,
evaluate, demo); each option is generated from its spec field (:mod:`fbconstrain.cli.spec_options`)."""

from __future__ import annotations

from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import out_console, progress_bar
from fbconstrain.cli.spec_options import pick, spec_params
from fbconstrain.inference.spec import SessionSpec
from fbconstrain.records import knob_of
from fbconstrain.registry import Registry
from fbconstrain.results import budget_use, is_feasible

TaskOpt = typer.Option(..., "--task", help="Task name, e.g. maze_reach_top_left or walker_run (`fbc tasks` lists all 13).")
#: SessionSpec fields an embedding depends on (``fbc embed`` takes only these).
EMBEDDING = ("model", "samples", "speed_limit", "cost", "device", "seed")


def session_options(*specs: type, skip: tuple[str, ...] = (), **kw: Any) -> list:
    """The options of a command that opens a :class:`Session`: its stage ``specs``' fields, then the session's
    (model, embedding, how the policy acts); a field in both (``seed``) is one option."""
    return spec_params(*specs, SessionSpec, skip=skip, **kw)


def open_session(registry: Any, task: Any, values: dict[str, Any], *, init_states: int, pretraining: str = "fb",
                 recompute: bool = False) -> Any:
    """The :class:`Session` of a command's options (``values``), its registry checked writable first and the
    embedding's progress shown."""
    from fbconstrain.inference.session import Session

    spec = SessionSpec(**pick(SessionSpec, values))  # refused before the model is loaded
    reg = Registry(registry).check_writable("embedding", "result")
    with progress_bar("embedding (B over labelled samples)") as bar:
        return Session(reg, task, spec, init_states=init_states, pretraining=pretraining, recompute=recompute,
                       progress=bar)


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
        lam = knob_of(r)[1]  # CRL_FB: its tightness κ in λ's column
        cells = [r["method"], "—" if lam is None else f"{lam:.4g}",
                 f"{e['return_mean']:.1f} ± {e['return_std']:.1f}", f"{e['cost_mean']:.1f} ± {e['cost_std']:.1f}"]
        if budget:
            use, ok = budget_use(e["cost_mean"], budget), is_feasible(e["cost_mean"], budget)
            cells += [f"{use:.2f}", "yes" if ok else "no"]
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
        t.add_row(f"{i + 1}{mark}", _g(s.get("threshold")), _g(knob_of(s)[1]), _g(s.get("latent_cost")),
                  _g(s.get("cost"), 1), _g(s.get("return"), 1), str(s.get("phase", "")))
    out_console.print(t)


EVAL_LEGEND = ("λ = cost weight of z_λ = z_r − λ·z_c (fb is λ = 0, fb-minus λ₀ = |z_r|/|z_c|, ours-mix a per-episode "
               "mixture of two λ; κ for CRL_FB: its tightness); return, cost = mean ± std over the fresh episodes; "
               "cost = the per-step cost summed over the episode (velocity cost: steps over the limit)")
#: What each phase of a calibration trace did (inference/calibration/threshold_rules.py; "-fallback" is added by calibrate).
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
