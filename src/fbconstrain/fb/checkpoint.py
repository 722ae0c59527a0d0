"""FB checkpoints as registry objects of kind ``model`` (HDF5; no pickle, readable without torch).

Layout inside the file (header attributes are the registry's: spec, seed, inputs = [dataset id], meta):

- ``model/<name>``            online weights (state_dict of :class:`FBModel`), float32
- ``ema/<name>``              averaged weights (only when trained with ``ema_tau`` > 0): what inference loads
- ``target_forward/<name>``   F̄ weights;  ``target_backward/<name>``  B̄ weights
- ``optimizer/state/<i>/<k>`` Adam moments and step per parameter; attribute ``param_groups`` (JSON)
- ``conservative/weight/log_alpha``, ``conservative/optimizer/…`` conservative FB's penalty weight and its Adam
  state (only with ``--conservative``)
- ``rng/generator``           state of the batch/noise generator (attribute ``device``),
  ``rng/torch_cpu``, ``rng/torch_cuda/<i>``, attribute ``numpy`` (JSON)
- ``metrics/table``           (rows, columns) float64, attribute ``columns`` (JSON); ``metrics/pending``
  (steps since the last row, metrics) float32: the values of the interval not yet logged (resume logs it whole)
- ``sample/{next_obs,action,next_physics}`` a seeded subset of the training data for reward inference

``meta`` holds ``step``, ``steps``, ``arch`` (to rebuild the model), ``obs_dim``, ``act_dim``, ``d``,
``device``, ``dataset``, ``seconds`` (training time so far), ``finished`` (only a finished model can be a
default: :func:`fbconstrain.fb.status.is_finished`), ``final_metrics`` and ``writer`` (host, pid and process start
of the process that wrote it: a run still training there is not taken over,
:func:`fbconstrain.fb.runs.training_elsewhere`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Mapping

import h5py
import numpy as np
import torch

from fbconstrain.data.dataset import Transitions
from fbconstrain.errors import RegistryError
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.status import is_finished, model_method, training_progress  # noqa: F401 - re-exported
from fbconstrain.registry import Entry, Registry


# ---------------------------------------------------------------------------------------------- helpers
def _to_numpy(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu").contiguous().numpy()


def _write_tensors(group: h5py.Group, tensors: Mapping[str, torch.Tensor]) -> None:
    for name, t in tensors.items():
        group.create_dataset(name, data=_to_numpy(t))


def _read_tensors(group: h5py.Group) -> dict[str, torch.Tensor]:
    return {name: torch.from_numpy(np.array(group[name])) for name in group}


def _write_optimizer(group: h5py.Group, state: Mapping[str, Any]) -> None:
    group.attrs["param_groups"] = json.dumps(state["param_groups"], default=_json_default)
    st = group.create_group("state")
    for pid, slots in state["state"].items():
        g = st.create_group(str(pid))
        for k, v in slots.items():
            if isinstance(v, torch.Tensor):
                g.create_dataset(k, data=_to_numpy(v))
            else:
                g.attrs[k] = json.dumps(v)


def _read_optimizer(group: h5py.Group) -> dict[str, Any]:
    groups = json.loads(group.attrs["param_groups"])
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    state: dict[int, dict[str, Any]] = {}
    for pid, g in group["state"].items():
        slots: dict[str, Any] = {k: torch.from_numpy(np.array(g[k])) for k in g}
        slots.update({k: json.loads(v) for k, v in g.attrs.items()})
        state[int(pid)] = slots
    return {"state": state, "param_groups": groups}


def _json_default(o: Any) -> Any:
    if isinstance(o, torch.Tensor):
        return o.item()
    if isinstance(o, (np.generic,)):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _numpy_rng_state() -> dict[str, Any]:
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {"kind": kind, "keys": keys.tolist(), "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)}


def _set_numpy_rng_state(s: Mapping[str, Any]) -> None:
    np.random.set_state((s["kind"], np.asarray(s["keys"], dtype=np.uint32), s["pos"], s["has_gauss"], s["cached"]))


# ---------------------------------------------------------------------------------------------- writing
def save_checkpoint(
    registry: Registry,
    model_id: str,
    *,
    agent_state: Mapping[str, Any],
    generator_device: str,
    domain: str,
    spec: Mapping[str, Any],
    seed: int,
    dataset_id: str | None,
    metrics_columns: list[str],
    metrics_rows: list[list[float]],
    meta: Mapping[str, Any],
    sample: tuple[Any, int, int] | None = None,
    pending_metrics: np.ndarray | None = None,
) -> Entry:
    """Write (or atomically replace) checkpoint ``model_id``; returns its registry entry.

    ``agent_state`` is :meth:`fbconstrain.fb.agent.FBAgent.state`. ``sample`` = (transitions, rows, seed)
    stores a seeded subset of the training data (group ``sample``, :func:`write_sample`)
    so that reward inference works without the dataset. ``pending_metrics`` are the per-step metric values since
    the last metrics row (``metrics/pending``), so that a resumed run logs the same next row. The registry writes
    to a temporary file and renames it over the old checkpoint only when complete, so a crash keeps the previous
    checkpoint.
    """
    with registry.create(
        "model", domain=domain, spec=dict(spec), seed=seed, inputs=[dataset_id] if dataset_id else [],
        meta=dict(meta), id=model_id, overwrite=True,
    ) as w:
        f = w.file
        _write_tensors(f.create_group("model"), agent_state["model"])
        if agent_state.get("ema") is not None:
            _write_tensors(f.create_group("ema"), agent_state["ema"])
        _write_tensors(f.create_group("target_forward"), agent_state["target_forward"])
        _write_tensors(f.create_group("target_backward"), agent_state["target_backward"])
        _write_optimizer(f.create_group("optimizer"), agent_state["optimizer"])
        if agent_state.get("conservative") is not None:  # conservative FB's log α and its Adam state
            cg = f.create_group("conservative")
            _write_tensors(cg.create_group("weight"), {"log_alpha": agent_state["conservative"]["log_alpha"]})
            _write_optimizer(cg.create_group("optimizer"), agent_state["conservative"]["optimizer"])
        rng = f.create_group("rng")
        rng.create_dataset("generator", data=_to_numpy(agent_state["generator"]))
        rng.attrs["device"] = generator_device
        rng.create_dataset("torch_cpu", data=_to_numpy(torch.get_rng_state()))
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            cg = rng.create_group("torch_cuda")
            for i, s in enumerate(torch.cuda.get_rng_state_all()):
                cg.create_dataset(str(i), data=_to_numpy(s))
        rng.attrs["numpy"] = json.dumps(_numpy_rng_state())
        mg = f.create_group("metrics")
        table = np.asarray(metrics_rows, dtype=np.float64).reshape(len(metrics_rows), len(metrics_columns))
        mg.create_dataset("table", data=table)
        mg.attrs["columns"] = json.dumps(list(metrics_columns))
        if pending_metrics is not None and len(pending_metrics):
            mg.create_dataset("pending", data=np.asarray(pending_metrics, dtype=np.float32))
        if sample is not None and sample[1] > 0:
            w.meta["sample_rows"] = write_sample(f, sample[0], sample[1], sample[2])
    return registry.resolve(model_id, "model")


# ---------------------------------------------------------------------------------- reward-inference sample
#: Group of a model file that holds a seeded subset of its training data, so reward inference (eq. 6) works
#: on a fresh clone without the dataset (fbconstrain.inference.samples reads it).
SAMPLE_GROUP = "sample"


def write_sample(f: h5py.File, data: Transitions, max_rows: int, seed: int) -> int:
    """Store a seeded random subset of transitions (next_obs, action, next_physics) in a model file."""
    return _write_rows(f, {name: getattr(data, name) for name in SAMPLE_ARRAYS}, max_rows, seed)


SAMPLE_ARRAYS = ("next_obs", "action", "next_physics")


def _write_rows(f: h5py.File, arrays: Mapping[str, Any], max_rows: int, seed: int) -> int:
    """Write the same seeded subset of at most ``max_rows`` rows of each array into the sample group."""
    total = len(arrays["next_obs"])
    n = min(int(max_rows), total)
    idx = np.sort(np.random.default_rng(seed).choice(total, size=n, replace=False))
    g = f.require_group(SAMPLE_GROUP)
    for name, values in arrays.items():
        if name in g:
            del g[name]
        g.create_dataset(name, data=np.asarray(values)[idx], compression="gzip", compression_opts=4)
    return n


def read_sample(registry: Registry, model: Entry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(next_obs, action, next_physics) of the reward-inference sample stored in a model file."""
    with registry.open(model.id, "model") as f:
        if SAMPLE_GROUP not in f:
            raise RegistryError(f"model {model.id} has no stored sample and its dataset "
                                f"{', '.join(model.inputs) or '?'} is not in the registry")
        g = f[SAMPLE_GROUP]
        return g["next_obs"][()], g["action"][()], g["next_physics"][()]


# ---------------------------------------------------------------------------------------------- reading
@dataclass
class Checkpoint:
    """A whole training checkpoint, read into CPU tensors."""

    entry: Entry
    arch: dict[str, Any]
    state: dict[str, Any]
    generator_device: str
    metrics_columns: list[str]
    metrics_rows: list[list[float]]
    rng: dict[str, Any] = field(default_factory=dict)
    pending_metrics: np.ndarray | None = None  # (steps since the last metrics row, metrics) float32

    @property
    def step(self) -> int:
        return int(self.entry.meta.get("step", 0))

    def restore_global_rng(self) -> None:
        """Restore torch (CPU, CUDA) and numpy global RNG states as they were at save time."""
        if "torch_cpu" in self.rng:
            torch.set_rng_state(self.rng["torch_cpu"])
        if self.rng.get("torch_cuda") and torch.cuda.is_available():
            states = self.rng["torch_cuda"]
            if len(states) == torch.cuda.device_count():
                torch.cuda.set_rng_state_all(states)
        if self.rng.get("numpy"):
            _set_numpy_rng_state(self.rng["numpy"])


def newest_finished_model(registry: Registry, domain: str, method: str = "fb") -> Entry | None:
    """The default model of a domain and method: the newest *finished* one (:func:`is_finished`), or ``None``."""
    return registry.latest("model", domain, where=lambda e: model_method(e) == method and is_finished(e))


def unfinished_models(registry: Registry, domain: str, method: str = "fb") -> list[Entry]:
    """The domain's unfinished models of ``method``, oldest first (what a missing default can point to)."""
    return registry.list("model", domain, where=lambda e: model_method(e) == method and not is_finished(e))


def resume_hint(entries: list[Entry]) -> str:
    """``fb-… (step 629 of 30000); resume it with: fbc pretrain --resume fb-…``: the newest three of ``entries``
    (unfinished models, oldest first) and the command that continues the newest."""
    newest = entries[-1]
    listed = ", ".join(f"{e.id} ({training_progress(e)})" for e in entries[-3:])
    more = f" and {len(entries) - 3} older" if len(entries) > 3 else ""
    return f"{listed}{more}; resume it with: fbc pretrain --resume {newest.id}"


def _check_model_file(entry: Entry, f: h5py.File) -> dict[str, Any]:
    arch = entry.meta.get("arch")
    if not isinstance(arch, dict) or "model" not in f:
        raise RegistryError(f"{entry.id}: not an FB checkpoint (no architecture or weights)")
    return arch


def load_checkpoint(registry: Registry, ref: str) -> Checkpoint:
    """Read everything needed to resume training from checkpoint ``ref`` (an id or a path)."""
    entry = registry.resolve(ref, "model")
    try:
        with h5py.File(entry.path, "r") as f:
            arch = _check_model_file(entry, f)
            needed = ("target_forward", "target_backward", "optimizer", "rng", "metrics")
            missing = [k for k in needed if k not in f]
            if missing:
                raise RegistryError(f"{entry.id}: cannot resume, checkpoint lacks {', '.join(missing)}")
            state = {
                "model": _read_tensors(f["model"]),
                "target_forward": _read_tensors(f["target_forward"]),
                "target_backward": _read_tensors(f["target_backward"]),
                "optimizer": _read_optimizer(f["optimizer"]),
                "generator": torch.from_numpy(np.array(f["rng/generator"])),
                "ema": _read_tensors(f["ema"]) if "ema" in f else None,
                "conservative": ({"log_alpha": _read_tensors(f["conservative/weight"])["log_alpha"],
                                  "optimizer": _read_optimizer(f["conservative/optimizer"])}
                                 if "conservative" in f else None),
            }
            rng: dict[str, Any] = {"torch_cpu": torch.from_numpy(np.array(f["rng/torch_cpu"]))}
            if "torch_cuda" in f["rng"]:
                g = f["rng/torch_cuda"]
                rng["torch_cuda"] = [torch.from_numpy(np.array(g[k])) for k in sorted(g, key=int)]
            if "numpy" in f["rng"].attrs:
                rng["numpy"] = json.loads(f["rng"].attrs["numpy"])
            columns = json.loads(f["metrics"].attrs["columns"])
            rows = np.array(f["metrics/table"]).tolist()
            pending = np.array(f["metrics/pending"], dtype=np.float32) if "pending" in f["metrics"] else None
            gen_device = str(f["rng"].attrs.get("device", "cpu"))
    except OSError as exc:
        raise RegistryError(f"{entry.path}: cannot read checkpoint ({exc})") from None
    return Checkpoint(entry, arch, state, gen_device, columns, rows, rng, pending)


WEIGHTS = ("auto", "online", "ema")


def inference_weights(f: h5py.File, weights: str = "auto") -> str:
    """Which weight group inference reads: ``ema`` when the checkpoint has averaged weights (auto), else ``model``."""
    if weights not in WEIGHTS:
        raise RegistryError(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    if weights == "ema" and "ema" not in f:
        raise RegistryError(f"{f.filename}: no averaged (ema) weights in this checkpoint (trained with ema_tau = 0)")
    return "ema" if weights == "ema" or (weights == "auto" and "ema" in f) else "model"


def checkpoint_weights(registry: Registry, ref: str, weights: str = "auto") -> str:
    """``ema`` or ``online``: which weights :func:`load_model` reads from checkpoint ``ref``."""
    entry = registry.resolve(ref, "model")
    try:
        with h5py.File(entry.path, "r") as f:
            return "ema" if inference_weights(f, weights) == "ema" else "online"
    except OSError as exc:
        raise RegistryError(f"{entry.path}: cannot read checkpoint ({exc})") from None


def load_model(registry: Registry, ref: str, device: str | torch.device = "cpu",
               weights: str = "auto") -> tuple[FBModel, Entry]:
    """Load the inference FB model of checkpoint ``ref`` in eval mode on ``device``, with its registry entry.

    ``weights``: ``auto`` (the averaged copy when the run kept one, else the online weights), ``online`` or ``ema``.
    """
    entry = registry.resolve(ref, "model")
    try:
        with h5py.File(entry.path, "r") as f:
            arch = _check_model_file(entry, f)
            tensors = _read_tensors(f[inference_weights(f, weights)])
    except OSError as exc:
        raise RegistryError(f"{entry.path}: cannot read checkpoint ({exc})") from None
    model = FBModel.from_arch(arch)
    try:
        model.load_state_dict(tensors)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise RegistryError(f"{entry.id}: weights do not match the stored architecture ({first})") from None
    model.to(torch.device(device)).eval()
    return model, entry


def read_metrics(registry: Registry, ref: str) -> tuple[list[str], np.ndarray]:
    """The metrics table of a checkpoint: (column names, (rows, columns) array)."""
    entry = registry.resolve(ref, "model")
    with h5py.File(entry.path, "r") as f:
        if "metrics" not in f:
            return [], np.zeros((0, 0))
        return json.loads(f["metrics"].attrs["columns"]), np.array(f["metrics/table"])


def export_model(registry: Registry, ref: str, *, new_id: str | None = None, target: Registry | None = None,
                 sample_rows: int | None = None) -> Entry:
    """Write a slim copy of checkpoint ``ref`` for release: online (and averaged) weights, metrics, data sample.

    No target weights, optimiser or RNG state (about a quarter of the size; :func:`load_model` reads it,
    resuming does not). Same domain, spec, seed and inputs; ``meta.exported_from`` names the source.
    ``target`` is the registry to write into (default: the same one). ``sample_rows`` keeps a seeded subset
    of that many rows of the reward-inference sample (the quadruped's 50,000 rows of float64 physics
    would otherwise dominate a release; docs/pretraining.md).
    """
    if sample_rows is not None and sample_rows < 1:
        raise RegistryError(f"sample_rows must be ≥ 1, got {sample_rows}")
    entry = registry.resolve(ref, "model")
    out = target or registry
    meta = dict(entry.meta, exported_from=entry.id, slim=True)
    with h5py.File(entry.path, "r") as src:
        _check_model_file(entry, src)
        if sample_rows is not None:
            if SAMPLE_GROUP not in src:
                raise RegistryError(f"model {entry.id} has no stored sample to thin (sample_rows)")
            meta["sample_rows"] = min(int(sample_rows), len(src[SAMPLE_GROUP]["next_obs"]))
        with out.create("model", domain=entry.domain, spec=entry.spec, seed=entry.seed, inputs=entry.inputs,
                        meta=meta, id=new_id) as w:
            for group in ("model", "ema", "metrics"):
                if group in src:
                    src.copy(src[group], w.file, name=group)
            if SAMPLE_GROUP in src:
                if sample_rows is None:
                    src.copy(src[SAMPLE_GROUP], w.file, name=SAMPLE_GROUP)
                else:
                    _write_rows(w.file, {k: src[SAMPLE_GROUP][k] for k in SAMPLE_ARRAYS}, int(meta["sample_rows"]),
                                int(entry.seed or 0))
            w_id = w.id
    return out.resolve(w_id, "model")
