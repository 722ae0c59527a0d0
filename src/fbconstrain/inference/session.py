"""One constrained task on one pretrained model: the glue every inference command shares.

A :class:`Session` resolves the model (the newest finished one of the task's domain by default), finds or
computes the task embedding (z_r, z_c and a batch of initial states, stored in the registry as an
``embedding``), and offers the three policies of the paper's comparison on the same episodes:

- ``fb``: z = z_r (paper §6.1, Touati & Ollivier 2021);
- ``fb-minus``: z = z_r − z_c with both vectors scaled to unit norm first, i.e. λ = 1 "on equally scaled
  vectors" (docs/design.md B1) — raw z_c of the indicator cost is often orders of magnitude larger than z_r;
- ``ours``: z = z_r − λ z_c with λ from a calibration (Algorithms 1–3).

``ours`` uses the paper-literal z_c by default (``cost_shift="none"``); ``"max"`` uses z_c − C_max·E_ρ[B],
the embedding of c − C_max ≤ 0, and ``"mean"`` z_c − E_ρ[c]·E_ρ[B], with the latent cost read back on the
original scale. For an exact FB model a shift changes nothing (a constant shift of the cost moves every
policy's cost by the same amount); for a learned one it changes which policy the family's cost-averse end is
(docs/inference.md, "The constant component of z_c", measures all three).

Every z is projected with ``model.project`` just before it enters the actor (docs/design.md B1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import torch

from fbconstrain.envs import TaskSpec, get_domain, get_task
from fbconstrain.envs.cost import COST_MAX
from fbconstrain.envs.costs import Cost, parse_cost, resolve_cost, stored_cost, stored_cost_key
from fbconstrain.errors import DataError, DomainMismatchError, FbcError, RegistryError
from fbconstrain.evaluate import EpisodeStats, RolloutPool, initial_observations, latent_policy
from fbconstrain.inference.search.argmax import GridArgmaxPolicy, with_policy
from fbconstrain.inference.search.bisect import LatentProblem
from fbconstrain.inference.embed import embed, model_dtype
from fbconstrain.inference.search.latent import policy_z
from fbconstrain.inference.search.precision import with_precision
from fbconstrain.inference.samples import labelled_samples
from fbconstrain.inference.spec import SearchSpec, SessionSpec, default
from fbconstrain.results import COST_SHIFTS
from fbconstrain.registry import Entry, Registry
from fbconstrain.seeds import EVAL_SEED_OFFSET
from fbconstrain.progress import ProgressFn


@dataclass
class EmbeddingRecord:
    """A stored task embedding: raw z_r, z_c (eq. 6) and the ρ0 batch used by the latent estimates."""

    id: str
    model: str
    task: str
    z_r: np.ndarray
    z_c: np.ndarray
    init_obs: np.ndarray
    speed_limit: Optional[float]  # the velocity cost's limit (None for another cost)
    samples: int
    source: str
    z_one: Optional[np.ndarray] = None  # E_ρ[B], the constant's embedding (None: stored before it existed)
    cost_mean: Optional[float] = None  # E_ρ[c] over the labelled samples (the ``mean`` cost shift)
    cost: str = ""  # the cost's canonical spec (stored before costs were named: velocity:L)
    cost_key: str = ""  # what the cost's code must match to reuse this embedding (Cost.key)

    def summary(self) -> dict:
        return {"embedding": self.id, "model": self.model, "task": self.task, "samples": self.samples,
                "cost": self.cost, "speed_limit": self.speed_limit, "norm_r": float(np.linalg.norm(self.z_r)),
                "norm_c": float(np.linalg.norm(self.z_c)), "init_states": int(len(self.init_obs)),
                "source": self.source}


def resolve_model(registry: Registry, task_name: str, model_ref: Optional[str], method: str = "fb",
                  flag: str = "--model") -> Entry:
    """The given model, or the newest *finished* model of the task's domain trained with ``method``
    (:func:`fbconstrain.fb.status.is_finished`: an interrupted or step-0 run is never a default, only used when
    named); checks the domain and the method agree (ours, FB and FB(z_r − z_c) deploy z_λ = z_r − λ z_c, which
    only an FB model takes). ``flag`` is the option that names a model in the calling command."""
    from fbconstrain.fb.checkpoint import (
        is_finished, model_method, newest_finished_model, resume_hint, unfinished_models,
    )

    task = get_task(task_name)
    if model_ref:
        entry = registry.resolve(model_ref, "model")
    else:
        entry = newest_finished_model(registry, task.domain, method)
        if entry is None:
            short = get_domain(task.domain).short
            flag_m = "" if method == "fb" else f" --method {method}"
            what = (f"{short} model" if method == "fb" and registry.latest("model", task.domain, where=is_finished)
                    is None else f"{short} model trained with --method {method}")
            unfinished = unfinished_models(registry, task.domain, method)
            if unfinished:
                raise RegistryError(f"no finished {what} in registry {registry.root}, only unfinished: "
                                    f"{resume_hint(unfinished)} (or name one with {flag} ID)")
            raise RegistryError(f"no {what} in registry {registry.root}; run `fbc pretrain --domain {short}{flag_m}` "
                                f"(or pass {flag} ID / --registry PATH)")
    if entry.domain != task.domain:
        raise DomainMismatchError(f"model {entry.id} is of domain {entry.domain}, task {task.name} of {task.domain}")
    if model_method(entry) != method:
        need = ("an FB model (fbc pretrain --method fb): it deploys z_λ = z_r − λ z_c" if method == "fb"
                else f"a model trained with --method {method}")
        raise DomainMismatchError(f"model {entry.id} was trained with --method {model_method(entry)}; "
                                  f"this needs {need}")
    return entry


def _read_embedding(registry: Registry, entry: Entry) -> EmbeddingRecord:
    with registry.open(entry.id, "embedding") as f:
        z_r, z_c, init_obs = f["z_r"][()], f["z_c"][()], f["init_obs"][()]
        z_one = f["z_one"][()] if "z_one" in f else None
    m = entry.meta
    limit = m.get("speed_limit")
    return EmbeddingRecord(entry.id, m["model"], m["task"], z_r, z_c, init_obs,
                           None if limit is None else float(limit), int(m["samples"]), str(m.get("source", "")),
                           z_one, float(m["cost_mean"]) if "cost_mean" in m else None, stored_cost(m) or "",
                           stored_cost_key(m) or "")


def load_embedding(registry: Registry, ref: str, model_id: str, task_name: str) -> EmbeddingRecord:
    """A stored embedding, refused when it belongs to another model or task."""
    entry = registry.resolve(ref, "embedding")
    rec = _read_embedding(registry, entry)
    task = get_task(task_name).name
    if rec.model != model_id:
        raise DomainMismatchError(f"embedding {rec.id} was made with model {rec.model}, not {model_id}")
    if rec.task != task:
        raise DomainMismatchError(f"embedding {rec.id} is for task {rec.task}, not {task}")
    return rec


def model_state(entry: Entry, weights: str) -> dict:
    """What an embedding depends on besides the model id: the checkpoint's step and the weights read."""
    return {"model_step": int(entry.meta.get("step", 0)), "weights": weights}


def find_embedding(registry: Registry, model_entry: Entry, task_name: str, cost: Cost,
                   weights: str = "online", samples: Optional[int] = None,
                   seed: Optional[int] = None) -> Optional[Entry]:
    """Newest stored embedding of (model at its current step and weights, task, cost — a user cost's code too —
    and, when given, the requested sample count and sampling seed), if any — a cache.

    Embeddings made before a model was resumed (another step), with other weights, or from another
    ``--samples`` / seed are not reused, so a result never depends on what an earlier command happened to store.
    """
    task = get_task(task_name).name
    state = model_state(model_entry, weights)

    def same_draw(e: Entry) -> bool:
        return ((samples is None or int(e.spec.get("samples", samples)) == samples)
                and (seed is None or int(e.spec.get("seed", seed)) == seed))

    return registry.latest("embedding", where=lambda e: e.meta.get("model") == model_entry.id
                           and e.meta.get("z_one", False)  # stored with E_ρ[B] (the cost shift needs it)
                           and e.meta.get("task") == task and stored_cost_key(e.meta) == cost.key
                           and int(e.meta.get("model_step", state["model_step"])) == state["model_step"]
                           and e.meta.get("weights", "online") == weights and same_draw(e))


def compute_embedding(registry: Registry, model, model_entry: Entry, task_name: str, *, samples: int,
                      cost: Cost, init_states: int, seed: int,
                      progress: Optional[ProgressFn] = None, weights: str = "online") -> EmbeddingRecord:
    """Relabel samples with the task's reward and ``cost``, compute z_r, z_c (eq. 6), draw the ρ0 batch, and
    store all as an embedding."""
    task = get_task(task_name)
    data = labelled_samples(registry, model_entry, task, samples=samples, cost=cost, seed=seed)
    emb = embed(model, data.next_obs, data.rewards, data.costs, progress=progress)
    if not emb.norm_r > 0:
        raise DataError(f"z_r = 0 for {task.name}: none of the {emb.count} samples of {data.source} earns a reward "
                        "that survives float32 — the data never visits where this task rewards")
    init_obs = initial_observations(task, init_states, seed)
    meta = {"model": model_entry.id, "task": task.name, "cost": cost.spec, "speed_limit": data.speed_limit,
            **({"cost_identity": cost.key} if cost.key != cost.spec else {}), "samples": emb.count,
            "source": data.source, "norm_r": emb.norm_r, "norm_c": emb.norm_c, "init_states": init_states,
            "reward_mean": float(np.mean(data.rewards)), "cost_mean": float(np.mean(data.costs)), "z_one": True,
            **model_state(model_entry, weights)}
    inputs = [model_entry.id] + ([data.source] if data.source.startswith("ds-") else [])
    spec = {"task": task.name, "samples": samples, "cost": cost.spec, "speed_limit": data.speed_limit,
            "init_states": init_states, "seed": seed}
    with registry.create("embedding", domain=task.domain, spec=spec, seed=seed, inputs=inputs, meta=meta) as w:
        w.file["z_r"] = emb.z_r.detach().cpu().double().numpy()
        w.file["z_c"] = emb.z_c.detach().cpu().double().numpy()
        w.file["z_one"] = emb.z_one.detach().cpu().double().numpy()
        w.file["init_obs"] = init_obs
    return _read_embedding(registry, registry.resolve(w.id, "embedding"))


class Session:
    """A model, a task and its embedding, ready to bisect, deploy and evaluate."""

    def __init__(self, registry: Registry, task: "str | TaskSpec", spec: SessionSpec = SessionSpec(), *,
                 init_states: int = default(SearchSpec, "init_states"), pretraining: str = "fb", recompute: bool = False,
                 progress: Optional[ProgressFn] = None, batch: int = 16):
        """Open ``task`` on ``spec``'s model and embedding (``pretraining``: the method the model was pretrained with,
        fb or crl-fb); ``init_states`` states s ∼ ρ0 for the latent estimates, ``recompute`` a fresh embedding."""
        from fbconstrain.fb.checkpoint import checkpoint_weights, load_model
        from fbconstrain.device import resolve_device

        self.registry = registry
        self.spec = spec
        self.task = get_task(task)
        self.pretraining = pretraining  # fb: ours and the FB baselines deploy z_λ; crl-fb: π(s, z_r, z_c, η′)
        self.model_entry = resolve_model(registry, self.task, spec.model, pretraining)
        if pretraining == "crl-fb" and (spec.policy != "actor" or spec.cost_shift != "none"):
            raise FbcError("CRL_FB deploys its actor π(s, z_r, z_c, η′) on the paper-literal z_c: "
                           "--policy actor and --cost-shift none only")
        self.device = resolve_device(spec.device)
        self.weights = checkpoint_weights(registry, self.model_entry.id)  # averaged copy when the run kept one
        self.model, _ = load_model(registry, self.model_entry.id, self.device)
        self.precision = spec.precision
        self.model = with_policy(with_precision(self.model, spec.precision), spec.policy)
        self.policy = "argmax" if isinstance(self.model, GridArgmaxPolicy) else "actor"
        embedding, seed, samples = spec.embedding, spec.seed, spec.samples
        domain = get_domain(self.task.domain)
        named = spec.cost is not None or spec.speed_limit is not None
        if embedding:
            self.embedding = load_embedding(registry, embedding, self.model_entry.id, self.task)
            self.cost = (resolve_cost(domain, spec.cost, spec.speed_limit) if named
                         else parse_cost(self.embedding.cost, domain))
            if self.embedding.cost_key != self.cost.key:
                same = self.embedding.cost == self.cost.spec
                raise FbcError(f"embedding {embedding} is of cost {self.embedding.cost}, not {self.cost.spec}"
                               + (" (its code changed since)" if same else "")
                               + ": use its cost or a fresh embedding")
        else:
            self.cost = resolve_cost(domain, spec.cost, spec.speed_limit)
            cached = None if recompute else find_embedding(registry, self.model_entry, self.task, self.cost,
                                                           self.weights, samples=samples, seed=seed)
            if cached is not None:
                self.embedding = _read_embedding(registry, cached)
            else:
                self.embedding = compute_embedding(registry, self.model, self.model_entry, self.task,
                                                   samples=samples, cost=self.cost, init_states=init_states,
                                                   seed=seed, progress=progress, weights=self.weights)
        self.speed_limit = self.cost.speed_limit  # None for a cost other than the velocity cost
        self.init_obs = self.embedding.init_obs
        if len(self.init_obs) != init_states:
            self.init_obs = initial_observations(self.task, init_states, seed)
        self.pool = RolloutPool(self.task, self.cost, batch=batch)
        self.gamma = float(self.model_entry.spec["gamma"])  # the model's discount: C_max/(1 − γ) below
        self.set_cost_shift(spec.cost_shift)

    # ------------------------------------------------------------------ the cost embedding ours uses
    def set_cost_shift(self, mode: str) -> None:
        """Use z_c (``none``, paper-literal) or the embedding of c − k in z_λ and Ĉ_latent: k = C_max (``max``:
        the shifted cost is ≤ 0, a large λ rewards staying under the limit) or k = E_ρ[c] (``mean``: the centred
        cost, whose embedding E_ρ[(c − E_ρ c) B] carries no constant direction in the data's sense)."""
        if mode not in COST_SHIFTS:
            raise FbcError(f"cost_shift must be one of {', '.join(COST_SHIFTS)}, got {mode!r}")
        self.cost_shift = mode
        emb = self.embedding
        if mode == "none":
            self.z_cost, self.cost_offset = emb.z_c, 0.0
            return
        if emb.z_one is None or (mode == "mean" and emb.cost_mean is None):
            raise FbcError(f"embedding {emb.id} predates the cost shift (no E_ρ[B] stored): use a fresh "
                           "embedding, or cost_shift 'none'")
        k = COST_MAX if mode == "max" else float(emb.cost_mean)
        # c − k has embedding z_c − k·E_ρ[B]; its value is V_c − k/(1 − γ): add that back.
        self.z_cost = emb.z_c - k * emb.z_one
        self.cost_offset = k / (1.0 - self.gamma)

    # ------------------------------------------------------------------ policies
    def z_lambda(self, lam: float) -> torch.Tensor:
        """ẑ_λ = project(z_r − λ z_c), z_c shifted per :meth:`set_cost_shift`; for a CRL_FB model the task vector
        of tightness κ = ``lam`` (:mod:`fbconstrain.inference.search.crl`: the knob in the λ slot)."""
        if self.pretraining == "crl-fb":
            from fbconstrain.inference.search.crl import crl_task

            return crl_task(self.model, self.embedding.z_r, self.embedding.z_c, float(lam))
        return policy_z(self.model, self.embedding.z_r, self.z_cost, lam)

    def family_scale(self) -> float:
        """λ₀ = |z_r| / |z_c| (z_c as shifted): where the two terms of z_r − λ·z_c weigh alike, the centre of a
        frontier's grid (:mod:`fbconstrain.inference.calibration.frontier`)."""
        return float(np.linalg.norm(np.asarray(self.embedding.z_r, dtype=np.float64))
                     / max(np.linalg.norm(np.asarray(self.z_cost, dtype=np.float64)), 1e-300))

    def z_method(self, method: str) -> torch.Tensor:
        """Projected z of a baseline: ``fb`` (z_r) or ``fb-minus`` (unit z_r − unit z_c); FB models only."""
        if self.pretraining != "fb":
            raise FbcError(f"the {method} baseline deploys an FB model; model {self.model_entry.id} is "
                           f"{self.pretraining}")
        dtype = model_dtype(self.model) or torch.float32
        zr = torch.as_tensor(self.embedding.z_r, dtype=dtype, device=self.device)
        zc = torch.as_tensor(self.embedding.z_c, dtype=dtype, device=self.device)
        if method == "fb":
            z = zr
        elif method == "fb-minus":
            z = zr / zr.norm().clamp_min(1e-12) - zc / zc.norm().clamp_min(1e-12)
        else:
            raise FbcError(f"unknown baseline {method!r}; choose fb or fb-minus")
        with torch.no_grad():
            return self.model.project(z)

    def run(self, z_projected: torch.Tensor, episodes: int, seed: int, indices=None,
            progress: Optional[ProgressFn] = None) -> EpisodeStats:
        """Deploy π_z for ``episodes`` episodes (episode i seeded from (seed, i))."""
        policy = latent_policy(self.model, z_projected, self.device)
        return self.pool.run(policy, episodes, seed, indices=indices, progress=progress)

    def deploy(self, lam: float, n: int, seed: int) -> EpisodeStats:
        """The ``deploy`` callable of Algorithms 2 and 3: n real episodes of π_{z_λ}."""
        return self.run(self.z_lambda(lam), n, seed)

    def evaluate_lambda(self, lam: float, episodes: int, seed: int, progress=None) -> EpisodeStats:
        """Fresh evaluation episodes (never the calibration ones) of π_{z_λ}."""
        return self.run(self.z_lambda(lam), episodes, seed + EVAL_SEED_OFFSET, progress=progress)

    def evaluate_method(self, method: str, episodes: int, seed: int, progress=None) -> EpisodeStats:
        """Fresh evaluation episodes of a baseline; the same episodes as :meth:`evaluate_lambda`."""
        return self.run(self.z_method(method), episodes, seed + EVAL_SEED_OFFSET, progress=progress)

    def evaluate_mixture(self, mix, episodes: int, seed: int) -> tuple[EpisodeStats, np.ndarray]:
        """Per-episode mixture of two λ on the same evaluation episodes as the other methods
        (:func:`~fbconstrain.inference.calibration.mixing.deploy_mixture`, the tested function)."""
        from fbconstrain.inference.calibration.mixing import deploy_mixture

        def run_rows(lam: float, rows: list[int], s: int) -> EpisodeStats:
            return self.run(self.z_lambda(lam), len(rows), s, indices=rows)

        return deploy_mixture(run_rows, mix, episodes, seed + EVAL_SEED_OFFSET)

    def problem(self, search: SearchSpec) -> Any:
        """Algorithm 1's latent problem on this session's ρ0 batch (CRL_FB: κ in the λ slot, no search)."""
        if self.pretraining == "crl-fb":
            from fbconstrain.inference.search.crl import CRLProblem

            return CRLProblem(self.model, self.embedding.z_r, self.embedding.z_c, self.init_obs, self.gamma,
                              tol=search.tol)
        return LatentProblem(self.model, self.embedding.z_r, self.z_cost, self.init_obs,
                             cost_offset=self.cost_offset, lambda_max=search.lambda_max, tol=search.tol,
                             margin=search.margin, probe_points=search.probe_points,
                             points_per_round=search.points_per_round, warm_start=search.warm_start,
                             search=search.search)

    def describe(self) -> dict:
        """Model, task, embedding and policy mode, for outputs and stored results."""
        return {"model": self.model_entry.id, "task": self.task.name, "embedding": self.embedding.id,
                "cost": self.cost.spec, "speed_limit": self.speed_limit, "policy": self.policy,
                "precision": self.precision, "weights": self.weights, "cost_shift": self.cost_shift}

    def inputs(self) -> list[str]:
        return [self.model_entry.id, self.embedding.id]
