"""``fbc evaluate``: zero-shot rollouts of FB, FB(z_r − z_c) or a calibrated policy, stored as a result."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from fbconstrain.cli.common import DeviceOpt, JsonOpt, RegistryOpt, SeedOpt, emit_json, handle_errors, out_console, progress_bar
from fbconstrain.cli.common import id_callback
from fbconstrain.cli.inference_opts import (
    CostShiftOpt, EmbeddingOpt, MixModeOpt, ModelOpt, PolicyOpt, PrecisionOpt, SamplesOpt, SpeedLimitOpt, TaskOpt,
    eval_table,
)
from fbconstrain.inference.spec import EmbedSpec, EvaluateSpec, default
from fbconstrain.registry import Registry


def register(app: typer.Typer) -> None:
    @app.command("evaluate")
    @handle_errors
    def evaluate_cmd(
        task: str = TaskOpt,
        method: str = typer.Option(default(EvaluateSpec, "method"), "--method", help="fb (z_r alone), fb-minus (z_r − z_c, paper §6.1), ours "
                                   "(λ of a stored calibration), or crl-fb: a CRL_FB model (fbc pretrain --method "
                                   "crl-fb) at a stored calibration's η′ (--calibration ID) or zero-shot at --budget "
                                   "(η′ = the budget's discounted value; stored as crl-fb-zero-shot)."),
        episodes: int = typer.Option(default(EvaluateSpec, "episodes"), "--episodes", help="Evaluation episodes (1000 steps each), run batched."),
        calibration: Optional[str] = typer.Option(None, "--calibration", callback=id_callback, help="ours: calibration result id (default: "
                                                  "the newest of this model and task, at --budget if given)."),
        budget: Optional[float] = typer.Option(None, "--budget", help="Budget η > 0 to report cost/η against (ours: "
                                               "also picks the calibration made for it)."),
        mix: bool = typer.Option(False, "--mix", help="ours: deploy the two-policy mixture of the calibration history "
                                 "whose expected cost is η, drawn per episode."),
        mix_mode: str = MixModeOpt,
        lam: Optional[float] = typer.Option(None, "--lambda", help="ours: deploy z_λ = z_r − λ·z_c at this λ ≥ 0 "
                                            "without a calibration (probe the policy family; stored as method "
                                            "ours-lambda)."),
        cost_shift: str = CostShiftOpt,
        model: Optional[str] = ModelOpt,
        embedding: Optional[str] = EmbeddingOpt,
        samples: int = SamplesOpt,
        speed_limit: Optional[float] = SpeedLimitOpt,
        seed: int = SeedOpt,
        device: str = DeviceOpt,
        policy: str = PolicyOpt,
        precision: str = PrecisionOpt,
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Run a policy of the model in the real environment; print mean ± std return and cost, store the result."""
        from fbconstrain.inference.session import Session
        from fbconstrain.inference.stages import run_evaluate

        spec = EvaluateSpec(method=method, episodes=episodes, seed=seed, calibration=calibration, budget=budget,
                            mix=mix, mix_mode=mix_mode, **{"lambda": lam})  # validated before anything is embedded
        EmbedSpec(samples=samples, speed_limit=speed_limit, seed=seed)
        reg = Registry(registry).check_writable("embedding", "result")
        with progress_bar("embedding") as bar:
            session = Session(reg, task, model=model, embedding=embedding, samples=samples, speed_limit=speed_limit,
                              seed=seed, device=device, progress=bar, policy=policy,
                              precision=precision, cost_shift=cost_shift,
                              method="crl-fb" if method == "crl-fb" else "fb")
        with progress_bar(f"evaluate {method} on {session.task.name}") as bar:
            out = run_evaluate(session, spec, progress=bar)
        if as_json:
            emit_json(out)
            return
        row = {"method": out["method"], "lambda": out.get("lambda"), "kappa": out.get("kappa"),
               "eval": {k: out[k] for k in ("return_mean", "return_std", "cost_mean", "cost_std")}}
        eval_table(f"{out['task']}: {episodes} episodes, model {out['model']}", [row], out.get("budget"))
        crl = f"κ = {out['kappa']:.4g} (η′ = {out['eta_prime']:.4g}); " if "kappa" in out else ""
        out_console.print(f"{crl}speed limit {out['speed_limit']:g} m/s; result {out['id']}", highlight=False)
