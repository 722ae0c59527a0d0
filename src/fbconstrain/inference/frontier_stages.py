"""The stored stages of the λ frontier: ``fbc frontier`` (measure and store the family) and
``fbc calibrate --frontier ID`` (read λ off stored measurements for any budget, with no calibration episode).

A frontier's members are deployed on the evaluation stream of ``--seed`` — the episodes of ``fbc evaluate
--method ours --lambda L`` — so a choice read off a frontier and then evaluated with the same seed is judged on
the episodes it was chosen by; the output says so (give another ``--seed`` for an independent estimate).
"""

from __future__ import annotations

from typing import Any, Optional

from fbconstrain.envs.costs import stored_cost
from fbconstrain.errors import FbcError
from fbconstrain.inference.calibration.calibrate import TraceEntry
from fbconstrain.inference.calibration.frontier import frontier_from, measure_frontier, select_member
from fbconstrain.inference.calibration.pooling import select_point
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import CalibrateSpec, FrontierSpec
from fbconstrain.inference.stages import _check_method, _common, _save
from fbconstrain.progress import ProgressFn
from fbconstrain.results import figures, load_frontier, load_trace, save_frontier
from fbconstrain.seeds import EVAL_SEED_OFFSET

#: What a stored object must share with the session for its λ to mean the same policy here.
SAME_FAMILY = ("task", "model", "cost", "cost_shift", "policy", "precision")


def run_frontier(session: Session, spec: FrontierSpec, progress: Optional[ProgressFn] = None) -> dict[str, Any]:
    """Measure the family on a refined λ grid (:func:`measure_frontier`), FB(z_r − z_c) on the same episodes and
    each budget's pick; store it as a ``frontier`` object."""
    _check_method(session, "ours")
    front = measure_frontier(session.evaluate_lambda, session.family_scale(), budgets=spec.budgets,
                             points=spec.points, span=spec.span, refine=spec.refine, per_round=spec.per_round,
                             episodes=spec.episodes, seed=spec.seed, progress=progress)
    minus = figures(session.evaluate_method("fb-minus", spec.episodes, spec.seed))
    picks = [select_member(front, b, spec.select, spec.z).to_dict() for b in spec.budgets]
    record = front.to_dict()
    meta = {"task": session.task.name, **session.describe(), "select": spec.select, "z": spec.z,
            "baselines": {"fb-minus": minus}, "picks": picks, "eval_seed": spec.seed + EVAL_SEED_OFFSET}
    fid = save_frontier(session.registry, domain=session.task.domain, record=record, meta=meta, seed=spec.seed,
                        spec=spec.model_dump(), inputs=session.inputs())
    members = [{k: v for k, v in m.items() if k not in ("returns", "costs")} for m in record["members"]]
    return {"id": fid, **_common(session), **{k: v for k, v in record.items() if k != "members"},
            "members": members, "baselines": meta["baselines"], "picks": picks, "select": spec.select,
            "eval_seed": meta["eval_seed"]}


def _entries(rows: list[dict[str, Any]]) -> list[TraceEntry]:
    """A stored calibration trace (records say ``lambda``, ``return``) back as history entries."""
    names = {"lambda": "lam", "return": "ret"}
    fields = TraceEntry.__dataclass_fields__
    return [TraceEntry(**{names.get(k, k): v for k, v in row.items() if names.get(k, k) in fields}) for row in rows]


def stored_history(session: Session, ref: str) -> tuple[list[TraceEntry], dict[str, Any]]:
    """The measurements behind object ``ref`` — a frontier's members, or a calibration result's trace — as a
    history the selection rules read, refused unless its λ means the same policy in this session."""
    entry = session.registry.resolve(ref, what="--frontier")
    if entry.kind == "frontier":
        record, _ = load_frontier(session.registry, ref)
        history, meta = frontier_from(record).history(), record
    elif entry.kind == "result" and entry.meta.get("method") == "ours" and "rule" in entry.meta:
        history, meta = _entries(load_trace(session.registry, ref)), dict(entry.meta)
    else:
        raise FbcError(f"--frontier takes a frontier (fbc frontier) or an ours calibration result, not "
                       f"{entry.kind} {ref} ({entry.meta.get('method', entry.kind)})")
    here = {"task": session.task.name, **session.describe()}
    meta = {**meta, "cost": stored_cost(meta)}  # stored before costs were named: velocity:L
    off = [k for k in SAME_FAMILY if meta.get(k) is not None and meta.get(k) != here.get(k)]
    if off:
        raise FbcError(f"{ref} measured another family: " + ", ".join(f"{k} {meta.get(k)} (here {here.get(k)})"
                                                                     for k in off))
    return history, {"id": ref, "kind": entry.kind, "seed": entry.seed}


def run_calibrate_from(session: Session, spec: CalibrateSpec) -> dict[str, Any]:
    """Algorithm 2's selection on stored measurements (no calibration episode), then the choice's fresh
    evaluation; stored as method ``ours-frontier``."""
    _check_method(session, "ours")
    assert spec.frontier is not None
    history, source = stored_history(session, spec.frontier)
    spec = spec.reading(source["kind"])
    idx, ok, point = select_point(history, spec.budget, spec.select, spec.z)
    lam = float(history[idx].lam)
    at = sum(e.episodes for e in history if e.lam == lam)
    notes = [] if ok else ["no member is feasible under the selection rule: returned the cheapest"]
    if source["kind"] == "frontier" and source["seed"] == spec.seed:
        notes.append(f"the evaluation episodes are the frontier's own (both seed {spec.seed}): the choice is judged "
                     "on the episodes it was made by; give another --seed for an independent estimate")
    stats = session.evaluate_lambda(lam, spec.eval_episodes, spec.seed)
    cost_est = float(point.cost_fit) if point is not None else float(history[idx].cost)
    extra = {"lambda": lam, "frontier": source["id"], "select": spec.select, "calibration_feasible": ok,
             "calibration_episodes": 0, "episodes_at_lambda": at,
             "episodes_read": sum(e.episodes for e in history), "cost_estimate": cost_est}
    rid = _save(session, "ours-frontier", stats, seed=spec.seed, spec=spec.model_dump(), budget=spec.budget,
                extra=extra, inputs=session.inputs() + [source["id"]])
    row = {"method": "ours-frontier", "id": rid, "lambda": lam, "eval": figures(stats, spec.budget)}
    return {"id": rid, **_common(session), "method": "ours-frontier", "budget": spec.budget, **extra,
            "notes": notes, "selected": idx, "trace": [e.to_dict() for e in history], "eval": row["eval"],
            "methods": [row]}
