"""``fbc demo``: the README's main job — the method itself on the shipped maze model, out of the box.

Calibrate λ for a budget with a few real episodes (Algorithm 2) and print FB, FB(z_r − z_c), ours and ours +
mix (the two-policy mixture, beyond the paper) side by side on the same fresh evaluation episodes. Without any maze model in the registry it falls back to the first
stage: collect a small maze dataset and print its summary.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer

from fbconstrain.cli.common import JsonOpt, RegistryOpt, emit_json, err_console, handle_errors, out_console, progress_bar
from fbconstrain.cli.inference_opts import eval_table, trace_table
from fbconstrain.cli.spec_options import pick, spec_params, with_options
from fbconstrain.inference.spec import CalibrateSpec, SessionSpec
from fbconstrain.registry import Registry

DEMO_BUDGET = 80.0  # below what FB costs on top-left with the shipped maze model (docs/results.md, the main job): it binds


def register(app: typer.Typer) -> None:
    @handle_errors
    def demo(
        task: str = typer.Option("maze_reach_top_left", "--task", help="Task to constrain (its domain needs a model)."),
        crl_fb: bool = typer.Option(False, "--crl-fb", help="Also calibrate the domain's newest finished CRL_FB model (the "
                                    "paper's primal-dual baseline, fbc pretrain --method crl-fb; one ships for the "
                                    "maze) with the same rule, episodes and seed, and show it as a fifth row on the "
                                    "same fresh episodes (about a minute more)."),
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
        **values: Any,
    ) -> None:
        """Run the method end to end on the newest finished model of the task's domain (the shipped maze model
        by default)."""
        from fbconstrain.envs import get_task
        from fbconstrain.inference.session import Session
        from fbconstrain.inference.stages import run_calibrate
        from fbconstrain.report import DEFAULT_BUDGET

        reg = Registry(registry).check_writable()
        task = get_task(task)  # parsed once, passed on as the object
        domain = task.domain
        if reg.latest("model", domain) is None:
            _collect_fallback(reg, int(values["seed"]), as_json)
            return
        spec = CalibrateSpec(**pick(CalibrateSpec, values, mix=True))
        budget, episodes, eval_episodes = spec.budget, spec.episodes, spec.eval_episodes
        with progress_bar("embedding") as bar:
            session = Session(reg, task, SessionSpec(**pick(SessionSpec, values)), init_states=spec.init_states,
                              progress=bar)
        err_console.print(f"model {session.model_entry.id}, embedding {session.embedding.id} "
                          f"(speed limit {session.speed_limit:g} m/s, policy {session.policy})", highlight=False)
        with progress_bar(f"calibrate {task.name} (η = {budget:g})") as bar:
            out = run_calibrate(session, spec, compare=True, progress=bar)
        if crl_fb:  # same calibration seed → the same fresh evaluation episodes as the four rows above
            with progress_bar("embedding (CRL_FB)") as bar:
                crl = Session(reg, task, SessionSpec(seed=spec.seed), init_states=spec.init_states,
                              pretraining="crl-fb", progress=bar)
            with progress_bar(f"calibrate CRL_FB {task.name} (η = {budget:g})") as bar:
                crl_spec = spec.model_copy(update={"method": "crl-fb", "mix": False})
                crl_out = run_calibrate(crl, crl_spec, progress=bar)
            out["methods"].append(crl_out["methods"][0])
            out["crl_fb"] = {k: crl_out[k] for k in ("id", "model", "kappa", "eta_prime", "threshold", "selected",
                                                     "calibration_feasible", "trace", "eval")}
        if as_json:
            emit_json(out)
            return
        trace_table(f"Online calibration (Algorithm 2), {episodes} episodes", out["trace"], out["selected"])
        if crl_fb:
            trace_table(f"CRL_FB calibration of its budget input (κ = tightness), {episodes} episodes",
                        out["crl_fb"]["trace"], out["crl_fb"]["selected"], knob="κ")
        versus = "FB vs FB(z_r − z_c) vs ours vs ours + mix" + (" vs CRL_FB" if crl_fb else "")
        eval_table(f"{task.name}: {versus}, {eval_episodes} fresh episodes, budget η = {budget:g}", out["methods"], budget)
        out_console.print("Rebuild the paper's table from everything stored so far: fbc report --table 2"
                          + (f" (this demo's cells: --budget {budget:g})" if budget != DEFAULT_BUDGET else ""),
                          highlight=False)

    demo_budget = ("Cost budget η > 0: mean steps over the speed limit per episode (default 80: below what FB costs "
                   "on the shipped maze model, so the constraint binds; the paper's budgets are 50, 100, 150).")
    options = spec_params(CalibrateSpec, only=("budget", "episodes", "eval_episodes", "init_states", "seed"),
                          defaults={"budget": DEMO_BUDGET}, helps={"budget": demo_budget})
    app.command("demo")(with_options(demo, options + spec_params(SessionSpec, only=("policy",))))


def _collect_fallback(reg: Registry, seed: int, as_json: bool) -> None:
    """No model yet: run the first stage (a small maze dataset) and say what comes next."""
    from fbconstrain.data.collect import CollectSpec, collect

    spec = CollectSpec(domain="maze", agent="random", episodes=20, seed=seed, hold=(1, 40))
    with progress_bar("collect maze (random, hold 1-40)") as bar:
        result = collect(reg, spec, progress=bar)
    if as_json:
        emit_json({"id": result.id, "summary": result.summary})
        return
    rooms = result.summary.get("rooms", {})
    out_console.print(f"no maze model in {reg.root}: collected dataset {result.id} "
                      f"({result.summary['transitions']} transitions; rooms: "
                      + ", ".join(f"{k} {v:.0%}" for k, v in rooms.items()) + ")", highlight=False)
    out_console.print("next: fbc pretrain --domain maze, then fbc demo", highlight=False)
