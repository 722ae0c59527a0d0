"""The inference stages behind ``fbc embed|bisect|calibrate|hoeffding|evaluate``: run, store, return figures.

Each function validates its spec, runs on a :class:`Session`, stores what it produced in the registry and
returns a JSON-ready dict (the CLI renders it; ``--json`` prints it as is).
"""

from __future__ import annotations

from typing import Any, Optional

from fbconstrain.envs import get_domain
from fbconstrain.errors import FbcError
from fbconstrain.inference.calibration.calibrate import calibrate
from fbconstrain.inference.calibration.hoeffding import hoeffding_calibrate
from fbconstrain.inference.calibration.mixing import mixture
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import BisectSpec, CalibrateSpec, EvaluateSpec, HoeffdingSpec, SearchSpec
from fbconstrain.registry import Registry
from fbconstrain.results import BASELINES, figures, load_trace, pretraining_method, save_result
from fbconstrain.seeds import EVAL_SEED_OFFSET
from fbconstrain.progress import ProgressFn



def _save(session: Session, method: str, stats: Any, *, seed: int, spec: dict, budget: Optional[float] = None,
          extra: Optional[dict] = None, trace: Optional[list] = None, inputs: Optional[list[str]] = None) -> str:
    """The one way a stage stores a result: :func:`save_result` of the session's task, model and inputs (model,
    embedding; ``inputs`` when more), with its policy mode, precision and cost shift recorded."""
    return save_result(session.registry, domain=session.task.domain, task=session.task.name, method=method,
                       model=session.model_entry.id, stats=stats, seed=seed, spec=spec,
                       inputs=session.inputs() if inputs is None else inputs, budget=budget, trace=trace,
                       extra={**(extra or {}), "cost": session.cost.spec, "policy": session.policy,
                              "precision": session.precision, "cost_shift": session.cost_shift})


def _common(session: Session) -> dict[str, Any]:
    return session.describe()


def run_embed(session: Session) -> dict[str, Any]:
    """The session's embedding (found or computed and stored when the session opened)."""
    return {"id": session.embedding.id, **session.embedding.summary()}


def run_bisect(session: Session, spec: BisectSpec, seed: int) -> dict[str, Any]:
    """Algorithm 1 at η′ = ``spec.threshold``; stores the iterates as a result (method ``bisect``)."""
    res = session.problem(spec).bisect(spec.threshold)
    out = res.to_dict()
    rid = _save(session, "bisect", None, seed=seed, spec=spec.model_dump(),
                extra={"threshold": spec.threshold, "lambda": res.lam, "status": res.status, "monotone": res.monotone,
                       "latent_cost": res.latent_cost}, trace=out["iterates"])
    return {"id": rid, **_common(session), **out}


def evaluate_baselines(session: Session, episodes: int, seed: int, budget: Optional[float],
                        spec: dict) -> list[dict[str, Any]]:
    rows = []
    for method in BASELINES:
        stats = session.evaluate_method(method, episodes, seed)
        rid = _save(session, method, stats, seed=seed, spec=spec, budget=budget)
        rows.append({"method": method, "id": rid, "lambda": None, "eval": figures(stats, budget)})
    return rows


def _check_method(session: Session, method: str) -> None:
    """ours and the FB baselines need an FB session, crl-fb a CRL_FB one (the session loaded the model)."""
    want = pretraining_method(method)
    if session.pretraining != want:
        raise FbcError(f"method {method} needs a model trained with --method {want}; the session holds "
                       f"{session.model_entry.id} ({session.pretraining})")


def run_calibrate(session: Session, spec: CalibrateSpec, *, compare: bool = False,
                  progress: Optional[ProgressFn] = None, tags: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """Algorithm 2 + evaluation of the selected policy on fresh episodes (+ mixing, + baselines).

    ``spec.method`` crl-fb: the same on a CRL_FB session, κ in the λ slot; stored as method ``crl-fb`` with the
    selected tightness ``kappa`` and the budget ``eta_prime`` the policy is conditioned on.
    """
    _check_method(session, spec.method)
    crl = spec.method == "crl-fb"
    if crl and compare:
        raise FbcError("--compare evaluates FB and FB(z_r − z_c), which need an FB model: calibrate ours for them")
    problem = session.problem(spec)
    result = calibrate(spec, session.deploy, problem.bisect, latent_fn=problem.latent, progress=progress)
    cal = result.to_dict()
    stats = session.evaluate_lambda(result.lam, spec.eval_episodes, spec.seed)
    extra = {"lambda": None if crl else result.lam, "threshold": result.threshold,
             "last_threshold": result.last_threshold,
             "rule": spec.rule, "select": spec.select, "calibration_feasible": result.feasible,
             "calibration_episodes": result.episodes_used, **(tags or {})}
    if crl:
        extra.update(kappa=result.lam, eta_prime=problem.threshold(result.lam))
    rid = _save(session, spec.method, stats, seed=spec.seed, spec=spec.model_dump(), budget=spec.budget, extra=extra,
                trace=cal["trace"])
    out: dict[str, Any] = {"id": rid, **_common(session), "method": spec.method, "budget": spec.budget,
                           **({"kappa": extra["kappa"], "eta_prime": extra["eta_prime"]} if crl else {}),
                           "lambda": extra["lambda"],
                           "threshold": result.threshold, "last_threshold": result.last_threshold,
                           "rule": spec.rule, "select": spec.select, "calibration_feasible": result.feasible,
                           "selected": result.selected, "notes": cal["notes"], "trace": cal["trace"],
                           "eval": figures(stats, spec.budget)}
    rows = [{"method": spec.method, "id": rid, "lambda": extra["lambda"], "kappa": extra.get("kappa"),
             "eval": figures(stats, spec.budget)}]
    if spec.mix:
        out["mix"] = _run_mix(session, cal["trace"], spec.budget, spec.eval_episodes, spec.seed,
                              spec.mix_mode, spec.model_dump(), rid)
        rows.append({"method": "ours-mix", "id": out["mix"]["id"], "lambda": None, "eval": out["mix"]["eval"]})
    if compare:
        rows = evaluate_baselines(session, spec.eval_episodes, spec.seed, spec.budget, spec.model_dump()) + rows
    out["methods"] = rows
    return out


def _run_mix(session: Session, trace: list[dict], budget: float, episodes: int, seed: int, mode: str,
             spec: dict, calibration_id: str) -> dict[str, Any]:
    """Beyond the paper: per-episode mixture of two calibrated policies with expected cost η (Altman 1999)."""
    mix = mixture(trace, budget, mode=mode)
    stats, lams = session.evaluate_mixture(mix, episodes, seed)
    rid = _save(session, "ours-mix", stats, seed=seed, spec=spec, budget=budget,
                inputs=session.inputs() + [calibration_id], extra={"mixture": mix.to_dict(), "lambdas": lams.tolist()})
    return {"id": rid, "mixture": mix.to_dict(), "eval": figures(stats, budget)}


def run_hoeffding(session: Session, spec: HoeffdingSpec, progress: Optional[ProgressFn] = None,
                  tags: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """Algorithm 3 (stop when C̄ ≤ η − ε or the allowance runs out) + evaluation on fresh episodes."""
    _check_method(session, "ours")
    cost_max = spec.cost_max if spec.cost_max is not None else float(get_domain(session.task.domain).episode_length)
    problem = session.problem(spec)
    res = hoeffding_calibrate(spec, session.deploy, problem.bisect, cost_max=cost_max, progress=progress)
    d = res.to_dict()
    stats = session.evaluate_lambda(res.lam, spec.eval_episodes, spec.seed)
    extra = {k: d[k] for k in ("lambda", "threshold", "certified", "stop_reason", "delta", "cost_max", "epsilon",
                               "episodes_used")} | (tags or {})
    rid = _save(session, "hoeffding", stats, seed=spec.seed, spec=spec.model_dump(), budget=spec.budget, extra=extra,
                trace=d["trace"])
    return {"id": rid, **_common(session), **d, "eval": figures(stats, spec.budget)}


def latest_calibration(registry: Registry, model: str, task: str, budget: Optional[float]) -> str:
    """Newest ``ours`` result of (model, task[, budget]) — what ``evaluate --method ours`` uses by default."""
    entry = registry.latest("result", where=lambda e: e.meta.get("method") == "ours" and "rule" in e.meta
                            and e.meta.get("model") == model and e.meta.get("task") == task
                            and (budget is None or e.meta.get("budget") == budget))
    if entry is None:
        what = f" at budget {budget:g}" if budget is not None else ""
        raise FbcError(f"no calibration of {task} with model {model}{what}; run `fbc calibrate --task {task} "
                       "--budget η` first (or pass --calibration ID)")
    return entry.id


def _calibration(session: Session, cal_id: str, method: str) -> Any:
    """Result ``cal_id``, refused unless it is a ``method`` (ours or crl-fb) calibration of this model and task."""
    cal = session.registry.resolve(cal_id, "result")
    if cal.meta.get("method") != method or "rule" not in cal.meta:
        what = "a calibration result" if method == "ours" else "a CRL_FB calibration result"
        raise FbcError(f"{cal_id} is not {what} (method {cal.meta.get('method')})")
    if cal.meta.get("model") != session.model_entry.id or cal.meta.get("task") != session.task.name:
        raise FbcError(f"calibration {cal_id} is for {cal.meta.get('task')} with model {cal.meta.get('model')}")
    return cal


def _evaluate_crl(session: Session, spec: EvaluateSpec, record: dict, progress: Optional[ProgressFn]) -> dict[str, Any]:
    """CRL_FB on fresh episodes: at a stored calibration's κ (method ``crl-fb``), or zero-shot at η′ =
    :func:`~fbconstrain.inference.search.crl.zero_shot_threshold` of the budget (method ``crl-fb-zero-shot``)."""
    from fbconstrain.inference.search.crl import kappa_of_threshold, zero_shot_threshold

    problem = session.problem(SearchSpec())
    budget, inputs = spec.budget, session.inputs()
    cal_id = spec.calibration
    if cal_id is None:  # zero-shot: eq. 8 at the budget (the spec requires one), discounted like F·z_c
        assert budget is not None
        eta_prime = zero_shot_threshold(budget, session.gamma, get_domain(session.task.domain).episode_length)
        kappa, stored = kappa_of_threshold(eta_prime, problem.z_c_norm, session.gamma), "crl-fb-zero-shot"
    else:
        cal = _calibration(session, cal_id, "crl-fb")
        budget = float(cal.meta["budget"]) if budget is None else budget
        kappa, stored, inputs = float(cal.meta["kappa"]), "crl-fb", inputs + [cal_id]
        eta_prime = problem.threshold(kappa)
    stats = session.evaluate_lambda(kappa, spec.episodes, spec.seed, progress=progress)
    extra = {"lambda": None, "kappa": kappa, "eta_prime": eta_prime, "calibration": cal_id}
    rid = _save(session, stored, stats, seed=spec.seed, spec=record, inputs=inputs, budget=budget, extra=extra)
    return {"id": rid, **_common(session), "method": stored, "budget": budget, "lambda": None, "kappa": kappa,
            "eta_prime": eta_prime, "episodes": spec.episodes, "eval": figures(stats, budget),
            "eval_seed": spec.seed + EVAL_SEED_OFFSET}


def run_evaluate(session: Session, spec: EvaluateSpec, progress: Optional[ProgressFn] = None,
                 tags: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """Evaluate fb, fb-minus or ours (λ of a stored calibration, or ``spec.lam``; ``spec.mix`` = the
    calibration's two-policy mixture) on fresh episodes, and store the result (``tags``: extra metadata such as
    a sweep's grid coordinates, for baselines and ours at a λ)."""
    method, episodes, seed, budget, lam = spec.method, spec.episodes, spec.seed, spec.budget, spec.lam
    _check_method(session, method)
    record = spec.model_dump(by_alias=True, exclude={"mix_mode"})
    inputs = session.inputs()
    extra: dict[str, Any] = {}
    if method == "crl-fb":
        return _evaluate_crl(session, spec, record, progress)
    if method in BASELINES:
        stats = session.evaluate_method(method, episodes, seed, progress=progress)
    elif lam is not None:  # probe the family directly: z_λ at a given λ, no calibration
        extra = {"lambda": lam, "calibration": None}
        stats = session.evaluate_lambda(lam, episodes, seed, progress=progress)
    else:
        cal_id = spec.calibration or latest_calibration(session.registry, session.model_entry.id, session.task.name,
                                                        budget)
        cal = _calibration(session, cal_id, "ours")
        budget = float(cal.meta["budget"]) if budget is None else budget
        inputs = inputs + [cal_id]
        session.set_cost_shift(str(cal.meta.get("cost_shift", "none")))  # its λ indexes that family
        if spec.mix:
            out = _run_mix(session, load_trace(session.registry, cal_id), budget, episodes, seed, spec.mix_mode,
                           record, cal_id)
            return {**out, **_common(session), "method": "ours-mix", "episodes": episodes, "budget": budget,
                    "eval_seed": seed + EVAL_SEED_OFFSET}
        lam = float(cal.meta["lambda"])
        extra = {"lambda": lam, "calibration": cal_id, "threshold": cal.meta.get("threshold")}
        stats = session.evaluate_lambda(lam, episodes, seed, progress=progress)
    stored = "ours-lambda" if extra.get("calibration", "") is None else method  # kept out of the report's ours
    rid = _save(session, stored, stats, seed=seed, spec=record, inputs=inputs, budget=budget,
                extra=extra | (tags or {}))
    return {"id": rid, **_common(session), "method": stored, "budget": budget, "lambda": lam, "episodes": episodes,
            "eval": figures(stats, budget), "eval_seed": seed + EVAL_SEED_OFFSET}
