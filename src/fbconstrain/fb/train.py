"""The FB pretraining loop: data on the device once, on-device batches, metrics, checkpoints, exact resume.

The hot loop never reads a tensor back to the host: each step's metric vector is copied into a device
buffer, and the buffer is read once per ``log_every`` steps (and at checkpoints). That read is where a
non-finite loss is detected, with the exact step; training then stops with :class:`TrainingError` and
the last good checkpoint stays as it is (a checkpoint is only written after its interval was checked and
all weights are finite).

Checkpoints (kind ``model``) are written at step 0, every ``save_every`` steps, at the end, and when SIGINT
(Ctrl-C) or SIGTERM arrives during the loop (after the update in progress, at the step reached; then
:class:`Interrupted` is raised), each one replacing the previous atomically. With the same seed and device, a
run interrupted and resumed from any checkpoint ends with exactly the same weights, optimiser state and metric
rows (but for the timing columns) as an uninterrupted one: all randomness of the loop comes from one generator
whose state is in the checkpoint, and the metric values of an interval not yet logged are stored with it.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fbconstrain.device import resolve_device, resolve_precision
from fbconstrain.errors import DataError, DomainMismatchError, RegistryError, SpecError, TrainingError
from fbconstrain.fb.agent import METRIC_NAMES, DeviceData, FBAgent, lr_scale
from fbconstrain.fb.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from fbconstrain.fb.status import is_finished
from fbconstrain.fb.networks import FBModel, fourier_frequencies, obs_stats
from fbconstrain.fb.spec import RESUMABLE_FIELDS, PretrainSpec, make_spec
from fbconstrain.registry import Entry, Registry
from fbconstrain.progress import ProgressFn
from fbconstrain.seeds import resume_generator_seed

def metric_columns(metric_names: tuple[str, ...]) -> list[str]:
    """The CSV/JSONL/checkpoint metric columns of a run whose agent logs ``metric_names``."""
    return ["step", *metric_names, "seconds", "updates_per_s"]


#: Metric columns of an FB run (a CRL_FB run appends its own metrics: ``metric_columns(agent.metric_names)``).
COLUMNS = metric_columns(METRIC_NAMES)
PROGRESS_INTERVAL_S = 0.5
#: Signals that stop a checkpointed run at the step reached, after a checkpoint there (a second one: at once).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Training stopped by ``signum`` (SIGINT or SIGTERM) after checkpoint ``model_id`` was written at ``step``."""

    def __init__(self, signum: int, step: int, total: int, model_id: str | None):
        super().__init__(f"interrupted by {signal.Signals(signum).name} at step {step} of {total}")
        self.signum, self.step, self.total, self.model_id = signum, step, total, model_id

    @property
    def exit_code(self) -> int:
        """The shell's code for death by that signal: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + int(self.signum)


@contextlib.contextmanager
def _deferred_stop(enabled: bool):
    """While training, SIGINT/SIGTERM only note the signal (the loop checkpoints and stops at the next step
    boundary); the same signal again raises :class:`KeyboardInterrupt` at once. Off the main thread (where Python
    cannot set handlers) and with ``enabled`` false, signals keep their handlers."""
    state: dict[str, int | None] = {"signum": None}
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield state
        return

    def note(signum: int, frame: Any) -> None:
        if state["signum"] == signum:  # pressed again: stop at once (the previous checkpoint stays whole)
            raise KeyboardInterrupt
        state["signum"] = state["signum"] or signum  # SIGINT then SIGTERM (or back): already stopping

    # a signal the process ignores stays ignored (``nohup``, a sweep's pool worker, which the driver stops
    # with SIGTERM)
    old = {s: signal.signal(s, note) for s in STOP_SIGNALS if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield state
    finally:
        for s, handler in old.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


@dataclass
class TrainResult:
    """What a training call did and produced."""

    id: str | None
    dataset: str | None
    domain: str
    steps: int
    start_step: int
    seconds: float
    final_metrics: dict[str, float]
    metrics: list[dict[str, float]]
    device: str
    spec: PretrainSpec
    model: FBModel = field(repr=False)
    agent: FBAgent = field(repr=False)

    @property
    def updates_per_s(self) -> float:
        return (self.steps - self.start_step) / self.seconds if self.seconds > 0 else float("nan")

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (the CLI's ``--json`` object)."""
        return {
            "id": self.id,
            "dataset": self.dataset,
            "domain": self.domain,
            "preset": self.spec.preset,
            "method": self.spec.method,
            "steps": self.steps,
            "start_step": self.start_step,
            "seconds": round(self.seconds, 3),
            "updates_per_s": round(self.updates_per_s, 3),
            "device": self.device,
            "final_metrics": self.final_metrics,
        }


def _check_finite_data(data: Any) -> None:
    for name in ("obs", "action", "next_obs", "discount"):
        arr = np.asarray(getattr(data, name))
        if arr.size and not np.isfinite(arr).all():
            bad = int(np.flatnonzero(~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1))[0])
            raise DataError(f"dataset has non-finite values in {name} (first at transition {bad}); cannot train on it")


def metrics_paths(registry: Registry, model_id: str) -> tuple[Path, Path]:
    """The CSV and JSONL metric files written next to checkpoint ``model_id``."""
    folder = registry.folder("model")
    return folder / f"{model_id}.metrics.csv", folder / f"{model_id}.metrics.jsonl"


def _write_side_files(registry: Registry, model_id: str, rows: list[list[float]], columns: list[str]) -> None:
    """Rewrite the CSV/JSONL metric files atomically (temporary file + rename)."""
    csv_path, jsonl_path = metrics_paths(registry, model_id)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = csv_path.with_name(f".{csv_path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([int(r[0]), *(f"{v:.7g}" for v in r[1:])])
    os.replace(tmp, csv_path)
    tmp = jsonl_path.with_name(f".{jsonl_path.name}.tmp")
    with open(tmp, "w") as fh:
        for r in rows:
            rec = {c: (int(v) if c == "step" else (v if math.isfinite(v) else None)) for c, v in zip(columns, r)}
            fh.write(json.dumps(rec) + "\n")
    os.replace(tmp, jsonl_path)


def _row_dict(row: list[float], columns: list[str]) -> dict[str, float]:
    return {c: (int(v) if c == "step" else float(v)) for c, v in zip(columns, row)}


def train(
    data: Any,
    spec: PretrainSpec,
    *,
    domain: str,
    registry: Registry | None = None,
    dataset_id: str | None = None,
    model_id: str | None = None,
    checkpoint: Checkpoint | None = None,
    progress: ProgressFn | None = None,
) -> TrainResult:
    """Train an FB model on ``data`` (a ``Transitions``: obs, action, next_obs, discount arrays) for ``spec.steps``.

    With a ``registry`` the run is checkpointed as model ``model_id`` (a new id if ``None``); with a
    ``checkpoint`` it continues from that checkpoint's step. ``progress(done, total, info)`` is called about
    twice a second and at every metric row. Raises :class:`TrainingError` on a non-finite loss.
    """
    device = resolve_device(spec.device)
    spec = stored_spec(spec)
    _check_finite_data(data)
    obs_dim = int(np.asarray(data.obs).shape[1])
    act_dim = int(np.asarray(data.action).shape[1])
    if len(data) < 1:
        raise DataError("dataset has no transitions")
    dims = (obs_dim, act_dim)
    if checkpoint is not None and (checkpoint.arch.get("obs_dim"), checkpoint.arch.get("act_dim")) != dims:
        raise DataError(
            f"dataset dimensions (obs {obs_dim}, act {act_dim}) do not match checkpoint "
            f"{checkpoint.entry.id} (obs {checkpoint.arch.get('obs_dim')}, act {checkpoint.arch.get('act_dim')})"
        )
    if checkpoint is not None:
        arch = dict(checkpoint.arch)  # a resumed run keeps its observation statistics too
    else:
        shift, scale = obs_stats(np.asarray(data.obs)) if spec.obs_norm else (None, None)
        fourier = (fourier_frequencies(obs_dim, spec.fourier_features, spec.fourier_scale, spec.seed)
                   if spec.fourier_features else None)
        arch = spec.arch(obs_dim, act_dim, obs_shift=shift, obs_scale=scale, obs_fourier=fourier)

    with torch.random.fork_rng(devices=[]):  # deterministic init without touching the caller's RNG
        torch.manual_seed(int(spec.seed))
        model = FBModel.from_arch(arch)
    agent = FBAgent(model, spec, device)
    names = agent.metric_names
    columns = metric_columns(names)

    start = 0
    rows: list[list[float]] = []
    seconds_before = 0.0
    pending = np.zeros((0, len(names)), dtype=np.float32)  # metric values of the steps after the last row
    if checkpoint is not None:
        same_device = checkpoint.generator_device == device.type
        agent.load_state(checkpoint.state, restore_generator=same_device)
        if not same_device:  # a CPU generator state cannot seed a CUDA generator: reseed deterministically
            agent.generator.manual_seed(resume_generator_seed(spec.seed, checkpoint.step))
        checkpoint.restore_global_rng()
        start = checkpoint.step
        rows = [list(r) for r in checkpoint.metrics_rows]
        seconds_before = float(checkpoint.entry.meta.get("seconds", 0.0))
        if checkpoint.pending_metrics is not None and checkpoint.pending_metrics.shape[1:] == (len(names),):
            pending = checkpoint.pending_metrics

    if registry is not None and model_id is None:
        model_id = registry.new_id("model", domain)
    total = spec.steps
    dev_data = DeviceData.from_transitions(data, device)
    last_saved = start
    writer = {"host": socket.gethostname(), "pid": os.getpid(), "started": _process_start(os.getpid())}

    def save(step: int, train_seconds: float, finished: bool, unlogged: Any = None) -> None:
        if registry is None or model_id is None:
            return
        if not agent.weights_finite():
            raise TrainingError(
                f"non-finite weights at step {step}; training stopped, last good checkpoint {model_id} "
                f"is at step {last_saved}"
            )
        final = _row_dict(rows[-1], columns) if rows else {}
        meta = {
            "step": step,
            "steps": total,
            "arch": arch,
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "d": arch["d"],
            "device": device.type,
            "dataset": dataset_id,
            "seconds": round(train_seconds, 3),
            "finished": finished,
            "final_metrics": final,
            "transitions": len(data),
            "writer": writer,
        }
        save_checkpoint(
            registry, model_id, agent_state=agent.state(), generator_device=device.type, domain=domain,
            spec=spec.record(), seed=int(spec.seed), dataset_id=dataset_id, metrics_columns=columns,
            metrics_rows=rows, meta=meta,
            sample=(data, spec.sample_rows, int(spec.seed)) if hasattr(data, "next_physics") else None,
            pending_metrics=None if unlogged is None else np.asarray(unlogged, dtype=np.float32),
        )

    if registry is not None and checkpoint is None:
        save(0, 0.0, False)

    n_metrics = len(names)
    step = start
    interval_start = start - len(pending)  # first step (exclusive) of the metric interval held in ``buf``
    buf = torch.zeros((max(1, min(spec.log_every + len(pending), total - interval_start)), n_metrics), device=device)
    if len(pending):
        buf[: len(pending)].copy_(torch.from_numpy(pending).to(buf.dtype))
    t0 = time.perf_counter()
    t_interval = t0
    next_report = t0 + PROGRESS_INTERVAL_S
    info: dict[str, Any] = {}

    def check_interval(upto: int) -> torch.Tensor:
        vals = buf[: upto - interval_start].to("cpu")  # the only device → host read of an interval
        finite = torch.isfinite(vals).all(dim=1)
        if not bool(finite.all()):
            first = int((~finite).nonzero()[0, 0]) + interval_start + 1
            bad = ", ".join(f"{k}={v:.3g}" for k, v in zip(names, vals[first - interval_start - 1].tolist()))
            where = (
                f"last good checkpoint {model_id} is at step {last_saved}" if registry is not None
                else "no checkpoint was written"
            )
            raise TrainingError(f"non-finite loss at step {first} ({bad}); training stopped, {where}")
        return vals

    with _deferred_stop(registry is not None and model_id is not None) as stop:
        while step < total:
            if spec.lr_decay > 0:
                agent.set_lr_scale(lr_scale(step, total, spec.lr_decay))
            metrics = agent.step(dev_data)
            buf[step - interval_start].copy_(metrics)
            step += 1
            stopping = stop["signum"] is not None
            log_now = step % spec.log_every == 0 or step == total
            save_now = step % spec.save_every == 0 or step == total or stopping
            if log_now or save_now:
                vals = check_interval(step)
                if log_now:
                    now = time.perf_counter()
                    timed = step - max(interval_start, start)  # steps of this interval run by this process
                    ups = timed / max(now - t_interval, 1e-9)
                    row = [float(step), *vals.mean(0).tolist(), seconds_before + now - t0, ups]
                    rows.append(row)
                    interval_start, t_interval = step, now
                    if registry is not None and model_id is not None:
                        _write_side_files(registry, model_id, rows, columns)
                    named = dict(zip(names, row[1:]))  # the metrics of this row by name
                    info = {"fb": named["fb_loss"], "ortho": named["ortho_loss"], "actor": named["actor_loss"],
                            "q": named["q_mean"], "upd/s": ups}
                    if "lambda_mean" in named:
                        info["λ"] = named["lambda_mean"]
                    if progress is not None:
                        progress(step, total, dict(info))
                        next_report = time.perf_counter() + PROGRESS_INTERVAL_S
                if save_now:
                    save(step, seconds_before + time.perf_counter() - t0, step == total,
                         None if log_now else vals.numpy())
                    last_saved = step
            if stopping or stop["signum"] is not None:
                if last_saved != step:  # the signal came during this step's metrics row or progress call
                    vals = check_interval(step)
                    save(step, seconds_before + time.perf_counter() - t0, step == total,
                         vals.numpy() if step != interval_start else None)
                    last_saved = step
                if step < total:
                    raise Interrupted(int(stop["signum"]), step, total, model_id)
            if progress is not None and time.perf_counter() >= next_report:
                progress(step, total, dict(info))
                next_report = time.perf_counter() + PROGRESS_INTERVAL_S

    seconds = time.perf_counter() - t0
    model.eval()
    return TrainResult(
        id=model_id, dataset=dataset_id, domain=domain, steps=step, start_step=start, seconds=seconds,
        final_metrics=_row_dict(rows[-1], columns) if rows else {}, metrics=[_row_dict(r, columns) for r in rows],
        device=device.type, spec=spec, model=model, agent=agent,
    )


def stored_spec(spec: PretrainSpec) -> PretrainSpec:
    """The spec as a run stores it: ``auto`` precision resolved on this machine (so that a resumed run and the
    checkpoint say what was used, and a stored run is recognised by :func:`same_run`)."""
    return spec.model_copy(update={"precision": resolve_precision(spec.precision, resolve_device(spec.device))})


# ------------------------------------------------------------------------------------ which stored run is this
def same_run(entry: Entry, record: dict[str, Any], dataset: str) -> bool:
    """Whether stored model ``entry`` is a run of spec ``record`` (a :meth:`PretrainSpec.record` of a
    :func:`stored_spec`) on ``dataset``: every field equal but those ``--resume`` may change (RESUMABLE_FIELDS).
    The one matching rule of ``fbc pretrain`` (continue an interrupted run) and ``fbc sweep --stage pretrain``."""
    if not entry.inputs or entry.inputs[0] != dataset:
        return False
    try:
        stored = make_spec(entry.spec).record()  # an older file's spec, with today's defaults filled in
    except SpecError:
        return False
    keys = (set(record) | set(stored)) - set(RESUMABLE_FIELDS)
    return all(stored.get(k) == record.get(k) for k in keys)


def _process_start(pid: int) -> int | None:
    """Start time of process ``pid`` (clock ticks since boot, Linux's /proc) or ``None``; -1 for a zombie."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return -1 if fields[0] in ("Z", "X") else int(fields[19])


def training_elsewhere(entry: Entry) -> bool:
    """Whether another live process on this host is writing checkpoint ``entry`` (its ``meta.writer``: host, pid
    and, on Linux, the process's start time, so a reused pid is not mistaken for it): such a run is not taken
    over. A dead writer (Ctrl-C, kill -9, reboot), a zombie, or another host's: False."""
    writer = entry.meta.get("writer")
    if is_finished(entry) or not isinstance(writer, dict) or writer.get("host") != socket.gethostname():
        return False
    pid = int(writer.get("pid") or 0)
    if pid <= 0 or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, another user's
        pass
    started = _process_start(pid)
    if started == -1:
        return False
    return writer.get("started") is None or started is None or started == writer["started"]


def matching_runs(registry: Registry, domain: str, spec: PretrainSpec, dataset: str) -> list[Entry]:
    """The stored models of ``spec`` on ``dataset`` (:func:`same_run`), oldest first."""
    record = stored_spec(spec).record()
    return [e for e in registry.list("model", _domain(domain).name) if same_run(e, record, dataset)]


def resumable(entry: Entry, steps: int) -> bool:
    """A full checkpoint (not a slim copy) short of ``steps``, not being trained by another live process."""
    return (not entry.meta.get("slim") and int(entry.meta.get("step", 0)) < steps
            and not training_elsewhere(entry))


def unfinished_run(registry: Registry, domain: str, spec: PretrainSpec, dataset: str) -> Entry | None:
    """The newest interrupted run of ``spec`` on ``dataset`` that ``fbc pretrain`` continues instead of starting
    another model: unfinished (:func:`is_finished`) and :func:`resumable` to ``spec.steps``."""
    runs = [e for e in matching_runs(registry, domain, spec, dataset)
            if not is_finished(e) and resumable(e, spec.steps)]
    return runs[-1] if runs else None


def resume_overrides(spec: PretrainSpec) -> dict[str, Any]:
    """What a resumed run takes from ``spec``: the fields ``--resume`` may change (the rest are equal)."""
    return {k: getattr(spec, k) for k in RESUMABLE_FIELDS}


# ------------------------------------------------------------------------------------ registry-level entry points
class NoDatasetError(DataError):
    """The registry has no dataset of the domain to train on (``domain``: the domain's short name)."""

    def __init__(self, message: str, domain: str):
        super().__init__(message)
        self.domain = domain


def _domain(name: str) -> Any:
    from fbconstrain.envs import get_domain

    return get_domain(name)


def find_dataset(registry: Registry, domain: str, dataset: str | None = None) -> Any:
    """The dataset entry to train on: ``dataset`` if given (must be of ``domain``), else the domain's newest."""
    from fbconstrain.data.dataset import latest_dataset

    dom = _domain(domain)
    if dataset is not None:
        entry = registry.resolve(dataset, "dataset")
        if entry.domain != dom.name:
            raise DomainMismatchError(f"dataset {entry.id} is of domain {entry.domain}, not {dom.name}")
        return entry
    entry = latest_dataset(registry, dom.name)
    if entry is None:
        raise NoDatasetError(f"no {dom.short} dataset in registry {registry.root}", dom.short)
    return entry


def pretrain(
    registry: Registry,
    domain: str,
    spec: PretrainSpec,
    *,
    dataset: str | None = None,
    model_id: str | None = None,
    progress: ProgressFn | None = None,
) -> TrainResult:
    """``fbc pretrain``: train on the domain's newest dataset (or ``dataset``) and checkpoint into the registry."""
    from fbconstrain.data.dataset import load_dataset

    dom = _domain(domain)
    entry = find_dataset(registry, domain, dataset)
    resolve_device(spec.device)  # fail before loading data
    ds = load_dataset(registry, entry.id)
    return train(
        ds.transitions(), spec, domain=dom.name, registry=registry, dataset_id=entry.id, model_id=model_id,
        progress=progress,
    )


def resume_spec(checkpoint: Checkpoint, overrides: dict[str, Any] | None = None) -> PretrainSpec:
    """The stored spec with the allowed resume overrides (steps, log_every, save_every, device) applied."""
    changes = {k: v for k, v in (overrides or {}).items() if v is not None}
    stored = dict(checkpoint.entry.spec)
    refused = [k for k, v in changes.items() if k not in RESUMABLE_FIELDS and stored.get(k) != v]
    if refused:
        raise SpecError(
            f"cannot change {', '.join(refused)} when resuming {checkpoint.entry.id}; "
            f"only {', '.join(RESUMABLE_FIELDS)} may change (start a new run instead)"
        )
    spec = make_spec({**stored, **changes})
    if checkpoint.step >= spec.steps:
        raise SpecError(
            f"model {checkpoint.entry.id} has already trained {checkpoint.step} of {spec.steps} steps; "
            f"set steps above {checkpoint.step} to train longer"
        )
    return spec


def resume(
    registry: Registry,
    ref: str,
    *,
    domain: str | None = None,
    overrides: dict[str, Any] | None = None,
    progress: ProgressFn | None = None,
) -> TrainResult:
    """``fbc pretrain --resume ID``: continue a checkpointed run from its last checkpoint on its own dataset.

    ``domain`` (any name :func:`fbconstrain.envs.get_domain` takes) is the domain the caller expects the model to
    be of: another one raises :class:`DomainMismatchError` before the checkpoint is read. The spec (with the
    allowed ``overrides``, :func:`resume_spec`) is validated before any data is loaded.
    """
    from fbconstrain.data.dataset import load_dataset

    if domain is not None:
        entry = registry.resolve(ref, "model")
        if _domain(domain).name != entry.domain:
            raise DomainMismatchError(f"model {entry.id} is of domain {entry.domain}, not {domain}")
    ck = load_checkpoint(registry, ref)
    spec = resume_spec(ck, overrides)
    dataset_id = ck.entry.inputs[0] if ck.entry.inputs else None
    if dataset_id is None:
        raise RegistryError(f"model {ck.entry.id} records no dataset; cannot resume")
    try:
        ds = load_dataset(registry, dataset_id)
    except RegistryError:
        raise RegistryError(
            f"dataset {dataset_id} of model {ck.entry.id} is not in registry {registry.root}; cannot resume"
        ) from None
    if ds.domain != ck.entry.domain:
        raise DomainMismatchError(
            f"dataset {dataset_id} is of domain {ds.domain}, model {ck.entry.id} of {ck.entry.domain}"
        )
    return train(
        ds.transitions(), spec, domain=ck.entry.domain, registry=registry, dataset_id=dataset_id,
        model_id=ck.entry.id, checkpoint=ck, progress=progress,
    )
