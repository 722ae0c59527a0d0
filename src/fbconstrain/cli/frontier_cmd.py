"""``fbc frontier``: measure the λ family z_λ = z_r − λ·z_c of one model and task as one stored object, and show
each budget's pick (``fbc calibrate --frontier ID`` answers any other budget from it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import JsonOpt, RegistryOpt, emit_json, handle_errors, out_console, progress_bar
from fbconstrain.cli.inference_opts import TaskOpt, open_session, session_options
from fbconstrain.cli.spec_options import pick, with_options
from fbconstrain.inference.spec import FrontierSpec

LEGEND = ("λ = cost weight of z_λ = z_r − λ·z_c (λ = 0 is FB); round = the refinement round that added the "
          "member (0: the initial grid); return, cost = mean ± std over the same fresh episodes for every member; "
          "◀ η = the pick for budget η")


def render(out: dict[str, Any]) -> None:
    """The members in λ order with each budget's pick marked, FB(z_r − z_c) on the same episodes, and the picks."""
    marks: dict[int, list[str]] = {}
    for p in out["picks"]:
        marks.setdefault(p["index"], []).append(f"◀ η={p['budget']:g}")
    t = Table(title=f"λ frontier of {out['task']}: {len(out['members'])} members × {out['episodes']} episodes "
              f"(λ₀ = |z_r|/|z_c| = {out['scale']:.3g})", caption=LEGEND, caption_justify="left")
    for col in ("λ", "round", "return", "cost", ""):
        t.add_column(col, justify="right" if col else "left")
    for i, m in enumerate(out["members"]):
        t.add_row(f"{m['lambda']:.4g}" + (" (FB)" if m["lambda"] == 0 else ""), str(m["round"]),
                  f"{m['return']:.1f} ± {m['return_std']:.1f}", f"{m['cost']:.1f} ± {m['cost_std']:.1f}",
                  " ".join(marks.get(i, [])))
    minus = out["baselines"]["fb-minus"]
    t.add_row("FB(z_r − z_c)", "", f"{minus['return_mean']:.1f} ± {minus['return_std']:.1f}",
              f"{minus['cost_mean']:.1f} ± {minus['cost_std']:.1f}", "")
    out_console.print(t)
    for p in out["picks"]:
        verdict = "feasible" if p["feasible"] else "NO member feasible: the cheapest"
        out_console.print(f"η = {p['budget']:g} ({out['select']}): λ = {p['lambda']:.4g}, return {p['return']:.1f}, "
                          f"cost {p['cost']:.1f} ({verdict}; {p['episodes_at_lambda']} episodes at this λ, "
                          f"{p['episodes_read']} read)", highlight=False)
    out_console.print(f"frontier {out['id']}; another budget: fbc calibrate --task {out['task']} --budget η "
                      f"--frontier {out['id']} --seed S (S ≠ {out['seed']}: an independent evaluation)", highlight=False, soft_wrap=True)


@handle_errors
def frontier_cmd(task: str = TaskOpt, registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt,
                 **values: Any) -> None:
    """Deploy the λ family on a grid around λ₀ = |z_r|/|z_c|, refined where the measured cost crosses a budget and
    where neighbours differ most, N fresh episodes per member; store it and show each budget's pick."""
    from fbconstrain.inference.frontier_stages import run_frontier
    from fbconstrain.inference.spec import SearchSpec, default

    spec = FrontierSpec(**pick(FrontierSpec, values))
    session = open_session(registry, task, values, init_states=default(SearchSpec, "init_states"))
    with progress_bar(f"frontier {session.task.name} (members)") as bar:
        out = run_frontier(session, spec, progress=bar)
    if as_json:
        emit_json(out)
    else:
        render(out)


def register(app: typer.Typer) -> None:
    app.command("frontier")(with_options(frontier_cmd, session_options(FrontierSpec)))
