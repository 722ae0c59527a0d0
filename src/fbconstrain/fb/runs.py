"""Which stored model is a run of a spec, and whether it may be continued: the rules ``fbc pretrain`` (continue an
interrupted run) and ``fbc sweep --stage pretrain`` (skip or resume a cell) share."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Any

from fbconstrain.device import resolve_device, resolve_precision
from fbconstrain.errors import SpecError
from fbconstrain.fb.checkpoint import Checkpoint
from fbconstrain.fb.datasets import lookup_domain
from fbconstrain.fb.spec import RESUMABLE_FIELDS, PretrainSpec, make_spec, stored_values
from fbconstrain.fb.status import is_finished
from fbconstrain.registry import Entry, Registry


def stored_spec(spec: PretrainSpec) -> PretrainSpec:
    """The spec as a run stores it: ``auto`` precision resolved on this machine (so that a resumed run and the
    checkpoint say what was used, and a stored run is recognised by :func:`same_run`)."""
    return spec.model_copy(update={"precision": resolve_precision(spec.precision, resolve_device(spec.device))})


def same_run(entry: Entry, record: dict[str, Any], dataset: str) -> bool:
    """Whether stored model ``entry`` is a run of spec ``record`` (a :meth:`PretrainSpec.record` of a
    :func:`stored_spec`) on ``dataset``: every field equal but those ``--resume`` may change (RESUMABLE_FIELDS).
    The one matching rule of ``fbc pretrain`` (continue an interrupted run) and ``fbc sweep --stage pretrain``."""
    if not entry.inputs or entry.inputs[0] != dataset:
        return False
    try:
        stored = make_spec(stored_values(entry.spec)).record()  # an older file's spec, as it was trained
    except SpecError:
        return False
    keys = (set(record) | set(stored)) - set(RESUMABLE_FIELDS)
    return all(stored.get(k) == record.get(k) for k in keys)


def process_start(pid: int) -> int | None:
    """Start time of process ``pid`` (clock ticks since boot, Linux's /proc) or ``None``; -1 for a zombie."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return -1 if fields[0] in ("Z", "X") else int(fields[19])


def this_writer() -> dict[str, Any]:
    """The ``meta.writer`` of a checkpoint this process writes: host, pid and the process's start time."""
    return {"host": socket.gethostname(), "pid": os.getpid(), "started": process_start(os.getpid())}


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
    started = process_start(pid)
    if started == -1:
        return False
    return writer.get("started") is None or started is None or started == writer["started"]


def matching_runs(registry: Registry, domain: str, spec: PretrainSpec, dataset: str) -> list[Entry]:
    """The stored models of ``spec`` on ``dataset`` (:func:`same_run`), oldest first."""
    record = stored_spec(spec).record()
    return [e for e in registry.list("model", lookup_domain(domain).name) if same_run(e, record, dataset)]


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


def resume_spec(checkpoint: Checkpoint, overrides: dict[str, Any] | None = None) -> PretrainSpec:
    """The stored spec with the allowed resume overrides (steps, log_every, save_every, device) applied."""
    changes = {k: v for k, v in (overrides or {}).items() if v is not None}
    stored = stored_values(checkpoint.entry.spec)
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
