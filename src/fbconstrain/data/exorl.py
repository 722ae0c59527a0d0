"""Import an ExORL ``buffer/`` folder (docs/design.md B3) into one registry dataset.

ExORL stores one episode per ``<timestamp>_<index>_<length>.npz`` file with ``observation`` (T+1, obs_dim),
``action`` (T+1, act_dim; row 0 a dummy), ``reward`` (T+1, 1), ``discount`` (T+1, 1) and ``physics``
(T+1, state_dim) from ``physics.get_state()`` — the layout of our datasets, so import is a copy. ``reward``
is not kept (datasets are reward-free; rewards are relabelled from ``physics`` for any task).

Files are read and appended one at a time (memory stays at one episode). Every problem — dimensions of
another domain, missing keys, truncated or corrupt files, ragged lengths, non-finite values, an empty
folder — raises :class:`DataError` naming the file, and because the write happens inside
:func:`create_dataset`, nothing is left in the registry (not even a temporary file).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

from fbconstrain.data.dataset import create_dataset
from fbconstrain.data.summary import DEFAULT_MAX_ROWS, EpisodeSummarizer, SummaryCounts, finalize, summary_stride
from fbconstrain.envs.cost import check_speed_limit
from fbconstrain.envs.tasks import DOMAINS, DomainSpec, get_domain
from fbconstrain.errors import DataError, SpecError
from fbconstrain.registry import Registry
from fbconstrain.progress import ProgressFn

REQUIRED_KEYS = ("observation", "action", "physics", "discount")
_NAME_RE = re.compile(r"^(?P<stamp>[^_]+)_(?P<index>\d+)_(?P<length>\d+)\.npz$")


@dataclass
class ImportResult:
    """What :func:`import_exorl` wrote: dataset id, summary, meta."""

    id: str
    summary: dict[str, Any]
    meta: dict[str, Any]


def _sort_key(path: Path) -> tuple[int, str, str]:
    m = _NAME_RE.match(path.name)
    if m is None:
        return (2**62, "", path.name)
    return (int(m["index"]), m["stamp"], path.name)


def find_episode_files(path: str | Path) -> tuple[Path, list[Path]]:
    """The buffer folder and its episode files in ExORL order (episode index, then timestamp, then name).

    ``path`` may be the ``buffer/`` folder itself or a folder that contains one (``…/walker/rnd``).
    """
    root = Path(path).expanduser()
    if not root.exists():
        raise DataError(f"{root}: no such folder")
    if not root.is_dir():
        raise DataError(f"{root}: not a folder (give the ExORL buffer/ folder)")
    if not any(root.glob("*.npz")) and (root / "buffer").is_dir():
        root = root / "buffer"
    files = sorted((f for f in root.iterdir() if f.suffix == ".npz" and f.is_file()), key=_sort_key)
    if not files:
        raise DataError(f"{root}: empty folder, no ExORL episode files (*.npz)")
    return root, files


def _domain_guess(obs_dim: int, act_dim: int) -> str:
    for spec in DOMAINS.values():
        if spec.obs_dim == obs_dim and spec.act_dim == act_dim:
            return spec.short
    return ""


def read_episode(file: Path, domain: DomainSpec) -> dict[str, np.ndarray]:
    """Load and validate one ExORL episode file against a domain; raises :class:`DataError` naming ``file``."""
    try:
        with np.load(file, allow_pickle=False) as z:
            missing = [k for k in REQUIRED_KEYS if k not in z.files]
            if missing:
                raise DataError(f"{file}: missing key(s) {', '.join(missing)} "
                                f"(an ExORL episode holds {', '.join(REQUIRED_KEYS)} and reward)")
            arrays = {k: np.asarray(z[k]) for k in REQUIRED_KEYS}
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile/zlib/EOF/pickle/OS errors all mean "not a whole file"
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DataError(f"{file}: unreadable episode file, truncated or corrupt ({detail})") from None

    obs, act, phys = arrays["observation"], arrays["action"], arrays["physics"]
    for name, arr in (("observation", obs), ("action", act), ("physics", phys)):
        if arr.ndim != 2:
            raise DataError(f"{file}: {name} has shape {arr.shape}, expected (T+1, dim)")
    if obs.shape[1] != domain.obs_dim or act.shape[1] != domain.act_dim or phys.shape[1] != domain.state_dim:
        guess = _domain_guess(obs.shape[1], act.shape[1])
        hint = f" — looks like a {guess} episode (wrong --domain?)" if guess and guess != domain.short else ""
        raise DataError(
            f"{file}: dimensions obs {obs.shape[1]}, action {act.shape[1]}, physics {phys.shape[1]} do not fit "
            f"domain {domain.short} (obs {domain.obs_dim}, action {domain.act_dim}, physics {domain.state_dim})"
            f"{hint}")
    rows = obs.shape[0]
    disc = arrays["discount"].reshape(-1) if arrays["discount"].size == rows else None
    if act.shape[0] != rows or phys.shape[0] != rows or disc is None:
        raise DataError(f"{file}: arrays have different lengths (observation {rows}, action {act.shape[0]}, "
                        f"physics {phys.shape[0]}, discount {arrays['discount'].shape})")
    if rows < 2:
        raise DataError(f"{file}: episode has no transitions ({rows} row)")
    m = _NAME_RE.match(file.name)
    if m is not None and int(m["length"]) != rows - 1:
        raise DataError(f"{file}: name says {int(m['length'])} steps but the arrays hold {rows - 1}")
    for name, arr in (("observation", obs), ("action", act), ("physics", phys), ("discount", disc)):
        if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isfinite(arr)):
            raise DataError(f"{file}: {name} holds non-numeric or non-finite values")
    return {
        "observation": obs.astype(np.float32, copy=False),
        "action": act.astype(np.float32, copy=False),
        "physics": phys.astype(np.float64, copy=False),
        "discount": disc.astype(np.float32, copy=False),
    }


def _algorithm_of(buffer: Path) -> Optional[str]:
    """ExORL lays data out as ``<domain>/<algorithm>/buffer``; return the algorithm folder's name if so."""
    return buffer.parent.name if buffer.name == "buffer" and buffer.parent.name else None


def import_exorl(
    path: str | Path,
    domain: str,
    registry: Registry,
    *,
    speed_limit: float | None = None,
    max_episodes: int | None = None,
    summary_rows: int = DEFAULT_MAX_ROWS,
    progress: ProgressFn | None = None,
) -> ImportResult:
    """Import ExORL episodes from ``path`` as one dataset of ``domain``; atomic, bounded memory."""
    spec = get_domain(domain)
    if max_episodes is not None and max_episodes < 1:
        raise SpecError(f"max_episodes must be ≥ 1, got {max_episodes}")
    check_speed_limit(speed_limit)
    buffer, files = find_episode_files(path)
    if max_episodes is not None:
        files = files[:max_episodes]
    first = read_episode(files[0], spec)
    length = first["observation"].shape[0] - 1
    stride = summary_stride(len(files) * length, summary_rows)
    limit = float(spec.speed_limit if speed_limit is None else speed_limit)
    summ = EpisodeSummarizer(spec.name, limit, stride)
    algorithm = _algorithm_of(buffer)
    meta: dict[str, Any] = {
        "source": "exorl", "domain": spec.name, "agent": f"exorl:{algorithm}" if algorithm else "exorl",
        "seed": None, "speed_limit": limit, "source_path": str(buffer.resolve()), "files": len(files),
        "first_file": files[0].name, "last_file": files[-1].name,
    }
    run_spec = {"path": str(buffer.resolve()), "domain": spec.name, "speed_limit": speed_limit,
                "max_episodes": max_episodes, "summary_rows": summary_rows}
    started = time.perf_counter()
    total = SummaryCounts()
    with create_dataset(registry, spec.name, episode_length=length, spec=run_spec, seed=None, meta=meta) as (
            ds_id, writer, w_meta):
        for i, file in enumerate(files):
            ep = first if i == 0 else read_episode(file, spec)
            if ep["observation"].shape[0] != length + 1:
                raise DataError(f"{file}: episode has {ep['observation'].shape[0] - 1} steps, the first file "
                                f"({files[0].name}) has {length}; a dataset holds episodes of one length")
            writer.append(ep["observation"], ep["action"], ep["physics"], ep["discount"])
            total.merge(summ.episode(i, ep["action"], ep["physics"]))
            if progress is not None:
                progress(i + 1, len(files), {"file": file.name})
        summary = finalize(total, spec.name, limit, stride)
        w_meta["summary"] = summary
        w_meta["wall_seconds"] = round(time.perf_counter() - started, 3)
    return ImportResult(id=ds_id, summary=summary, meta=dict(w_meta))
