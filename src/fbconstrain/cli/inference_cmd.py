"""``fbc embed | bisect | calibrate | hoeffding``: constrained inference without retraining (paper §5)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from fbconstrain.cli.common import (
    DeviceOpt, JsonOpt, RegistryOpt, SeedOpt, emit_json, err_console, handle_errors, out_console, progress_bar,
)
from fbconstrain.cli.inference_opts import (
    CostShiftOpt, EmbeddingOpt, EvalEpisodesOpt, InitStatesOpt, LambdaMaxOpt, MarginOpt, MixModeOpt, ModelOpt,
    PointsPerRoundOpt, PolicyOpt, PrecisionOpt, ProbeOpt, SamplesOpt, SearchOpt, SpeedLimitOpt, StepOpt, TaskOpt,
    TolOpt, WarmStartOpt, eval_table, search_fields, trace_table,
)
from fbconstrain.inference.spec import DEFAULT_COST_SHIFT, DEFAULT_PRECISION, CalibrateSpec, HoeffdingSpec, default
from fbconstrain.registry import Registry


def _session(registry, task, model, embedding, samples, speed_limit, init_states, seed, device, recompute=False,
             policy="actor", precision=DEFAULT_PRECISION, cost_shift=DEFAULT_COST_SHIFT, method="fb"):
    from fbconstrain.inference.session import Session
    from fbconstrain.inference.spec import EmbedSpec

    EmbedSpec(samples=samples, speed_limit=speed_limit, seed=seed)  # refused before the model is loaded
    with progress_bar("embedding (B over labelled samples)") as bar:
        return Session(Registry(registry).check_writable("embedding", "result"), task, model=model, embedding=embedding, samples=samples,
                       speed_limit=speed_limit, init_states=init_states, seed=seed, device=device,
                       recompute=recompute, progress=bar, policy=policy, precision=precision,
                       cost_shift=cost_shift, method=method)


def register(app: typer.Typer) -> None:
    @app.command("embed")
    @handle_errors
    def embed_cmd(
        task: str = TaskOpt,
        model: Optional[str] = ModelOpt,
        samples: int = SamplesOpt,
        speed_limit: Optional[float] = SpeedLimitOpt,
        init_states: int = InitStatesOpt,
        seed: int = SeedOpt,
        device: str = DeviceOpt,
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Compute and store the task's embeddings z_r = E_ρ[r B] and z_c = E_ρ[c B] from relabelled samples
        (paper equation 6)."""
        from fbconstrain.inference.spec import SearchSpec
        from fbconstrain.inference.stages import run_embed

        SearchSpec(init_states=init_states)
        session = _session(registry, task, model, None, samples, speed_limit, init_states, seed, device,
                           recompute=True)
        out = run_embed(session)
        if as_json:
            emit_json(out)
            return
        t = Table(show_header=False, title=f"embedding {out['id']}", caption_justify="left",
                  caption="norm_r, norm_c = ‖z_r‖, ‖z_c‖ (raw embedding units); samples = labelled states averaged; "
                  "init_states = states s ∼ ρ0 of the latent estimates; speed_limit in m/s")
        for k in ("model", "task", "samples", "speed_limit", "norm_r", "norm_c", "init_states", "source"):
            t.add_row(k, f"{out[k]:.4g}" if isinstance(out[k], float) else str(out[k]))
        out_console.print(t)

    @app.command("bisect")
    @handle_errors
    def bisect_cmd(
        task: str = TaskOpt,
        threshold: float = typer.Option(..., "--threshold", help="Surrogate threshold η′ on the latent cost estimate "
                                        "Ĉ_latent (model units; may be negative, see paper Table 1)."),
        model: Optional[str] = ModelOpt,
        embedding: Optional[str] = EmbeddingOpt,
        lambda_max: float = LambdaMaxOpt,
        tol: float = TolOpt,
        margin: float = MarginOpt,
        init_states: int = InitStatesOpt,
        probe_points: int = ProbeOpt,
        search: str = SearchOpt,
        points_per_round: int = PointsPerRoundOpt,
        warm_start: bool = WarmStartOpt,
        precision: str = PrecisionOpt,
        samples: int = SamplesOpt,
        speed_limit: Optional[float] = SpeedLimitOpt,
        seed: int = SeedOpt,
        device: str = DeviceOpt,
        policy: str = PolicyOpt,
        cost_shift: str = CostShiftOpt,
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Algorithm 1: bisection on λ so that Ĉ_latent(λ) = E_ρ0[F(s, π(s), ẑ_λ)ᵀ z_c] meets η′."""
        from fbconstrain.inference.spec import BisectSpec
        from fbconstrain.inference.stages import run_bisect

        spec = BisectSpec(threshold=threshold,
                          **search_fields(lambda_max, tol, margin, init_states, probe_points, search, points_per_round,
                                         warm_start))
        session = _session(registry, task, model, embedding, samples, speed_limit, init_states, seed, device,
                           policy=policy, precision=precision, cost_shift=cost_shift)
        out = run_bisect(session, spec, seed)
        if as_json:
            emit_json(out)
            return
        t = Table(title=f"Algorithm 1 on {out['task']} (η′ = {threshold:g})", caption_justify="left",
                  caption="λ = cost weight of z_λ = z_r − λ·z_c; Ĉ_latent, R̂_latent = latent cost and reward estimates "
                  "F·z_c, F·z_r at λ (discounted, model units: negative values are normal); round = bisection step")
        for col in ("round", "λ", "Ĉ_latent", "R̂_latent"):
            t.add_column(col, justify="right")
        for it in out["iterates"]:
            t.add_row(str(it["round"]), f"{it['lambda']:.6g}", f"{it['latent_cost']:.5g}", f"{it['latent_reward']:.5g}")
        out_console.print(t)
        status = {"bracketed": "bracketed", "zero": "Ĉ_latent(0) ≤ η′ already: λ = 0 (no penalty needed)",
                  "unreachable": f"UNREACHABLE in the model: Ĉ_latent(Λ={lambda_max:g}) = {out['cost_at_max']:.4g} "
                                 "> η′; returning Λ"}[out["status"]]
        out_console.print(f"λ = {out['lambda']:.6g}  Ĉ_latent = {out['latent_cost']:.5g}  ({status})  "
                          f"result {out['id']}", highlight=False)
        if not out["monotone"]:
            err_console.print(f"[yellow]warning:[/] Ĉ_latent(λ) is not monotone here ({out['crossings']} crossings "
                              f"of η′, {len(out['violations'])} order violations); the first crossing was used",
                              highlight=False)

    @app.command("calibrate")
    @handle_errors
    def calibrate_cmd(
        task: str = TaskOpt,
        budget: float = typer.Option(..., "--budget", help="Cost budget η > 0: mean steps over the speed limit per "
                                     "1000-step episode (paper: 50, 100, 150)."),
        method: str = typer.Option(default(CalibrateSpec, "method"), "--method",
                                   help="ours: z_λ = z_r − λ z_c of an FB model; crl-fb: the surrogate budget η′ "
                                   "of a CRL_FB model (fbc pretrain --method crl-fb), same rule and selection, "
                                   "its tightness κ ∈ [0, 1] in λ's place."),
        episodes: int = typer.Option(default(CalibrateSpec, "episodes"), "--episodes",
                                     help="Online calibration episodes in total, T·n (paper: 30)."),
        episodes_per_iter: int = typer.Option(default(CalibrateSpec, "episodes_per_iter"), "--episodes-per-iter",
                                              help="Episodes n per calibration iteration "
                                              "(paper: 1)."),
        rule: str = typer.Option(default(CalibrateSpec, "rule"), "--rule",
                                 help="η′ update rule: bracket (default: bracket then secant "
                                 "steps, using every past observation), bracket-lambda (the same, interpolating in "
                                 "λ), paper (step η, halved on reversal). See docs/inference.md."),
        select: str = typer.Option(default(CalibrateSpec, "select"), "--select",
                                   help="History selection: safe (default: the λ whose cost's upper bound "
                                   "fit + z·σ̂/√n is ≤ η) or closest (Algorithm 2 line 23 literally)."),
        safe_z: float = typer.Option(default(CalibrateSpec, "z"), "--safe-z",
                                     help="Normal quantile z of the safe selection's upper bound (1.645: one-sided "
                                     "95 %; 0: the fit itself)."),
        step: Optional[float] = StepOpt,
        mix: bool = typer.Option(False, "--mix", help="Also evaluate the two-policy mixture whose expected cost is η "
                                 "(beyond the paper; Altman 1999)."),
        mix_mode: str = MixModeOpt,
        compare: bool = typer.Option(False, "--compare", help="Also evaluate FB and FB(z_r − z_c) on the same "
                                     "evaluation episodes."),
        eval_episodes: int = EvalEpisodesOpt,
        model: Optional[str] = ModelOpt,
        embedding: Optional[str] = EmbeddingOpt,
        lambda_max: float = LambdaMaxOpt,
        tol: float = TolOpt,
        margin: float = MarginOpt,
        init_states: int = InitStatesOpt,
        probe_points: int = ProbeOpt,
        search: str = SearchOpt,
        points_per_round: int = PointsPerRoundOpt,
        warm_start: bool = WarmStartOpt,
        precision: str = PrecisionOpt,
        samples: int = SamplesOpt,
        speed_limit: Optional[float] = SpeedLimitOpt,
        seed: int = SeedOpt,
        device: str = DeviceOpt,
        policy: str = PolicyOpt,
        cost_shift: str = CostShiftOpt,
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Algorithm 2: calibrate the surrogate threshold η′ with a few real episodes, then evaluate the policy."""
        from fbconstrain.inference.spec import CalibrateSpec
        from fbconstrain.inference.stages import run_calibrate

        spec = CalibrateSpec(method=method, budget=budget, episodes=episodes, episodes_per_iter=episodes_per_iter, rule=rule,
                             select=select, z=safe_z, step=step, eval_episodes=eval_episodes, mix=mix,
                             mix_mode=mix_mode, seed=seed,
                             **search_fields(lambda_max, tol, margin, init_states, probe_points, search, points_per_round,
                                         warm_start))
        session = _session(registry, task, model, embedding, samples, speed_limit, init_states, seed, device,
                           policy=policy, precision=precision, cost_shift=cost_shift,
                           method="crl-fb" if method == "crl-fb" else "fb")
        with progress_bar(f"calibrate {session.task.name} (η = {budget:g})") as bar:
            out = run_calibrate(session, spec, compare=compare, progress=bar)
        if as_json:
            emit_json(out)
            return
        crl = method == "crl-fb"
        trace_table(f"Algorithm 2 on {out['task']}, budget η = {budget:g} (rule {rule}, select {select}"
                    f"{', CRL_FB' if crl else ''})", out["trace"], out["selected"], knob="κ" if crl else "λ")
        eval_table(f"{eval_episodes} fresh evaluation episodes, budget η = {budget:g}", out["methods"], budget)
        note = "" if out["calibration_feasible"] else "  [no feasible calibration entry: cheapest returned]"
        chosen = (f"κ = {out['kappa']:.5g} (conditioned on η′ = {out['eta_prime']:.5g})" if crl
                  else f"λ = {out['lambda']:.5g}, η′ = {out['threshold']:.5g}")
        out_console.print(f"{chosen}; result {out['id']}{note}", highlight=False)

    @app.command("hoeffding")
    @handle_errors
    def hoeffding_cmd(
        task: str = TaskOpt,
        budget: float = typer.Option(..., "--budget", help="Cost budget η > 0 (steps over the speed limit per "
                                     "episode)."),
        delta: float = typer.Option(default(HoeffdingSpec, "delta"), "--delta",
                                    help="Confidence δ in (0, 1): the returned policy's expected cost "
                                    "is ≤ η with probability ≥ 1 − δ (paper Table 5: 0.05)."),
        cost_max: Optional[float] = typer.Option(None, "--cost-max", help="Bound C_max on an episode's cost "
                                                 "(default: the episode length, 1000, for the indicator cost)."),
        max_episodes: int = typer.Option(default(HoeffdingSpec, "max_episodes"), "--max-episodes",
                                         help="Episode allowance; the run stops when it is "
                                         "spent, uncertified. With C_max = 1000 and δ = 0.05, certifying a margin "
                                         "of m needs ≥ 1.84e6/m² episodes."),
        episodes_init: int = typer.Option(default(HoeffdingSpec, "episodes_init"), "--episodes-init",
                                          help="Episodes of a policy's first deployment; n "
                                          "doubles at each revisit (--growth double) or grows by this (add)."),
        growth: str = typer.Option(default(HoeffdingSpec, "growth"), "--growth",
                                   help="How n grows when a policy is redeployed: double or add."),
        spend_delta: bool = typer.Option(default(HoeffdingSpec, "spend_delta"), "--spend-delta/--no-spend-delta",
                                         help="Spend δ over the repeated looks (δ_k = 6δ/(π²k²), Σ δ_k = δ), which "
                                         "keeps the 1 − δ guarantee valid under optional stopping (the paper tests "
                                         "at δ every time)."),
        futility: bool = typer.Option(default(HoeffdingSpec, "futility"), "--futility/--no-futility",
                                      help="Treat an undecided policy that cannot be certified within the "
                                      "remaining allowance as infeasible and move on (--no-futility: the paper "
                                      "literally, redeploy it until the allowance runs out)."),
        step: Optional[float] = typer.Option(None, "--step", show_default=False,
                                             help="Decrease s of η′ after a confident violation (Alg. 3 line 17), "
                                             "in latent units (default: a quarter of the latent span "
                                             "Ĉ(0) − Ĉ(Λ))."),
        eval_episodes: int = EvalEpisodesOpt,
        model: Optional[str] = ModelOpt,
        embedding: Optional[str] = EmbeddingOpt,
        lambda_max: float = LambdaMaxOpt,
        tol: float = TolOpt,
        init_states: int = InitStatesOpt,
        probe_points: int = ProbeOpt,
        search: str = SearchOpt,
        points_per_round: int = PointsPerRoundOpt,
        warm_start: bool = WarmStartOpt,
        precision: str = PrecisionOpt,
        samples: int = SamplesOpt,
        speed_limit: Optional[float] = SpeedLimitOpt,
        seed: int = SeedOpt,
        device: str = DeviceOpt,
        policy: str = PolicyOpt,
        cost_shift: str = CostShiftOpt,
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Algorithm 3: calibrate until the Hoeffding bound certifies C̄ ≤ η − C_max·sqrt(log(2/δ)/(2n))."""
        from fbconstrain.inference.spec import HoeffdingSpec
        from fbconstrain.inference.stages import run_hoeffding

        spec = HoeffdingSpec(budget=budget, delta=delta, cost_max=cost_max, max_episodes=max_episodes,
                             episodes_init=episodes_init, growth=growth, spend_delta=spend_delta,
                             futility=futility, step=step, eval_episodes=eval_episodes, seed=seed,
                             **search_fields(lambda_max, tol, 0.0, init_states, probe_points, search, points_per_round,
                                         warm_start))
        session = _session(registry, task, model, embedding, samples, speed_limit, init_states, seed, device,
                           policy=policy, precision=precision, cost_shift=cost_shift)
        with progress_bar(f"hoeffding {session.task.name} (η = {budget:g}, δ = {delta:g})") as bar:
            out = run_hoeffding(session, spec, progress=bar)
        if as_json:
            emit_json(out)
            return
        t = Table(title=f"Algorithm 3 on {out['task']}, η = {budget:g}, δ = {delta:g}, C_max = {out['cost_max']:g}",
                  caption_justify="left",
                  caption="η′ = surrogate threshold on the latent cost (model units, may be negative); λ = cost weight "
                  "of z_λ = z_r − λ·z_c; n = episodes of this λ so far; C̄ = their mean cost; ε = C_max·"
                  "sqrt(log(2/δ)/(2n)); decision — certified: C̄ ≤ η − ε (cost ≤ η with probability ≥ 1 − δ), "
                  "decrease: C̄ > η + ε (η′ lowered), undecided: more episodes, futile: cannot be certified "
                  "within the allowance (treated as a decrease)")
        for col in ("it", "η′", "λ", "n", "C̄", "ε", "decision"):
            t.add_column(col, justify="right")
        for s in out["trace"]:
            t.add_row(str(s["iteration"]), f"{s['threshold']:.4g}", f"{s['lambda']:.4g}", str(s["episodes"]),
                      f"{s['cost']:.1f}", f"{s['epsilon']:.1f}", s["decision"])
        out_console.print(t)
        eval_table(f"{eval_episodes} fresh evaluation episodes", [{"method": "hoeffding", "lambda": out["lambda"],
                                                                    "eval": out["eval"]}], budget)
        verdict = ("certified: C̄ ≤ η − ε" if out["certified"] else
                   f"NOT certified: the allowance of {max_episodes} episodes ran out")
        out_console.print(f"{verdict}; λ = {out['lambda']:.5g}, {out['episodes_used']} episodes used; "
                          f"result {out['id']}", highlight=False)
