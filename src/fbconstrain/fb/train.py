"""The FB pretraining loop: data on the device once, on-device batches, metrics, checkpoints, exact resume.

The hot loop never reads a tensor back to the host: each step's metric vector is copied into a device
buffer, and the buffer is read once per ``log_every`` steps (and at checkpoints). That read is where a
non-finite loss is detected, with the exact step; training then stops with :class:`TrainingError` and
the last good checkpoint stays as it is (a checkpoint is only written after its interval was checked and
all weights are finite).

Checkpoints (kind ``model``) are written at step 0, every ``save_every`` steps and at the end, each one
replacing the previous atomically. With the same seed and device, a run interrupted and resumed from a
checkpoint ends with exactly the same weights as an uninterrupted one (all randomness of the loop comes
from one generator whose state is in the checkpoint).
"""

from __future__ import annotations

import csv
import json
import math
import os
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
from fbconstrain.fb.networks import FBModel, fourier_frequencies, obs_stats
from fbconstrain.fb.spec import RESUMABLE_FIELDS, PretrainSpec, make_spec
from fbconstrain.registry import Registry
from fbconstrain.progress import ProgressFn
from fbconstrain.seeds import resume_generator_seed

def metric_columns(metric_names: tuple[str, ...]) -> list[str]:
    """The CSV/JSONL/checkpoint metric columns of a run whose agent logs ``metric_names``."""
    return ["step", *metric_names, "seconds", "updates_per_s"]


#: Metric columns of an FB run (a CRL_FB run appends its own metrics: ``metric_columns(agent.metric_names)``).
COLUMNS = metric_columns(METRIC_NAMES)
PROGRESS_INTERVAL_S = 0.5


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
    # ``auto`` precision is stored resolved, so that a resumed run and the checkpoint say what was used.
    spec = spec.model_copy(update={"precision": resolve_precision(spec.precision, device)})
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
    if checkpoint is not None:
        same_device = checkpoint.generator_device == device.type
        agent.load_state(checkpoint.state, restore_generator=same_device)
        if not same_device:  # a CPU generator state cannot seed a CUDA generator: reseed deterministically
            agent.generator.manual_seed(resume_generator_seed(spec.seed, checkpoint.step))
        checkpoint.restore_global_rng()
        start = checkpoint.step
        rows = [list(r) for r in checkpoint.metrics_rows]
        seconds_before = float(checkpoint.entry.meta.get("seconds", 0.0))

    if registry is not None and model_id is None:
        model_id = registry.new_id("model", domain)
    total = spec.steps
    dev_data = DeviceData.from_transitions(data, device)
    last_saved = start

    def save(step: int, train_seconds: float, finished: bool) -> None:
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
        }
        save_checkpoint(
            registry, model_id, agent_state=agent.state(), generator_device=device.type, domain=domain,
            spec=spec.record(), seed=int(spec.seed), dataset_id=dataset_id, metrics_columns=columns,
            metrics_rows=rows, meta=meta,
            sample=(data, spec.sample_rows, int(spec.seed)) if hasattr(data, "next_physics") else None,
        )

    if registry is not None and checkpoint is None:
        save(0, 0.0, False)

    n_metrics = len(names)
    buf = torch.zeros((max(1, min(spec.log_every, total - start)), n_metrics), device=device)
    step = start
    interval_start = start  # first step (exclusive) of the metric interval held in ``buf``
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

    while step < total:
        if spec.lr_decay > 0:
            agent.set_lr_scale(lr_scale(step, total, spec.lr_decay))
        metrics = agent.step(dev_data)
        buf[step - interval_start].copy_(metrics)
        step += 1
        log_now = step % spec.log_every == 0 or step == total
        save_now = step % spec.save_every == 0 or step == total
        if log_now or save_now:
            vals = check_interval(step)
            if log_now:
                now = time.perf_counter()
                ups = (step - interval_start) / max(now - t_interval, 1e-9)
                row = [float(step), *vals.mean(0).tolist(), seconds_before + now - t0, ups]
                rows.append(row)
                interval_start, t_interval = step, now
                if registry is not None and model_id is not None:
                    _write_side_files(registry, model_id, rows, columns)
                info = {"fb": row[1], "ortho": row[4], "actor": row[5], "q": row[6], "upd/s": ups}
                if "lambda_mean" in names:
                    info["λ"] = row[1 + names.index("lambda_mean")]
                if progress is not None:
                    progress(step, total, dict(info))
                    next_report = time.perf_counter() + PROGRESS_INTERVAL_S
            if save_now:
                save(step, seconds_before + time.perf_counter() - t0, step == total)
                last_saved = step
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
