"""Where the cells run: a local process pool, or Ray tasks on a local Ray or a cluster (no scheduler of ours).

Both call :func:`fbconstrain.sweep.cells.run_cell` (or the ``fn`` given) once per cell and report each
finished cell through ``on_done`` as it completes, in completion order.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterator, Optional

from fbconstrain.errors import FbcError
from fbconstrain.sweep.cells import CellFn, error_line, init_pool_worker, init_worker, pool_cell, run_cell
from fbconstrain.sweep.grid import Cell, SweepSpec

#: Seconds to wait for a TCP answer from a Ray address before refusing it.
CONNECT_TIMEOUT_S = 3.0
#: Seconds a child process may take to connect to the cluster (ray.init retries for ≈ 20 s on an address
#: that answers TCP but is no Ray, e.g. behind a proxy, so the probe runs apart and is cut off).
PROBE_TIMEOUT_S = 10.0
_PROBE = "import sys, ray; ray.init(address=sys.argv[1], log_to_driver=False, logging_level=40); ray.shutdown()"
#: Object store of a local Ray started by a sweep: results are small dicts.
LOCAL_OBJECT_STORE_BYTES = 100 * 1024 * 1024

DoneFn = Callable[[Cell, dict[str, Any]], None]


def run_local(root: str, cells: list[Cell], spec: SweepSpec, workers: int, on_done: DoneFn,
              fn: CellFn = run_cell) -> None:
    """A pool of ``workers`` spawned processes, one torch thread each (spawn: no forked torch/MuJoCo state), that
    die with this process however it ends (:func:`fbconstrain.sweep.cells.die_with_parent`).

    Interrupted (Ctrl-C, or SIGTERM, which the driver takes as Ctrl-C here), the driver cancels the cells not
    started, sends each worker SIGTERM once (a cell in progress stops as at Ctrl-C: a pretraining cell writes a
    checkpoint at its step, a result being written is removed whole), waits for them and re-raises."""
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(cells))), mp_context=ctx,
                               initializer=init_pool_worker, initargs=(os.getpid(),))
    pending: dict[Any, Cell] = {}
    try:
        with _sigterm_as_interrupt():
            pending = {pool.submit(pool_cell, fn, root, cell, spec): cell for cell in cells}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    cell = pending.pop(fut)
                    try:
                        out = fut.result()
                    except KeyboardInterrupt as exc:  # that worker alone was sent SIGTERM: its cell stopped
                        out = {"label": cell.label, "ok": False, "error": f"worker interrupted: {error_line(exc)}"}
                    except Exception as exc:  # noqa: BLE001 - a worker that died (killed, out of memory)
                        out = {"label": cell.label, "ok": False, "error": f"worker died: {error_line(exc)}"}
                    on_done(cell, out)
    except BaseException:
        for fut in pending:
            fut.cancel()
        for proc in list((getattr(pool, "_processes", None) or {}).values()):  # CPython's pid → process map
            with contextlib.suppress(OSError, ValueError):
                if proc.is_alive():
                    os.kill(proc.pid, signal.SIGTERM)
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While the pool runs, SIGTERM to the driver raises :class:`KeyboardInterrupt` (its workers are then stopped
    as at Ctrl-C) instead of ending it at once; off the main thread nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old if old is not None else signal.SIG_DFL)


def check_address(address: str) -> None:
    """Refuse, within seconds, a ``HOST:PORT`` (or ``ray://HOST:PORT``) where no Ray cluster answers: a TCP
    connect first (:data:`CONNECT_TIMEOUT_S`), then a connection by a child process (:data:`PROBE_TIMEOUT_S`)."""
    if address == "auto":
        return  # ray.init(address="auto") itself fails at once when no cluster runs here
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise FbcError(f"--address must be auto or HOST:PORT (e.g. 10.0.0.5:6379), got {address!r}")
    hint = "(start one with `ray start --head`, or leave --address out for a local Ray)"
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise FbcError(f"cannot reach a Ray cluster at {address}: {reason} within {CONNECT_TIMEOUT_S:g} s "
                       f"{hint}") from None
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE, address], capture_output=True, text=True,
                               timeout=PROBE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise FbcError(f"no Ray cluster answered at {address} within {PROBE_TIMEOUT_S:g} s (the port is open, "
                       f"but no Ray head seems to listen there) {hint}") from None
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["connection failed"])[-1]
        raise FbcError(f"cannot connect to Ray at {address}: {last}")


def connect_ray(address: Optional[str], workers: Optional[int]) -> bool:
    """Connect to the cluster at ``address`` (already probed by :func:`check_address` before anything was
    written), or start a local Ray with ``workers`` CPUs; True if we started it."""
    import logging

    import ray

    if ray.is_initialized():
        return False
    common = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING,
              "configure_logging": True}
    if address is None:
        ray.init(num_cpus=workers, object_store_memory=LOCAL_OBJECT_STORE_BYTES, **common)
        return True
    try:
        ray.init(address=address, **common)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise FbcError(f"cannot connect to Ray at {address}: {str(exc).splitlines()[0]}") from None
    return False


def ray_gpus(spec: SweepSpec) -> float:
    """GPUs per pretraining task: ``--gpus-per-job``, else 1 when the cluster has GPUs (0 for evaluation cells)."""
    import ray

    if spec.stage != "pretrain":
        return 0.0
    if spec.gpus_per_job is not None:
        return float(spec.gpus_per_job)
    return 1.0 if ray.cluster_resources().get("GPU", 0) > 0 else 0.0


def _ray_cell(root: str, cell: Cell, spec: SweepSpec, fn: CellFn) -> dict[str, Any]:
    init_worker()
    return fn(root, cell, spec)


def require_ray() -> None:
    """Refuse ``--backend ray`` where Ray is not installed (it is an extra)."""
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise FbcError("--backend ray needs Ray: pip install 'fbconstrain[ray]' (scripts/setup.sh installs it)")


def run_ray(root: str, cells: list[Cell], spec: SweepSpec, on_done: DoneFn, fn: CellFn = run_cell) -> None:
    """Each cell a Ray task of one CPU (and :func:`ray_gpus` GPUs); the registry must be a folder every node
    sees at the same path. Ray is connected to (or started) here and a local Ray is shut down at the end."""
    require_ray()
    import ray

    started = connect_ray(spec.address, spec.workers)
    try:
        task = ray.remote(_ray_cell).options(num_cpus=1, num_gpus=ray_gpus(spec), max_retries=0)
        pending = {task.remote(root, cell, spec, fn): cell for cell in cells}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                cell = pending.pop(ref)
                try:
                    out = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a task whose worker died
                    out = {"label": cell.label, "ok": False, "error": f"ray task failed: {error_line(exc)}"}
                on_done(cell, out)
    finally:
        if started:
            ray.shutdown()
