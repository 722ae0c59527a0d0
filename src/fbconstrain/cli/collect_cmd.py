"""``fbc collect``: collect a reward-free dataset (random or RND agent) into the registry and summarise it."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, emit_json, handle_errors, out_console, progress_bar, registry_from, terminate_as_interrupt,
)
from fbconstrain.cli.spec_options import pick, spec_params, with_options
from fbconstrain.data.spec import CollectSpec
from fbconstrain.data.rnd import RNDConfig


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


@handle_errors
def collect(*, registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt, **values: Any) -> None:
    """Collect reward-free episodes into a registry dataset (ExORL layout) and print its id and summary."""
    from fbconstrain.data.collect import collect as run_collect

    spec = CollectSpec(**pick(CollectSpec, values), rnd=RNDConfig(**pick(RNDConfig, values)))
    reg = registry_from(registry, writes=("dataset",))
    with terminate_as_interrupt(), progress_bar(f"collect {spec.domain} ({spec.agent}), episodes") as progress:
        result = run_collect(reg, spec, progress=progress)
    meta = result.meta
    show_dataset(result, as_json, ("domain", "agent", "seed", "episodes", "transitions", "workers", "speed_limit",
                                   "wall_seconds"),
                 f"{meta['domain']}, agent {meta['agent']}, seed {meta['seed']}, {meta['workers']} workers, "
                 f"{meta['wall_seconds']:.1f} s")


def show_dataset(result: Any, as_json: bool, keys: tuple[str, ...], detail: str) -> None:
    """A new dataset: its id and the meta ``keys`` plus its summary as one JSON object, or its id, ``detail`` and
    the summary tables."""
    if as_json:
        emit_json({"id": result.id, **{k: result.meta[k] for k in keys}, "summary": result.summary})
        return
    out_console.print(f"dataset [bold]{result.id}[/]  ({detail})", highlight=False)
    render_summary(result.summary)


def register(app: typer.Typer) -> None:
    options = spec_params(CollectSpec, skip=("episode_length", "summary_rows", "rnd"))
    app.command("collect")(with_options(collect, options + spec_params(RNDConfig, only=("warmup_steps",))))
