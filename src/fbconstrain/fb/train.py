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

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from fbconstrain.device import resolve_device
from fbconstrain.errors import DataError, DomainMismatchError, RegistryError, TrainingError
from fbconstrain.fb.agent import DeviceData, FBAgent, lr_scale
from fbconstrain.fb.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from fbconstrain.fb.datasets import find_dataset, lookup_domain, relative_speeds
from fbconstrain.fb.interrupts import Interrupted, deferred_stop
from fbconstrain.fb.metrics import metric_columns, row_dict, write_side_files
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.networks import fourier_frequencies, obs_stats
from fbconstrain.fb.runs import resume_spec, stored_spec, this_writer
from fbconstrain.fb.spec import PretrainSpec
from fbconstrain.progress import ProgressFn
from fbconstrain.registry import Registry
from fbconstrain.seeds import resume_generator_seed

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
    """:class:`DataError` naming the first transition with a non-finite value: the loss would be NaN from there."""
    for name in ("obs", "action", "next_obs", "discount"):
        arr = np.asarray(getattr(data, name))
        if arr.size and not np.isfinite(arr).all():
            bad = int(np.flatnonzero(~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1))[0])
            raise DataError(f"dataset has non-finite values in {name} (first at transition {bad}); cannot train on it")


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
    dims = _data_dims(data, checkpoint)
    arch = _run_arch(data, spec, dims, checkpoint)
    with torch.random.fork_rng(devices=[]):  # deterministic init without touching the caller's RNG
        torch.manual_seed(int(spec.seed))
        model = FBModel.from_arch(arch)
    run = _Run(data, spec, FBAgent(model, spec, device), arch, dims, domain=domain, registry=registry,
               dataset_id=dataset_id, model_id=model_id, checkpoint=checkpoint, progress=progress)
    run.loop()
    return run.result()


def _data_dims(data: Any, checkpoint: Checkpoint | None) -> tuple[int, int]:
    """(obs_dim, act_dim) of a finite, non-empty dataset, which a resumed run's checkpoint must share."""
    _check_finite_data(data)
    obs_dim = int(np.asarray(data.obs).shape[1])
    act_dim = int(np.asarray(data.action).shape[1])
    if len(data) < 1:
        raise DataError("dataset has no transitions")
    stored = (checkpoint.arch.get("obs_dim"), checkpoint.arch.get("act_dim")) if checkpoint is not None else None
    if stored is not None and stored != (obs_dim, act_dim):
        raise DataError(
            f"dataset dimensions (obs {obs_dim}, act {act_dim}) do not match checkpoint "
            f"{checkpoint.entry.id} (obs {stored[0]}, act {stored[1]})"
        )
    return obs_dim, act_dim


def _run_arch(data: Any, spec: PretrainSpec, dims: tuple[int, int], checkpoint: Checkpoint | None) -> dict:
    """The model's ``arch``: the checkpoint's for a resumed run (its observation statistics too), else the spec's
    with this dataset's statistics and the run's Fourier frequencies."""
    if checkpoint is not None:
        return dict(checkpoint.arch)
    obs_dim, act_dim = dims
    shift, scale = obs_stats(np.asarray(data.obs)) if spec.obs_norm else (None, None)
    fourier = (fourier_frequencies(obs_dim, spec.fourier_features, spec.fourier_scale, spec.seed)
               if spec.fourier_features else None)
    return spec.arch(obs_dim, act_dim, obs_shift=shift, obs_scale=scale, obs_fourier=fourier)


def _progress_info(named: dict[str, float], ups: float) -> dict[str, Any]:
    """The progress bar's figures of a metric row (``named``: its metrics by name)."""
    info = {"fb": named["fb_loss"], "ortho": named["ortho_loss"], "actor": named["actor_loss"],
            "q": named["q_mean"], "upd/s": ups}
    if "lambda_mean" in named:
        info["λ"] = named["lambda_mean"]
    return info


class _Run:
    """One call of :func:`train`: the agent, its metric rows and on-device interval buffer, and the checkpoints.

    ``buf`` holds the per-step metrics of the steps after ``interval_start`` (exclusive) up to ``step``; it is
    read on the host only when the interval is logged or checkpointed (:meth:`check_interval`).
    """

    def __init__(self, data: Any, spec: PretrainSpec, agent: FBAgent, arch: dict, dims: tuple[int, int], *,
                 domain: str, registry: Registry | None, dataset_id: str | None, model_id: str | None,
                 checkpoint: Checkpoint | None, progress: ProgressFn | None):
        self.data, self.spec, self.agent, self.arch, self.device = data, spec, agent, arch, agent.device
        self.obs_dim, self.act_dim = dims
        self.domain, self.registry, self.dataset_id, self.progress = domain, registry, dataset_id, progress
        self.names = agent.metric_names
        self.columns = metric_columns(self.names)
        self.start, self.rows, self.seconds_before = 0, [], 0.0
        pending = self._restore(checkpoint) if checkpoint is not None else None
        if pending is None:  # no metric values of steps after the last row
            pending = np.zeros((0, len(self.names)), dtype=np.float32)
        if registry is not None and model_id is None:
            model_id = registry.new_id("model", domain)
        self.model_id = model_id
        self.checkpointed = registry is not None and model_id is not None
        self.total = spec.steps
        speed = relative_speeds(domain, data) if agent.conditioning.needs_speed else None
        self.dev_data = DeviceData.from_transitions(data, self.device, speed)
        self.last_saved = self.start
        self.writer = this_writer()
        if registry is not None and checkpoint is None:
            self.save(0, 0.0, False)
        self.step = self.start
        self.interval_start = self.start - len(pending)
        rows = max(1, min(spec.log_every + len(pending), self.total - self.interval_start))
        self.buf = torch.zeros((rows, len(self.names)), device=self.device)
        if len(pending):
            self.buf[: len(pending)].copy_(torch.from_numpy(pending).to(self.buf.dtype))
        self.t0 = time.perf_counter()
        self.t_interval = self.t0
        self.next_report = self.t0 + PROGRESS_INTERVAL_S
        self.info: dict[str, Any] = {}

    def _restore(self, checkpoint: Checkpoint) -> np.ndarray | None:
        """Continue from ``checkpoint``: agent state, RNGs, rows and time so far; returns its unlogged metrics."""
        same_device = checkpoint.generator_device == self.device.type
        self.agent.load_state(checkpoint.state, restore_generator=same_device)
        if not same_device:  # a CPU generator state cannot seed a CUDA generator: reseed deterministically
            self.agent.generator.manual_seed(resume_generator_seed(self.spec.seed, checkpoint.step))
        checkpoint.restore_global_rng()
        self.start = checkpoint.step
        self.rows = [list(r) for r in checkpoint.metrics_rows]
        self.seconds_before = float(checkpoint.entry.meta.get("seconds", 0.0))
        if checkpoint.pending_metrics is not None and checkpoint.pending_metrics.shape[1:] == (len(self.names),):
            return checkpoint.pending_metrics
        return None

    def elapsed(self) -> float:
        """Training seconds of the whole run so far, earlier processes included."""
        return self.seconds_before + time.perf_counter() - self.t0

    def save(self, step: int, train_seconds: float, finished: bool, unlogged: Any = None) -> None:
        """Checkpoint the run at ``step`` (with ``unlogged``, the metrics since the last row), if it has a registry."""
        if not self.checkpointed:
            return
        if not self.agent.weights_finite():
            raise TrainingError(
                f"non-finite weights at step {step}; training stopped, last good checkpoint {self.model_id} "
                f"is at step {self.last_saved}"
            )
        data, spec, arch = self.data, self.spec, self.arch
        meta = {
            "step": step, "steps": self.total, "arch": arch, "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "d": arch["d"], "device": self.device.type, "dataset": self.dataset_id, "seconds": round(train_seconds, 3),
            "finished": finished, "final_metrics": row_dict(self.rows[-1], self.columns) if self.rows else {},
            "transitions": len(data), "writer": self.writer,
        }
        save_checkpoint(
            self.registry, self.model_id, agent_state=self.agent.state(), generator_device=self.device.type,
            domain=self.domain, spec=spec.record(), seed=int(spec.seed), dataset_id=self.dataset_id,
            metrics_columns=self.columns, metrics_rows=self.rows, meta=meta,
            sample=(data, spec.sample_rows, int(spec.seed)) if hasattr(data, "next_physics") else None,
            pending_metrics=None if unlogged is None else np.asarray(unlogged, dtype=np.float32),
        )

    def save_here(self, unlogged: Any) -> None:
        """Checkpoint at the step reached, which becomes the last good checkpoint."""
        self.save(self.step, self.elapsed(), self.step == self.total, unlogged)
        self.last_saved = self.step

    def check_interval(self, upto: int) -> torch.Tensor:
        """The metrics of steps ``interval_start + 1 … upto`` on the host; :class:`TrainingError` if any is not
        finite."""
        vals = self.buf[: upto - self.interval_start].to("cpu")  # the only device → host read of an interval
        finite = torch.isfinite(vals).all(dim=1)
        if not bool(finite.all()):
            first = int((~finite).nonzero()[0, 0]) + self.interval_start + 1
            bad = ", ".join(f"{k}={v:.3g}" for k, v in zip(self.names, vals[first - self.interval_start - 1].tolist()))
            where = (
                f"last good checkpoint {self.model_id} is at step {self.last_saved}" if self.registry is not None
                else "no checkpoint was written"
            )
            raise TrainingError(f"non-finite loss at step {first} ({bad}); training stopped, {where}")
        return vals

    def log_row(self, vals: torch.Tensor) -> None:
        """Append the metric row of the interval ``vals`` ending at this step, write the side files, report it."""
        now = time.perf_counter()
        timed = self.step - max(self.interval_start, self.start)  # steps of this interval run by this process
        ups = timed / max(now - self.t_interval, 1e-9)
        row = [float(self.step), *vals.mean(0).tolist(), self.seconds_before + now - self.t0, ups]
        self.rows.append(row)
        self.interval_start, self.t_interval = self.step, now
        if self.checkpointed:
            write_side_files(self.registry, self.model_id, self.rows, self.columns)
        self.info = _progress_info(dict(zip(self.names, row[1:])), ups)
        if self.progress is not None:
            self.progress(self.step, self.total, dict(self.info))
            self.next_report = time.perf_counter() + PROGRESS_INTERVAL_S

    def loop(self) -> None:
        """Update until ``spec.steps``; SIGINT/SIGTERM checkpoints at the step reached, then :class:`Interrupted`."""
        with deferred_stop(self.checkpointed) as stop:
            while self.step < self.total:
                self.update()
                self.log_and_save(stopping=stop["signum"] is not None)
                if stop["signum"] is not None:
                    self.stop_here(int(stop["signum"]))
                if self.progress is not None and time.perf_counter() >= self.next_report:
                    self.progress(self.step, self.total, dict(self.info))
                    self.next_report = time.perf_counter() + PROGRESS_INTERVAL_S

    def update(self) -> None:
        """One update; its metrics go to the interval buffer, on the device."""
        if self.spec.lr_decay > 0:
            self.agent.set_lr_scale(lr_scale(self.step, self.total, self.spec.lr_decay))
        metrics = self.agent.step(self.dev_data)
        self.buf[self.step - self.interval_start].copy_(metrics)
        self.step += 1

    def log_and_save(self, stopping: bool) -> None:
        """The metric row and the checkpoint that fall on this step (a checkpoint whenever ``stopping``)."""
        step = self.step
        log_now = step % self.spec.log_every == 0 or step == self.total
        save_now = step % self.spec.save_every == 0 or step == self.total or stopping
        if log_now or save_now:
            vals = self.check_interval(step)
            if log_now:
                self.log_row(vals)
            if save_now:
                self.save_here(None if log_now else vals.numpy())

    def stop_here(self, signum: int) -> None:
        """A stop signal arrived: checkpoint this step unless done, then raise :class:`Interrupted` before the end."""
        if self.last_saved != self.step:  # the signal came during this step's metrics row or progress call
            vals = self.check_interval(self.step)
            self.save_here(vals.numpy() if self.step != self.interval_start else None)
        if self.step < self.total:
            raise Interrupted(signum, self.step, self.total, self.model_id)

    def result(self) -> TrainResult:
        """What the run produced (the model in eval mode)."""
        seconds = time.perf_counter() - self.t0
        model = self.agent.model
        model.eval()
        rows, columns = self.rows, self.columns
        return TrainResult(
            id=self.model_id, dataset=self.dataset_id, domain=self.domain, steps=self.step, start_step=self.start,
            seconds=seconds, final_metrics=row_dict(rows[-1], columns) if rows else {},
            metrics=[row_dict(r, columns) for r in rows], device=self.device.type, spec=self.spec, model=model,
            agent=self.agent,
        )


# ------------------------------------------------------------------------------------ registry-level entry points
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

    dom = lookup_domain(domain)
    entry = find_dataset(registry, domain, dataset)
    resolve_device(spec.device)  # fail before loading data
    ds = load_dataset(registry, entry.id)
    return train(
        ds.transitions(), spec, domain=dom.name, registry=registry, dataset_id=entry.id, model_id=model_id,
        progress=progress,
    )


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
        if lookup_domain(domain).name != entry.domain:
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
