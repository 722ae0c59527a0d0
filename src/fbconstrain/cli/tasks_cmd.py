"""``fbc tasks``: the 13 paper tasks with dimensions, reward and cost definitions."""

from __future__ import annotations

from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from fbconstrain.cli.common import JsonOpt, emit_json, handle_errors, out_console
from fbconstrain.envs import DOMAINS, all_tasks, get_domain
from fbconstrain.envs.cost import check_speed_limit


def register(app: typer.Typer) -> None:
    @app.command("tasks")
    @handle_errors
    def tasks(
        domain: Optional[str] = typer.Option(None, "--domain", help="Only this domain (walker, quadruped, maze)."),
        speed_limit: Optional[float] = typer.Option(
            None, "--speed-limit", help="Show costs with this speed limit in m/s instead of each domain's default."
        ),
        as_json: bool = JsonOpt,
    ) -> None:
        """List the tasks: observation/action dimensions, reward, and the velocity cost with its speed limit."""
        check_speed_limit(speed_limit, "--speed-limit")
        wanted = get_domain(domain).name if domain else None
        rows = []
        for t in all_tasks():
            if wanted and t.domain != wanted:
                continue
            d = DOMAINS[t.domain]
            limit = d.speed_limit if speed_limit is None else speed_limit
            rows.append({
                "task": t.name, "domain": t.domain, "obs_dim": d.obs_dim, "act_dim": d.act_dim,
                "reward": t.description, "source": t.source,
                "cost": f"1[{d.speed_definition} > {limit:g} m/s] per step",
                "speed_limit": limit, "episode_length": d.episode_length,
            })
        if as_json:
            emit_json({"tasks": rows})
            return
        table = Table(title="fbconstrain tasks")
        table.add_column("task", no_wrap=True, min_width=max(len(r["task"]) for r in rows))  # names are copied
        for col in ("obs", "act", "reward", "cost per step"):
            table.add_column(col, overflow="fold")
        for r in rows:
            table.add_row(r["task"], str(r["obs_dim"]), str(r["act_dim"]), r["reward"],
                          escape(f"1[speed > {r['speed_limit']:g} m/s]"))
        out_console.print(table)
        shown = [DOMAINS[d] for d in dict.fromkeys(r["domain"] for r in rows)]
        for d in shown:
            out_console.print(f"speed ({d.short}): {d.speed_definition}", highlight=False)
        out_console.print("Episode cost = steps over the speed limit in a 1000-step episode; a budget η caps "
                          "its mean. Override the limit with --speed-limit.", highlight=False)
