"""``fbc demo``: the README's main job — the point of the method on a shipped model, out of the box.

Measure the λ family z_λ = z_r − λ·z_c of one task once (``fbc frontier``: FB is its member at λ = 0,
FB(z_r − z_c) its member at λ₀ = |z_r|/|z_c|), read λ off it for two or three budgets with no calibration
episode, and evaluate FB, FB(z_r − z_c) and each budget's ours on the same fresh episodes of another seed: ours
moves with the budget, FB(z_r − z_c) cannot, FB violates. It writes the frontier's picture. In a registry without
any model it falls back to the first stage: collect a small maze dataset.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.markup import escape
from rich.table import Table

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, check_output_path, emit_json, err_console, handle_errors, out_console, progress_bar,
)
from fbconstrain.cli.spec_options import pick, spec_params, with_options
from fbconstrain.inference.spec import CalibrateSpec, FrontierSpec, SessionSpec
from fbconstrain.registry import Registry
from fbconstrain.seeds import MAX_SEED

#: The demo's task: on the shipped walker model FB costs ≈ 180 at 1.2 m/s, FB(z_r − z_c) ≈ 60 at half FB's
#: return, and the family holds members near FB's return at a third of its cost (docs/results.md, the main job).
DEMO_TASK = "walker_stand"
DEMO_BUDGETS = "50,100,150"  # the paper's budgets (Table 4)


def _eval_seed(seed: int) -> int:
    """The fresh episodes' seed: another stream than the frontier's (``seed`` + 1, or − 1 at the top)."""
    return seed + 1 if seed < MAX_SEED else seed - 1


@handle_errors
def demo(
    *,
    task: str = typer.Option(DEMO_TASK, "--task", help="Task to constrain (its domain needs a model)."),
    out: Optional[Path] = typer.Option(None, "--out", help="PNG of the frontier (default: frontier.png).",
                                       show_default=False),
    crl_fb: bool = typer.Option(False, "--crl-fb", help="Also CRL_FB, the primal-dual baseline, zero-shot at each "
                                "budget on the same fresh episodes (the newest finished CRL_FB model of the task's "
                                "domain: fbc pretrain --method crl-fb; the maze ships one)."),
    registry: Optional[Path] = RegistryOpt,
    as_json: bool = JsonOpt,
    **values: Any,
) -> None:
    """Measure the task's λ family once, read λ off it for each budget, and compare FB, FB(z_r − z_c) and ours on
    the same fresh episodes (the newest finished model of the task's domain: a shipped one by default)."""
    from fbconstrain.envs import get_task
    from fbconstrain.inference.frontier_stages import run_calibrate_from, run_frontier
    from fbconstrain.inference.session import Session
    from fbconstrain.inference.stages import evaluate_baselines

    reg = Registry(registry).check_writable()
    task_spec = get_task(task)  # parsed once, passed on as the object
    if reg.latest("model") is None:  # a registry without any model: the first stage
        _collect_fallback(reg, int(values["seed"]), as_json)
        return
    fspec = FrontierSpec(**pick(FrontierSpec, values))
    seed = _eval_seed(fspec.seed)
    picking = CalibrateSpec(budget=fspec.budgets[0], frontier="pending", select=fspec.select, z=fspec.z, seed=seed,
                            eval_episodes=values["eval_episodes"])  # refused before any work
    eval_episodes = picking.eval_episodes
    png = check_output_path(out, "frontier.png")
    with progress_bar("embedding") as bar:
        session = Session(reg, task_spec, SessionSpec(**pick(SessionSpec, values)), progress=bar)
    err_console.print(f"model {session.model_entry.id}, embedding {session.embedding.id} (cost "
                      f"{escape(session.cost.description)}, policy {session.policy})", highlight=False)
    with progress_bar(f"frontier {task_spec.name} (members)") as bar:
        front = run_frontier(session, fspec, progress=bar)
    baselines = {r["method"]: r for r in evaluate_baselines(session, eval_episodes, seed, None, fspec.model_dump())}
    crl = _crl_rows(reg, task_spec, values, fspec.budgets, eval_episodes, seed) if crl_fb else None
    rows = []
    for budget in fspec.budgets:
        pick_ = run_calibrate_from(session, picking.model_copy(update={"budget": budget, "frontier": front["id"]}))
        rows.append({"budget": budget, "lambda": pick_["lambda"], "id": pick_["id"], "eval": pick_["eval"],
                     "feasible_on_frontier": pick_["calibration_feasible"]})
    from fbconstrain import plots
    from fbconstrain.results import load_frontier

    record, _ = load_frontier(reg, front["id"])
    path = plots.members_plot(record, png)
    result = {"task": task_spec.name, "model": session.model_entry.id, "cost": session.cost.spec,
              "cost_definition": session.cost.description, "frontier": front["id"],
              "members": len(front["members"]), "episodes": fspec.episodes, "eval_seed": seed,
              "eval_episodes": eval_episodes, "select": fspec.select, "plot": str(path),
              "fb": baselines["fb"]["eval"], "fb-minus": baselines["fb-minus"]["eval"], "ours": rows}
    if crl is not None:
        result["crl-fb"] = crl
    if as_json:
        emit_json(result)
        return
    _render(result)


def _crl_rows(reg: Registry, task: Any, values: dict[str, Any], budgets: list[float], episodes: int,
              seed: int) -> list[dict[str, Any]]:
    """CRL_FB zero-shot (η′ from each budget, eq. 8) on the demo's fresh episodes, stored like ``fbc evaluate``'s."""
    from fbconstrain.inference.session import Session
    from fbconstrain.inference.spec import EvaluateSpec
    from fbconstrain.inference.stages import run_evaluate

    with progress_bar("embedding (CRL_FB)") as bar:
        spec = SessionSpec(**{**pick(SessionSpec, values), "model": None, "embedding": None})  # its own model
        session = Session(reg, task, spec, pretraining="crl-fb", progress=bar)
    rows = []
    for budget in budgets:
        out = run_evaluate(session, EvaluateSpec(method="crl-fb", budget=budget, episodes=episodes, seed=seed))
        rows.append({"budget": budget, "kappa": out["kappa"], "id": out["id"], "model": session.model_entry.id,
                     "eval": out["eval"]})
    return rows


def _cell(e: dict[str, Any], budget: float) -> str:
    over = " ✗" if e["cost_mean"] > budget else ""
    return f"{e['return_mean']:.0f} / {e['cost_mean']:.0f}{over}"


def _render(r: dict[str, Any]) -> None:
    """One row per budget: FB, FB(z_r − z_c) and ours (return / cost on the same fresh episodes)."""
    t = Table(title=f"{r['task']}: return / cost on {r['eval_episodes']} fresh episodes (seed {r['eval_seed']}), "
              f"λ read off frontier {r['frontier']} ({r['members']} members × {r['episodes']} episodes)",
              caption=f"cost = Σ over the 1000-step episode of {escape(r['cost_definition'])}; "
              "✗ = over the budget η; "
              f"ours = z_λ at the λ the {r['select']} rule reads off the frontier for η, no calibration episode; "
              "FB and FB(z_r − z_c) ignore the budget", caption_justify="left")
    crl = r.get("crl-fb")
    for col in ("η", "FB", "FB(z_r − z_c)", "ours (λ)") + (("CRL_FB zero-shot (κ)",) if crl else ()):
        t.add_column(col, justify="right")
    for i, row in enumerate(r["ours"]):
        b = row["budget"]
        extra = (f"{_cell(crl[i]['eval'], b)}  ({crl[i]['kappa']:.3g})",) if crl else ()
        t.add_row(f"{b:g}", _cell(r["fb"], b), _cell(r["fb-minus"], b),
                  f"{_cell(row['eval'], b)}  ({row['lambda']:.3g})", *extra)
    out_console.print(t)
    out_console.print(f"wrote {r['plot']} (the family's return against cost, FB and FB(z_r − z_c) marked, each "
                      "budget's pick labelled); Algorithm 2 with 30 episodes instead: fbc calibrate --task "
                      f"{r['task']} --budget η", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    options = spec_params(FrontierSpec, defaults={"budgets": DEMO_BUDGETS})
    options += spec_params(CalibrateSpec, only=("eval_episodes",)) + spec_params(SessionSpec, only=("policy", "cost"))
    app.command("demo")(with_options(demo, options, before="out"))


def _collect_fallback(reg: Registry, seed: int, as_json: bool) -> None:
    """No model yet: run the first stage (a small maze dataset) and say what comes next."""
    from fbconstrain.data.collect import collect
    from fbconstrain.data.spec import CollectSpec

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
