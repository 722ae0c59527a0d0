"""``fbc collect``: collect a reward-free dataset (random or RND agent) into the registry and summarise it."""

from __future__ import annotations

import os
from enum import Enum
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.envs.tasks import default_limits_text
from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, SeedOpt, emit_json, handle_errors, out_console, progress_bar, registry_from,
)
from fbconstrain.errors import SpecError


class Agent(str, Enum):
    random = "random"
    rnd = "rnd"


class Start(str, Enum):
    default = "default"
    uniform = "uniform"


def parse_hold(text: str) -> tuple[int, int]:
    """``"K"`` → (K, K); ``"LO-HI"`` → (LO, HI); anything else is a :class:`SpecError`."""
    parts = str(text).strip().split("-")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or min(values) < 1 or values[0] > values[-1]:
        raise SpecError(f"--hold must be K or LO-HI with 1 ≤ LO ≤ HI (steps), got {text!r}")
    return values[0], values[-1]


def render_summary(summary: dict[str, Any]) -> None:
    """Print a dataset summary (per-task labels, maze rooms) as tables on stdout."""
    from fbconstrain.data.summary import summary_rows

    from rich.markup import escape

    sampled = summary.get("evaluated_transitions", 0)
    note = "" if summary.get("stride", 1) == 1 else f"; labels estimated on {sampled} (every {summary['stride']}th)"
    table = Table(title=f"{summary.get('episodes')} episodes, {summary.get('transitions')} transitions",
                  caption=escape(f"cost = 1[speed > {summary.get('speed_limit'):g} m/s]{note}"))
    for col in ("task", "reward > 0", "mean reward", "cost = 1"):
        table.add_column(col, justify="left" if col == "task" else "right")
    for row in summary_rows(summary):
        table.add_row(*row)
    out_console.print(table)
    rooms = summary.get("rooms")
    if rooms:
        out_console.print("states per room: " + ", ".join(f"{k.replace('_', '-')} {v:.1%}" for k, v in rooms.items()),
                          highlight=False)


def register(app: typer.Typer) -> None:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)

    @app.command("collect")
    @handle_errors
    def collect(
        domain: str = typer.Option("maze", "--domain", help="Domain: walker, quadruped or maze (= point_mass_maze)."),
        agent: Agent = typer.Option(Agent.random, "--agent", help="Exploration agent: random (uniform actions in "
                                    "[-1, 1]) or rnd (Random Network Distillation driving a TD3-style actor-critic, "
                                    "as ExORL collected its data; ~5 s of CPU per episode)."),
        episodes: int = typer.Option(20, "--episodes", min=1, help="Episodes to collect, 1000 control steps each."),
        seed: int = SeedOpt,
        workers: Optional[int] = typer.Option(None, "--workers", min=1, help=f"Worker processes (default: the cores "
                                              f"available, here {cores}). The random agent's data does not depend "
                                              "on it; rnd runs one learner per worker, so it does.",
                                              show_default=False),
        speed_limit: Optional[float] = typer.Option(None, "--speed-limit", help="Speed limit v_max in m/s for the "
                                                    "cost summary, stored with the dataset (default: the domain's: "
                                                    f"{default_limits_text()}).", show_default=False),
        hold: str = typer.Option("1", "--hold", "--action-repeat", help="random agent: hold each random action for K "
                                 "control steps, or for K drawn uniformly from LO-HI per action (e.g. 1-40); every "
                                 "step is still stored. 1 = a fresh action every step."),
        rest_share: float = typer.Option(0.0, "--rest-share", help="random agent: probability in [0, 1] that a "
                                         "fresh action is zero, held like the others, so the damped mass comes "
                                         "to rest (gives the data slow states at the goals; e.g. 0.25)."),
        start: Start = typer.Option(Start.default, "--start", help="Reset distribution: default (the domain's own; "
                                    "maze: the top-left room) or uniform (maze only: anywhere in the free area, a "
                                    "stand-in for exploration)."),
        rnd_warmup: int = typer.Option(4000, "--rnd-warmup", min=0, help="rnd agent: steps of uniform random "
                                       "actions per worker before its actor acts and learning starts."),
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Collect reward-free episodes into a registry dataset (ExORL layout) and print its id and summary."""
        from fbconstrain.data.collect import CollectSpec, collect as run_collect
        from fbconstrain.data.rnd import RNDConfig

        spec = CollectSpec(domain=domain, agent=agent.value, episodes=episodes, seed=seed, workers=workers,
                           speed_limit=speed_limit, hold=parse_hold(hold), rest_share=rest_share,
                           start=start.value,
                           rnd=RNDConfig(warmup_steps=rnd_warmup))
        reg = registry_from(registry, writes=("dataset",))
        with progress_bar(f"collect {spec.domain} ({spec.agent}), episodes") as progress:
            result = run_collect(reg, spec, progress=progress)
        meta = result.meta
        if as_json:
            emit_json({"id": result.id, "domain": meta["domain"], "agent": meta["agent"], "seed": meta["seed"],
                       "episodes": meta["episodes"], "transitions": meta["transitions"], "workers": meta["workers"],
                       "speed_limit": meta["speed_limit"], "wall_seconds": meta["wall_seconds"],
                       "summary": result.summary})
            return
        out_console.print(f"dataset [bold]{result.id}[/]  ({meta['domain']}, agent {meta['agent']}, seed "
                          f"{meta['seed']}, {meta['workers']} workers, {meta['wall_seconds']:.1f} s)", highlight=False)
        render_summary(result.summary)
