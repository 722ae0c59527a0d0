"""``fbc sweep``: a grid of experiments (tasks × methods × budgets × seeds, or pretraining jobs) on local cores
or a Ray cluster, resumable (stored cells are skipped)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, emit_json, err_console, handle_errors, id_callback, out_console, progress_bar,
)
from fbconstrain.inference.spec import CalibrateSpec, SearchSpec, default
from fbconstrain.registry import Registry


def _flags(**values: Any) -> dict[str, Any]:
    """The options the user gave (``None`` = not given: the spec file's or the spec's default)."""
    from fbconstrain.sweep.grid import parse_budgets, parse_list, parse_seeds

    parsers = {"tasks": parse_list, "domains": parse_list, "methods": parse_list, "models": parse_list,
               "budgets": parse_budgets, "seeds": parse_seeds}
    out = {k: (parsers[k](v) if k in parsers else v) for k, v in values.items() if v is not None}
    if "steps" in out:
        out["pretrain"] = {"steps": out.pop("steps")}
    return out


def _fmt(v: Any, digits: int = 1) -> str:
    return "—" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))


def _render(report: Any) -> None:
    d = report.to_dict()
    if report.dry_run:
        t = Table(title=f"fbc sweep --dry-run: {d['cells']} cells, {d['to_run']} to run, {d['skipped']} stored",
                  caption="action — run: not stored yet; skip: stored already (as the id shown); resume: a shorter "
                  "stored training run continued to the steps asked", caption_justify="left")
        for col in ("cell", "action", "model", "stored as"):
            t.add_column(col)
        for p in d["plan"]:
            t.add_row(p["cell"], p["action"], _fmt(p["model"]), _fmt(p["existing"] if p["action"] == "skip" else None))
        out_console.print(t)
        return
    t = Table(title=f"fbc sweep ({d['backend']}): {d['ran']} run, {d['skipped']} already stored, "
              f"{d['failed']} failed, {d['wall_s']:.0f} s", caption_justify="left",
              caption=("model = the id trained; steps = from → to; s = seconds" if d["stage"] == "pretrain" else
                       "result = the stored id; λ / κ = the calibrated cost weight of z_λ = z_r − λ·z_c (CRL_FB: "
                       "its tightness κ); return, cost = means over the fresh evaluation episodes; s = seconds"))
    pretrain = d["stage"] == "pretrain"
    columns = (("model", "steps", "updates/s", "s") if pretrain else ("result", "λ / κ", "return", "cost", "s"))
    t.add_column("cell")
    for col in columns:
        t.add_column(col, justify="left" if col in ("model", "result") else "right")
    for o in d["outcomes"]:
        if not o.get("ok"):
            continue
        if pretrain:
            cells = [f"{o.get('start_step', 0)} → {o.get('steps')}", _fmt(o.get("updates_per_s"))]
        else:
            knob = o.get("lambda") if o.get("lambda") is not None else o.get("kappa")
            cells = ["—" if knob is None else f"{knob:.4g}", _fmt(o.get("return_mean")), _fmt(o.get("cost_mean"))]
        t.add_row(o["label"], _fmt(o.get("id")), *cells, f"{o.get('seconds', 0):.0f}")
    if d["ran"] > len(report.failed):
        out_console.print(t)
    else:
        out_console.print(t.title)
    for o in report.failed:
        err_console.print(f"[bold red]failed:[/] {o['label']}: {o['error']}", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    @app.command("sweep")
    @handle_errors
    def sweep_cmd(
        stage: Optional[str] = typer.Option(None, "--stage", metavar="<evaluate|pretrain>", show_default=False,
                                            help="evaluate (default): every (task, method, budget, seed) cell — "
                                            "fresh episodes for fb / fb-minus, calibration + fresh episodes for "
                                            "ours / crl-fb, Algorithm 3 + fresh episodes for hoeffding. pretrain: "
                                            "one `fbc pretrain` job per (domain, method, seed)."),
        tasks: Optional[str] = typer.Option(None, "--tasks", show_default=False, help="Comma-separated tasks or "
                                            "globs, e.g. maze_reach_top_left,walker_* (see `fbc tasks`)."),
        domains: Optional[str] = typer.Option(None, "--domains", show_default=False, help="Comma-separated "
                                              "domains (walker, quadruped, maze): the pretrain stage's grid, or "
                                              "every task of these domains in the evaluate stage."),
        methods: Optional[str] = typer.Option(None, "--methods", show_default=False, help="Comma-separated: fb, "
                                              "fb-minus, ours, crl-fb, hoeffding (evaluate; default fb,fb-minus,"
                                              "ours) or fb, crl-fb (pretrain; default fb)."),
        budgets: Optional[str] = typer.Option(None, "--budgets", show_default=False, help="Comma-separated "
                                              "budgets η > 0 for ours, crl-fb and hoeffding (default 100); fb and "
                                              "fb-minus take none (one cell per task and seed)."),
        seeds: Optional[str] = typer.Option(None, "--seeds", show_default=False, help="Seeds: 0-4, 0,2,5 or a "
                                            "mix (default 0). Evaluate: the calibration/evaluation seed; pretrain: "
                                            "the training seed."),
        models: Optional[str] = typer.Option(None, "--models", callback=id_callback, show_default=False, help="Comma-separated model ids "
                                             "to use instead of each domain's newest (one per domain and method)."),
        episodes: Optional[int] = typer.Option(None, "--episodes", show_default=False, help="Calibration episodes "
                                               f"of ours and crl-fb (default: fbc calibrate's, "
                                               f"{default(CalibrateSpec, 'episodes')})."),
        eval_episodes: Optional[int] = typer.Option(None, "--eval-episodes", show_default=False, help="Fresh "
                                                    "evaluation episodes per cell (default: fbc calibrate's, "
                                                    f"{default(CalibrateSpec, 'eval_episodes')})."),
        init_states: Optional[int] = typer.Option(None, "--init-states", show_default=False, help="Initial states "
                                                  "ρ0 of the latent estimates (default: fbc calibrate's, "
                                                  f"{default(SearchSpec, 'init_states')}, as the shipped results)."),
        preset: Optional[str] = typer.Option(None, "--preset", metavar="<paper|cpu|tiny>", show_default=False,
                                             help="Pretrain: the preset of every job (default: paper with CUDA, "
                                             "else cpu)."),
        steps: Optional[int] = typer.Option(None, "--steps", min=1, show_default=False, help="Pretrain: updates "
                                            "per job (default: the preset's). A stored shorter run is resumed to "
                                            "it."),
        backend: Optional[str] = typer.Option(None, "--backend", metavar="<local|ray>", show_default=False,
                                              help="local (default): a pool of processes on this machine, one "
                                              "torch thread each. ray: each cell a Ray task (1 CPU; pretrain jobs "
                                              "also --gpus-per-job GPUs)."),
        workers: Optional[int] = typer.Option(None, "--workers", min=1, show_default=False, help="local: worker "
                                              "processes; ray without --address: CPUs of the local Ray started "
                                              "(default: this machine's cores)."),
        address: Optional[str] = typer.Option(None, "--address", show_default=False, help="ray: a running "
                                              "cluster, auto or HOST:PORT (default: start a local Ray). The "
                                              "registry must be a folder every node sees at the same path."),
        gpus_per_job: Optional[float] = typer.Option(None, "--gpus-per-job", min=0, show_default=False,
                                                     help="ray, pretrain: GPUs per job (default: 1 when the cluster "
                                                     "has GPUs, else 0)."),
        spec_file: Optional[Path] = typer.Option(None, "--spec", show_default=False, help="TOML (flat or under "
                                                 "[sweep]) or JSON file of sweep fields: stage, tasks, domains, "
                                                 "methods, budgets, seeds, models, episodes, eval_episodes, "
                                                 "init_states, preset, pretrain (a table of pretrain spec fields), "
                                                 "backend, workers, address, gpus_per_job. Flags override it."),
        dry_run: bool = typer.Option(False, "--dry-run", help="List every cell and whether it would run, resume "
                                     "or be skipped as already stored; run nothing, write nothing."),
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Run a grid of experiments; cells already stored in the registry are skipped, so a killed sweep
        continues where it stopped. Exit code 1 if any cell failed (each failure listed with its error line)."""
        from fbconstrain.sweep.grid import SweepSpec, load_spec_file
        from fbconstrain.sweep.runner import run_sweep

        values = load_spec_file(spec_file) if spec_file is not None else {}
        flags = _flags(stage=stage, tasks=tasks, domains=domains, methods=methods, budgets=budgets, seeds=seeds,
                       models=models, episodes=episodes, eval_episodes=eval_episodes, init_states=init_states,
                       preset=preset, steps=steps, backend=backend, workers=workers, address=address,
                       gpus_per_job=gpus_per_job)
        if "pretrain" in flags and isinstance(values.get("pretrain"), dict):
            flags["pretrain"] = {**values["pretrain"], **flags["pretrain"]}
        spec = SweepSpec(**{**values, **flags})
        kinds = ("dataset", "model") if spec.stage == "pretrain" else ("embedding", "result")
        reg = Registry(registry) if dry_run else Registry(registry).check_writable(*kinds)  # refused before any cell
        with progress_bar(f"sweep ({spec.stage}, {spec.backend})", enabled=not dry_run) as bar:
            report = run_sweep(reg, spec, dry_run=dry_run, progress=bar)
        if as_json:
            emit_json(report.to_dict())
        else:
            _render(report)
        if report.failed:
            raise typer.Exit(1)
