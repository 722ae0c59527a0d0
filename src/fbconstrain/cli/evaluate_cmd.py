"""``fbc evaluate``: zero-shot rollouts of FB, FB(z_r − z_c) or a calibrated policy, stored as a result.

Its options are :class:`EvaluateSpec`'s and the session's fields (one declaration each, in the spec).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer

from fbconstrain.cli.common import JsonOpt, RegistryOpt, emit_json, handle_errors, out_console, progress_bar
from fbconstrain.cli.inference_opts import TaskOpt, eval_table, open_session, session_options
from fbconstrain.cli.spec_options import pick, with_options
from fbconstrain.inference.spec import EvaluateSpec, SearchSpec, default
from fbconstrain.results import pretraining_method


def register(app: typer.Typer) -> None:
    @handle_errors
    def evaluate_cmd(task: str = TaskOpt, registry: Optional[Path] = RegistryOpt, as_json: bool = JsonOpt,
                     **values: Any) -> None:
        """Run a policy of the model in the real environment; print mean ± std return and cost, store the result."""
        from fbconstrain.inference.stages import run_evaluate

        spec = EvaluateSpec(**pick(EvaluateSpec, values))  # validated before anything is embedded
        session = open_session(registry, task, values, init_states=default(SearchSpec, "init_states"),
                               pretraining=pretraining_method(spec.method))
        method, episodes = spec.method, spec.episodes
        with progress_bar(f"evaluate {method} on {session.task.name}") as bar:
            out = run_evaluate(session, spec, progress=bar)
        if as_json:
            emit_json(out)
            return
        row = {"method": out["method"], "lambda": out.get("lambda"), "kappa": out.get("kappa"), "eval": out["eval"]}
        eval_table(f"{out['task']}: {episodes} episodes, model {out['model']}", [row], out.get("budget"))
        crl = f"κ = {out['kappa']:.4g} (η′ = {out['eta_prime']:.4g}); " if "kappa" in out else ""
        out_console.print(f"{crl}cost {out['cost']}; result {out['id']}", highlight=False)

    app.command("evaluate")(with_options(evaluate_cmd, session_options(EvaluateSpec)))
