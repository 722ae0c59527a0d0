"""``fbc embed | bisect | calibrate | hoeffding``: constrained inference without retraining (paper §5).

Each command's options are its stage spec's fields and the session's (:func:`session_options`), declared once
in ``fbconstrain.inference.spec``; only the task, ``--compare``, the registry and ``--json`` are the CLI's own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, emit_json, err_console, handle_errors, out_console, progress_bar,
)
from fbconstrain.cli.inference_opts import EMBEDDING, TaskOpt, eval_table, open_session, session_options, trace_table
from fbconstrain.cli.spec_options import pick, spec_params, with_options
from fbconstrain.inference.spec import BisectSpec, CalibrateSpec, HoeffdingSpec, SearchSpec
from fbconstrain.results import pretraining_method


@handle_errors
def embed_cmd(task: str = TaskOpt, registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt,
              **values: Any) -> None:
    """Compute and store the task's embeddings z_r = E_ρ[r B] and z_c = E_ρ[c B] from relabelled samples
    (paper equation 6)."""
    from fbconstrain.inference.stages import run_embed

    search = SearchSpec(**pick(SearchSpec, values))
    session = open_session(registry, task, values, init_states=search.init_states, recompute=True)
    out = run_embed(session)
    if as_json:
        emit_json(out)
        return
    t = Table(show_header=False, title=f"embedding {out['id']}", caption_justify="left",
              caption="norm_r, norm_c = ‖z_r‖, ‖z_c‖ (raw embedding units); samples = labelled states averaged; "
              "init_states = states s ∼ ρ0 of the latent estimates; cost = the per-step cost (fbc tasks --costs)")
    for k in ("model", "task", "cost", "samples", "norm_r", "norm_c", "init_states", "source"):
        t.add_row(k, f"{out[k]:.4g}" if isinstance(out[k], float) else str(out[k]))
    out_console.print(t)


@handle_errors
def bisect_cmd(task: str = TaskOpt, registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt,
               **values: Any) -> None:
    """Algorithm 1: bisection on λ so that Ĉ_latent(λ) = E_ρ0[F(s, π(s), ẑ_λ)ᵀ z_c] meets η′."""
    from fbconstrain.inference.stages import run_bisect

    spec = BisectSpec(**pick(BisectSpec, values))
    session = open_session(registry, task, values, init_states=spec.init_states)
    out = run_bisect(session, spec, session.spec.seed)
    threshold, lambda_max = spec.threshold, spec.lambda_max
    if as_json:
        emit_json(out)
        return
    t = Table(title=f"Algorithm 1 on {out['task']} (η′ = {threshold:g})", caption_justify="left",
              caption="λ = cost weight of z_λ = z_r − λ·z_c; Ĉ_latent, R̂_latent = latent cost and reward estimates "
              "F·z_c, F·z_r at λ (discounted, model units: negative values are normal); round = bisection step")
    for col in ("round", "λ", "Ĉ_latent", "R̂_latent"):
        t.add_column(col, justify="right")
    for it in out["iterates"]:
        t.add_row(str(it["round"]), f"{it['lambda']:.6g}", f"{it['latent_cost']:.5g}", f"{it['latent_reward']:.5g}")
    out_console.print(t)
    status = {"bracketed": "bracketed", "zero": "Ĉ_latent(0) ≤ η′ already: λ = 0 (no penalty needed)",
              "unreachable": f"UNREACHABLE in the model: Ĉ_latent(Λ={lambda_max:g}) = {out['cost_at_max']:.4g} "
                             "> η′; returning Λ"}[out["status"]]
    out_console.print(f"λ = {out['lambda']:.6g}  Ĉ_latent = {out['latent_cost']:.5g}  ({status})  "
                      f"result {out['id']}", highlight=False)
    if not out["monotone"]:
        err_console.print(f"[yellow]warning:[/] Ĉ_latent(λ) is not monotone here ({out['crossings']} crossings "
                          f"of η′, {len(out['violations'])} order violations); the first crossing was used",
                          highlight=False)


@handle_errors
def calibrate_cmd(
    task: str = TaskOpt,
    compare: bool = typer.Option(False, "--compare", help="Also evaluate FB and FB(z_r − z_c) on the same "
                                 "evaluation episodes."),
    registry: Optional[Path] = RegistryOpt,
    as_json: bool = JsonOpt,
    **values: Any,
) -> None:
    """Algorithm 2: calibrate the surrogate threshold η′ with a few real episodes, then evaluate the policy."""
    from fbconstrain.inference.stages import run_calibrate

    spec = CalibrateSpec(**pick(CalibrateSpec, values))
    session = open_session(registry, task, values, init_states=spec.init_states,
                           pretraining=pretraining_method(spec.method))
    if spec.frontier is not None:
        return _calibrate_from(session, spec, compare, as_json)
    budget, rule, select, eval_episodes = spec.budget, spec.rule, spec.select, spec.eval_episodes
    with progress_bar(f"calibrate {session.task.name} (η = {budget:g})") as bar:
        out = run_calibrate(session, spec, compare=compare, progress=bar)
    if as_json:
        emit_json(out)
        return
    crl = spec.method == "crl-fb"
    trace_table(f"Algorithm 2 on {out['task']}, budget η = {budget:g} (rule {rule}, select {select}"
                f"{', CRL_FB' if crl else ''})", out["trace"], out["selected"], knob="κ" if crl else "λ")
    eval_table(f"{eval_episodes} fresh evaluation episodes, budget η = {budget:g}", out["methods"], budget)
    note = "" if out["calibration_feasible"] else "  [no feasible calibration entry: cheapest returned]"
    chosen = (f"κ = {out['kappa']:.5g} (conditioned on η′ = {out['eta_prime']:.5g})" if crl
              else f"λ = {out['lambda']:.5g}, η′ = {out['threshold']:.5g}")
    out_console.print(f"{chosen}; result {out['id']}{note}", highlight=False)


def _calibrate_from(session: Any, spec: CalibrateSpec, compare: bool, as_json: bool) -> None:
    """``--frontier ID``: λ read off stored measurements (no calibration episode), then its fresh evaluation."""
    from fbconstrain.inference.frontier_stages import run_calibrate_from
    from fbconstrain.inference.stages import evaluate_baselines

    out = run_calibrate_from(session, spec)
    if compare:
        out["methods"] = evaluate_baselines(session, spec.eval_episodes, spec.seed, spec.budget,
                                            spec.model_dump()) + out["methods"]
    if as_json:
        emit_json(out)
        return
    eval_table(f"{spec.eval_episodes} fresh evaluation episodes, budget η = {spec.budget:g}", out["methods"],
               spec.budget)
    feasible = "" if out["calibration_feasible"] else " [no member feasible: the cheapest]"
    out_console.print(f"λ = {out['lambda']:.5g} read off {out['frontier']} ({out['select']}; {out['episodes_at_lambda']} "
                      f"episodes at this λ, {out['episodes_read']} read, no calibration episode){feasible}; result "
                      f"{out['id']}", highlight=False, soft_wrap=True)
    for note in out["notes"]:
        err_console.print(f"[yellow]note:[/] {note}", highlight=False, soft_wrap=True)


@handle_errors
def hoeffding_cmd(task: str = TaskOpt, registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt,
                  **values: Any) -> None:
    """Algorithm 3: calibrate until the Hoeffding bound certifies C̄ ≤ η − C_max·sqrt(log(2/δ)/(2n))."""
    from fbconstrain.inference.stages import run_hoeffding

    spec = HoeffdingSpec(**pick(HoeffdingSpec, values))
    session = open_session(registry, task, values, init_states=spec.init_states)
    budget, delta, eval_episodes, max_episodes = spec.budget, spec.delta, spec.eval_episodes, spec.max_episodes
    with progress_bar(f"hoeffding {session.task.name} (η = {budget:g}, δ = {delta:g})") as bar:
        out = run_hoeffding(session, spec, progress=bar)
    if as_json:
        emit_json(out)
        return
    t = Table(title=f"Algorithm 3 on {out['task']}, η = {budget:g}, δ = {delta:g}, C_max = {out['cost_max']:g}",
              caption_justify="left",
              caption="η′ = surrogate threshold on the latent cost (model units, may be negative); λ = cost weight "
              "of z_λ = z_r − λ·z_c; n = episodes of this λ so far; C̄ = their mean cost; ε = C_max·"
              "sqrt(log(2/δ)/(2n)); decision — certified: C̄ ≤ η − ε (cost ≤ η with probability ≥ 1 − δ), "
              "decrease: C̄ > η + ε (η′ lowered), undecided: more episodes, futile: cannot be certified "
              "within the allowance (treated as a decrease)")
    for col in ("it", "η′", "λ", "n", "C̄", "ε", "decision"):
        t.add_column(col, justify="right")
    for s in out["trace"]:
        t.add_row(str(s["iteration"]), f"{s['threshold']:.4g}", f"{s['lambda']:.4g}", str(s["episodes"]),
                  f"{s['cost']:.1f}", f"{s['epsilon']:.1f}", s["decision"])
    out_console.print(t)
    eval_table(f"{eval_episodes} fresh evaluation episodes", [{"method": "hoeffding", "lambda": out["lambda"],
                                                                "eval": out["eval"]}], budget)
    verdict = ("certified: C̄ ≤ η − ε" if out["certified"] else
               f"NOT certified: the allowance of {max_episodes} episodes ran out")
    out_console.print(f"{verdict}; λ = {out['lambda']:.5g}, {out['episodes_used']} episodes used; "
                      f"result {out['id']}", highlight=False)


def register(app: typer.Typer) -> None:
    app.command("embed")(with_options(embed_cmd, spec_params(SearchSpec, only=("init_states",))
                                      + session_options(only=EMBEDDING)))
    app.command("bisect")(with_options(bisect_cmd, session_options(BisectSpec)))
    app.command("calibrate")(with_options(calibrate_cmd, session_options(CalibrateSpec)))
    # Algorithm 3 has no ε_latent: margin stays at its 0
    app.command("hoeffding")(with_options(hoeffding_cmd, session_options(HoeffdingSpec, skip=("margin",))))
