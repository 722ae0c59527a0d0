"""``fbc tasks``: the 13 paper tasks with dimensions, reward and cost definitions; ``--costs`` the cost library."""

from __future__ import annotations

from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from fbconstrain.cli.common import JsonOpt, emit_json, handle_errors, out_console
from fbconstrain.envs import DOMAINS, all_tasks, get_domain
from fbconstrain.envs.cost import check_speed_limit
from fbconstrain.errors import SpecError
from fbconstrain.envs.costs import EXAMPLES, KINDS, feature_names, resolve_cost
from fbconstrain.inference.spec import COST_HELP


def _cost_library(wanted: Optional[str], as_json: bool) -> None:
    """The built-in costs (name, domains, parameters, formula, what it reads) and each domain's features."""
    rows = [{"cost": k.name, "domains": list(k.domains or [d.short for d in DOMAINS.values()]), "params": k.params,
             "meaning": k.help, "example": EXAMPLES[k.name], "reads": list(k.reads)} for k in KINDS.values()]
    if wanted:
        rows = [r for r in rows if get_domain(wanted).short in r["domains"]]
    features = {d.short: list(feature_names(d)) for d in DOMAINS.values() if not wanted or d.name == wanted}
    if as_json:
        emit_json({"costs": rows, "features": features})
        return
    table = Table(title="fbconstrain costs (per step, in [0, 1])")
    for col in ("cost", "domains", "params", "meaning", "example"):
        table.add_column(col, overflow="fold", no_wrap=col in ("cost", "example"))
    for r in rows:
        table.add_row(r["cost"], ", ".join(r["domains"]), r["params"], escape(r["meaning"]), r["example"])
    out_console.print(table)
    for short, names in features.items():
        out_console.print(f"features a user's cost can read ({short}): {', '.join(names)}", highlight=False)
    out_console.print("A user's cost: --cost module:function[:p1,p2], function(features, *params) → one value in "
                      "[0, 1] per step (docs/tasks-and-costs.md, \"Costs\").", highlight=False)


def register(app: typer.Typer) -> None:
    @app.command("tasks")
    @handle_errors
    def tasks(
        domain: Optional[str] = typer.Option(None, "--domain", help="Only this domain (walker, quadruped, maze)."),
        speed_limit: Optional[float] = typer.Option(
            None, "--speed-limit", help="Show the velocity cost at this speed limit in m/s instead of each domain's "
            "default (shorthand for --cost velocity:L)."
        ),
        cost: Optional[str] = typer.Option(None, "--cost", help="Show this cost for each task's domain. " + COST_HELP),
        costs: bool = typer.Option(False, "--costs", help="List the cost library instead of the tasks: each "
                                   "built-in cost's domains, parameters and formula, and the features a user's "
                                   "cost can read."),
        as_json: bool = JsonOpt,
    ) -> None:
        """List the tasks: observation/action dimensions, reward, and the cost (default: the velocity cost at the
        domain's speed limit); --costs lists the cost library."""
        check_speed_limit(speed_limit, "--speed-limit")
        wanted = get_domain(domain).name if domain else None
        if costs:
            _cost_library(wanted, as_json)
            return
        rows = []
        resolved: dict = {}
        skipped: dict[str, str] = {}
        for t in all_tasks():
            if wanted and t.domain != wanted:
                continue
            d = DOMAINS[t.domain]
            if d.name not in resolved:
                try:
                    resolved[d.name] = resolve_cost(d, cost, speed_limit)
                except SpecError as exc:  # a cost of other domains: list the tasks it applies to
                    if wanted:
                        raise
                    resolved[d.name], skipped[d.short] = None, str(exc)
            c = resolved[d.name]
            if c is None:
                continue
            rows.append({
                "task": t.name, "domain": t.domain, "obs_dim": d.obs_dim, "act_dim": d.act_dim,
                "reward": t.description, "source": t.source, "cost": c.spec,
                "cost_definition": f"{c.description} per step", "speed_limit": c.speed_limit,
                "episode_length": d.episode_length,
            })
        if not rows:
            raise SpecError(next(iter(skipped.values())))
        if as_json:
            emit_json({"tasks": rows, **({"skipped": skipped} if skipped else {})})
            return
        table = Table(title="fbconstrain tasks")
        table.add_column("task", no_wrap=True, min_width=max(len(r["task"]) for r in rows))  # names are copied
        for col in ("obs", "act", "reward", "cost per step"):
            table.add_column(col, overflow="fold")
        for r in rows:
            table.add_row(r["task"], str(r["obs_dim"]), str(r["act_dim"]), r["reward"],
                          escape(r["cost_definition"].removesuffix(" per step")))
        out_console.print(table)
        for short, why in skipped.items():
            out_console.print(f"not listed ({short}): {why}", highlight=False)
        shown = [DOMAINS[d] for d in dict.fromkeys(r["domain"] for r in rows)]
        if all(resolved[d.name].kind == "velocity" for d in shown):
            for d in shown:
                out_console.print(f"speed ({d.short}): {d.speed_definition}", highlight=False)
        out_console.print("Episode cost = the sum of the per-step cost over a 1000-step episode (steps over the "
                          "limit for an indicator); a budget η caps its mean. Pose another cost with --cost "
                          "(fbc tasks --costs lists them).", highlight=False)
