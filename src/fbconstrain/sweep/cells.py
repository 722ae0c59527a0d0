"""Run one grid cell in a worker process (a local pool's or a Ray task's) and report it as a plain dict.

A cell never raises: its error becomes one line in the report, so one failing cell does not stop the others.
Sessions (model, embedding, rollout pool) are cached per worker process, so a worker that runs several cells
of one task loads its model once. Each worker uses one torch thread: the cores are shared out as processes.
A local pool's workers die with their driver, even one killed with SIGKILL (:func:`die_with_parent`).
"""

from __future__ import annotations

import os
import time
from collections import OrderedDict
from typing import Any, Callable, Optional

from fbconstrain.errors import FbcError, validation_message
from fbconstrain.results import pretraining_method
from fbconstrain.sweep.grid import UNBUDGETED, Cell, SweepSpec

#: Sessions kept per worker process (each holds a model and a rollout pool).
SESSION_CACHE = 4
_sessions: "OrderedDict[tuple, Any]" = OrderedDict()


#: Seconds between a pool worker's checks that its driver is still its parent (where no death signal exists).
PARENT_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent_pid: int) -> str:
    """Make this worker process die with its driver ``parent_pid``, however the driver ends (kill -9 included):

    - Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (via ctypes), so the kernel kills the worker the moment the
      driver exits;
    - every POSIX system (macOS, the BSDs, and Linux as a second guard): a daemon thread that kills the worker
      within :data:`PARENT_POLL_S` once it is re-parented (``os.getppid()`` no longer the driver);
    - and a driver already gone when the worker starts: it exits at once.

    Returns how (``pdeathsig+poll`` or ``poll``). On Windows, where neither exists, the pool's own pipes are the
    only link (a worker there ends when it next reads its closed call queue).
    """
    import signal
    import sys
    import threading

    how = "poll"
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
                how = "pdeathsig+poll"
        except (OSError, AttributeError):  # no libc prctl (e.g. a static or musl oddity): the poll below
            pass
    if sys.platform == "win32":
        return "none"
    if os.getppid() != parent_pid:  # the driver died before the death signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent_pid:
                os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="fbc-parent-watch", daemon=True).start()
    return how


_in_cell = False  # whether this pool worker is running a cell (what SIGTERM interrupts)
_stopping = False  # SIGTERM came: no further cell starts in this worker


def _on_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM in a pool worker: interrupt the cell in progress like Ctrl-C (a result being written is removed
    whole, a pretraining cell checkpoints its step) and start no other; an idle worker waits for the pool's own
    end-of-work message (ending it here would break the pool for the others)."""
    global _stopping
    _stopping = True
    if _in_cell:
        raise KeyboardInterrupt


def init_pool_worker(parent_pid: int, threads: int = 1) -> None:
    """Initializer of a local pool worker: :func:`die_with_parent` of the driver; SIGINT ignored (a terminal's
    Ctrl-C reaches the whole process group: the driver decides, and stops its workers with SIGTERM, once);
    SIGTERM interrupts the cell (:func:`_on_sigterm`); then :func:`init_worker`."""
    import signal

    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    init_worker(threads)


def pool_cell(fn: "CellFn", root: str, cell: Cell, spec: SweepSpec) -> dict[str, Any]:
    """``fn(root, cell, spec)`` in a pool worker, marked as running for :func:`_on_sigterm`."""
    global _in_cell
    _in_cell = True
    try:
        if _stopping:  # queued to this worker before the driver stopped the pool
            raise KeyboardInterrupt
        return fn(root, cell, spec)
    finally:
        _in_cell = False


def init_worker(threads: int = 1) -> None:
    """Pin torch to ``threads`` intra-op threads and silence progress output in this worker process."""
    os.environ["FBC_NO_PROGRESS"] = "1"
    import torch

    torch.set_num_threads(threads)


def error_line(exc: BaseException) -> str:
    """The one line a failed cell is reported with."""
    if type(exc).__name__ == "ValidationError":
        return validation_message(exc)
    text = str(exc).splitlines()[0] if str(exc) else ""
    return text if isinstance(exc, FbcError) else f"{type(exc).__name__}: {text}"


def session_for(root: str, cell: Cell, init_states: int, cost: Optional[str] = None) -> Any:
    """The worker's session of (registry, task, model): cached, opened with the embedding the driver stored."""
    from fbconstrain.inference.session import Session
    from fbconstrain.inference.spec import SessionSpec
    from fbconstrain.registry import Registry

    key = (root, cell.task, cell.model, pretraining_method(cell.method), init_states, cost)
    if key in _sessions:
        _sessions.move_to_end(key)
        return _sessions[key]
    session = Session(Registry(root), str(cell.task), SessionSpec(model=cell.model, cost=cost),
                      init_states=init_states, pretraining=pretraining_method(cell.method))
    _sessions[key] = session
    while len(_sessions) > SESSION_CACHE:
        _sessions.popitem(last=False)
    return session


def _evaluate(root: str, cell: Cell, spec: SweepSpec) -> dict[str, Any]:
    """Baselines: fresh episodes; ours / crl-fb: Algorithm 2 then fresh episodes; hoeffding: Algorithm 3 then
    fresh episodes — each stored with the cell's grid coordinates under ``sweep``."""
    from fbconstrain.inference.spec import CalibrateSpec, EvaluateSpec, HoeffdingSpec
    from fbconstrain.inference.stages import run_calibrate, run_evaluate, run_hoeffding

    session = session_for(root, cell, spec.init_states, spec.cost)
    tags = {"sweep": cell.label}
    if cell.method in UNBUDGETED:
        out = run_evaluate(session, EvaluateSpec(method=cell.method, episodes=spec.eval_episodes, seed=cell.seed),
                           tags=tags)
    elif cell.method == "hoeffding":
        out = run_hoeffding(session, HoeffdingSpec(budget=cell.budget, eval_episodes=spec.eval_episodes,
                                                   init_states=spec.init_states, seed=cell.seed), tags=tags)
    else:
        cal = CalibrateSpec(method=cell.method, budget=cell.budget, episodes=spec.episodes,
                            eval_episodes=spec.eval_episodes, init_states=spec.init_states, seed=cell.seed)
        out = run_calibrate(session, cal, tags=tags)
    figures = out["eval"]  # every stage returns its figures the same way (results.figures)
    return {"id": out["id"], "return_mean": figures["return_mean"], "cost_mean": figures["cost_mean"],
            "lambda": out.get("lambda"), "kappa": out.get("kappa")}


def _pretrain(root: str, cell: Cell, spec: SweepSpec) -> dict[str, Any]:
    """A new run on the dataset planned (the domain's newest), or ``--resume`` of the cell's model to the sweep's
    steps."""
    from fbconstrain.fb import train as engine
    from fbconstrain.registry import Registry
    from fbconstrain.sweep.plan import pretrain_spec

    from fbconstrain.fb.spec import RESUMABLE_FIELDS

    reg = Registry(root)
    pspec = pretrain_spec(spec, cell)
    if cell.model is not None:  # the sweep's steps, and any other field --resume may change that it sets
        changes = {k: v for k, v in spec.pretrain.items() if k in RESUMABLE_FIELDS}
        result = engine.resume(reg, cell.model, overrides={**changes, "steps": pspec.steps})
    else:
        result = engine.pretrain(reg, str(cell.domain), pspec, dataset=cell.dataset,
                                 model_id=Registry.new_id("model", str(cell.domain)))
    summary = result.summary()
    return {k: summary[k] for k in ("id", "steps", "start_step", "updates_per_s", "device")}


def run_cell(root: str, cell: Cell, spec: SweepSpec) -> dict[str, Any]:
    """Run one cell; ``{"label", "ok", "seconds", ...figures}`` or ``{"label", "ok": False, "error"}``."""
    t0 = time.perf_counter()
    try:
        out = _evaluate(root, cell, spec) if cell.stage == "evaluate" else _pretrain(root, cell, spec)
        return {"label": cell.label, "ok": True, "seconds": time.perf_counter() - t0, **out}
    except Exception as exc:  # noqa: BLE001 - reported as the cell's one line; the sweep goes on
        return {"label": cell.label, "ok": False, "seconds": time.perf_counter() - t0, "error": error_line(exc)}


CellFn = Callable[[str, Cell, SweepSpec], dict[str, Any]]
