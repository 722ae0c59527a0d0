"""One FB pretraining update (docs/design.md B2): measure loss + orthonormality on F and B, actor loss, Polyak targets.

What one :meth:`FBAgent.update` computes, and how it avoids redundant work:

1. B(s') once, with gradient: it feeds the measure M = F·B(s')ᵀ, the orthonormality term, and (detached,
   shifted by one row) the B-half of the training z's.
2. The actor once, on (s', z): its smoothed action a' = π(s', z) + clipped noise is, detached, the target
   action of M̄, and, with gradient, the action of the actor loss. The actor objective is an expectation
   over dataset states, and s' rows are dataset states as much as s rows, so this shares one forward pass.
3. Targets (no gradient): F̄(s', a', z) of both heads in one fused pass, B̄(s'), M̄ = min over heads.
4. F(s, a, z) of both heads in one fused pass → measure loss (per head, summed).
5. F(s', a_π, z) with *detached* F weights → actor loss −min_k F_kᵀz: the gradient reaches the actor
   through a_π, and F gets none (F is trained by the measure loss only; no F weight gradients are even
   computed, unlike a separate backward through F).
6. One backward of (measure + ortho_coef·orthonormality + actor loss), elementwise gradient clamp (as in
   public FB code), one fused Adam step over the two parameter groups (their rates scaled by
   :func:`lr_scale` when the run has ``lr_decay``), Polyak τ on F̄ and B̄ in one ``_foreach_lerp_``.

CRL_FB (``spec.method == "crl-fb"``, paper §4.1) is the same update with another conditioning strategy
(:mod:`fbconstrain.fb.conditioning`): z becomes the task vector [z_r, z_c, η], step 5's actor loss becomes
eq. 10's Lagrangian, and the multiplier network λ(t) gets its own loss and Adam group (``lambda_lr``).

Target networks: F and B only, as in the public FB code of Jeen et al. (2024); the actor has none (the target
action comes from the online actor with smoothing noise). The actor loss uses F before this step's Adam
update (a simultaneous update); public code steps F first and then re-runs F for the actor.

Averaged inference weights (``ema_tau`` > 0): after each step a copy of F, B and the actor moves towards the
online weights, θ̂ ← (1 − τ_ema)·θ̂ + τ_ema·θ (the Polyak rule of the targets, with a much longer horizon
1/τ_ema). Training never reads it; inference uses it. At small batch the deterministic policy of a fixed
z can flip between reaching and missing a goal from one checkpoint to the next (docs/results.md, "Zero-shot
returns and the checkpoint swing"); averaging over ≈ 1/τ_ema steps (Polyak & Juditsky 1992) is the standard
remedy for such SGD noise. Every preset leaves it off (docs/pretraining.md, "Averaged inference weights").

Randomness (batch indices, z draws, smoothing noise) all comes from one ``torch.Generator`` on the device,
drawn outside the loss function, so the loss is a pure function (``torch.compile``-able) and a run resumes
exactly from the generator state. Nothing here syncs with the host.
"""

from __future__ import annotations

import contextlib
import copy
import math
from dataclasses import dataclass
from typing import Any, Iterator

import torch

from fbconstrain.device import resolve_precision
from fbconstrain.fb import losses as L
from fbconstrain.fb.conditioning import conditioning_for
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.spec import PretrainSpec

#: Metric columns of every run; a CRL_FB run appends its strategy's (``FBAgent.metric_names``).
METRIC_NAMES = ("fb_loss", "fb_offdiag", "fb_diag", "ortho_loss", "actor_loss", "q_mean")


@dataclass
class Batch:
    """One training batch on the device."""

    obs: torch.Tensor  # (N, obs_dim)
    action: torch.Tensor  # (N, act_dim)
    next_obs: torch.Tensor  # (N, obs_dim)
    discount: torch.Tensor  # (N,)


class DeviceData:
    """All transitions packed into one (rows, 2·obs + act + 1) tensor on the device; batches are one gather."""

    def __init__(self, obs: Any, action: Any, next_obs: Any, discount: Any, device: torch.device):
        parts = [torch.as_tensor(x, dtype=torch.float32) for x in (obs, action, next_obs)]
        disc = torch.as_tensor(discount, dtype=torch.float32).reshape(-1, 1)
        self.obs_dim = int(parts[0].shape[1])
        self.act_dim = int(parts[1].shape[1])
        self.packed = torch.cat([*parts, disc], dim=1).to(device).contiguous()
        self.rows = int(self.packed.shape[0])
        self.device = device

    @classmethod
    def from_transitions(cls, t: Any, device: torch.device) -> "DeviceData":
        """From a :class:`fbconstrain.data.dataset.Transitions` (numpy arrays), copied to the device once."""
        return cls(t.obs, t.action, t.next_obs, t.discount, device)

    def batch(self, idx: torch.Tensor) -> Batch:
        rows = self.packed.index_select(0, idx)
        o, a = self.obs_dim, self.act_dim
        return Batch(rows[:, :o], rows[:, o : o + a], rows[:, o + a : 2 * o + a], rows[:, 2 * o + a])


def _adam(groups: list[dict[str, Any]]) -> torch.optim.Adam:
    """Adam over all parameter groups at once: fused kernel where this torch has one for the device."""
    for kwargs in ({"fused": True}, {"foreach": True}, {}):
        try:  # fresh group dicts each try: a failed constructor may have filled in its defaults
            return torch.optim.Adam([dict(g) for g in groups], **kwargs)
        except (RuntimeError, TypeError, ValueError):
            continue
    raise RuntimeError("no Adam implementation available")  # pragma: no cover


def lr_scale(step: int, steps: int, decay: float) -> float:
    """Learning-rate factor of update ``step`` (0-based) of ``steps``: 1, then a cosine to 0 over the last ``decay``·steps.

    Annealing the step size at the end is the standard way to make the final iterate a low-noise one
    (Loshchilov & Hutter 2017's cosine); it depends on the step alone, so a resumed run follows it exactly.
    """
    span = decay * steps
    start = steps - span
    if span <= 0 or step < start:
        return 1.0
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - start) / span)))


class FBAgent:
    """An FB model with its target networks, optimiser and random generator: everything a training step needs."""

    def __init__(self, model: FBModel, spec: PretrainSpec, device: torch.device | str = "cpu"):
        self.device = torch.device(device)
        self.spec = spec
        self.model = model.to(self.device)
        self.model.train()
        self.target_forward = copy.deepcopy(self.model.forward_net).requires_grad_(False)
        self.target_backward = copy.deepcopy(self.model.backward_net).requires_grad_(False)
        fb_params = list(self.model.forward_net.parameters()) + list(self.model.backward_net.parameters())
        actor_params = list(self.model.actor.parameters())
        groups = [{"params": fb_params, "lr": spec.lr}, {"params": actor_params, "lr": spec.actor_lr}]
        self._base_lrs: tuple[float, ...] = (spec.lr, spec.actor_lr)
        self.params = fb_params + actor_params
        if self.model.multiplier is not None:  # CRL_FB's λ network: a third group
            lam_params = list(self.model.multiplier.parameters())
            groups.append({"params": lam_params, "lr": spec.lambda_lr})
            self._base_lrs += (spec.lambda_lr,)
            self.params += lam_params
        self.params_all = list(self.model.parameters())  # in the order of the EMA copy's parameters
        self.optimizer = _adam(groups)
        self._polyak_online = list(self.model.forward_net.parameters()) + list(self.model.backward_net.parameters())
        self._polyak_target = list(self.target_forward.parameters()) + list(self.target_backward.parameters())
        self.ema: FBModel | None = None
        self._ema_params: list[torch.Tensor] = []
        if spec.ema_tau > 0:
            self.ema = copy.deepcopy(self.model).requires_grad_(False).eval()
            self._ema_params = list(self.ema.parameters())  # load_state_dict copies in place: stays valid
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(int(spec.seed))
        self._k = L.mix_count(spec.batch_size, spec.z_mix_ratio)
        if (spec.method == "crl-fb") != (self.model.multiplier is not None):
            raise ValueError(f"spec method {spec.method!r} does not match the model's ({self.model.method!r})")
        self.conditioning = conditioning_for(spec.method, self.model.d, self._k, spec.gamma, self.device)
        self.metric_names: tuple[str, ...] = METRIC_NAMES + self.conditioning.metric_names
        self._autocast = resolve_precision(spec.precision, self.device) == "bf16"  # ``auto`` as train() stores it
        self._loss_fn = self._losses
        if spec.compile:
            self._loss_fn = torch.compile(self._losses, dynamic=False)

    # ------------------------------------------------------------------ randomness (outside the loss)
    def sample_indices(self, rows: int) -> torch.Tensor:
        """Batch row indices, uniform with replacement, drawn on the device."""
        return torch.randint(0, rows, (self.spec.batch_size,), generator=self.generator, device=self.device)

    def _noise(self, n: int) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """The smoothing noise ε (n, act_dim) and the conditioning's draws (drawn first: FB's stream is z, then ε)."""
        draws = self.conditioning.draw(self.generator, n)
        eps = torch.randn((n, self.model.act_dim), generator=self.generator, device=self.device)
        return eps, draws

    # ------------------------------------------------------------------ the loss (pure function of its inputs)
    def _cast(self) -> contextlib.AbstractContextManager:
        if self._autocast:
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _losses(
        self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor, discount: torch.Tensor,
        eps: torch.Tensor, *draws: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Total loss and the metric vector (``metric_names``) of one batch; see the module docstring, steps 1–5.

        ``z`` below is the conditioning's task vector: FB's z, or CRL_FB's [z_r, z_c, η].
        """
        s = self.spec
        m = self.model
        with self._cast():
            b_next = m.backward_net(next_obs).float()  # (N, d), norm √d, with gradient   [1]
            z = self.conditioning.task(b_next, draws)  # (N, task_dim), no gradient          [1]
            a_pi = L.smoothed_action(m.actor(next_obs, z).float(), eps, s.policy_noise, s.noise_clip)  # [2]
            with torch.no_grad():  # [3]
                f_tgt = self.target_forward(next_obs, a_pi.detach(), z).float()  # (K, N, d)
                b_tgt = self.target_backward(next_obs).float()
            f_sa = m.forward_net(obs, action, z).float()  # (K, N, d)                           [4]
            f_pi = m.forward_net(next_obs, a_pi, z, detach_params=True).float()  # (K, N, d)    [5]
        m_tgt = L.target_measure(f_tgt, b_tgt)  # (N, N) min over heads, fp32
        meas = torch.matmul(f_sa, b_next.T)  # (K, N, N), fp32
        fb_off, fb_diag = L.measure_loss(meas, m_tgt, s.gamma * discount)
        or_off, or_diag = L.orthonormality_loss(b_next)
        terms = self.conditioning.actor_terms(m, f_pi, z)
        fb = fb_off + fb_diag
        ortho = or_off + or_diag
        total = fb + s.ortho_coef * ortho + terms.actor_loss
        if terms.extra_loss is not None:
            total = total + terms.extra_loss
        metrics = torch.stack([fb, fb_off, fb_diag, ortho, terms.actor_loss, terms.q.mean(), *terms.metrics]).detach()
        return total, metrics

    # ------------------------------------------------------------------ one step
    @contextlib.contextmanager
    def _matmul_precision(self) -> Iterator[None]:
        """``tf32``: let fp32 matmuls use TF32 for this step (restored afterwards; the setting is process-global)."""
        if self.spec.precision != "tf32":
            yield
            return
        before = torch.get_float32_matmul_precision()
        torch.set_float32_matmul_precision("high")
        try:
            yield
        finally:
            torch.set_float32_matmul_precision(before)

    def update(self, batch: Batch) -> torch.Tensor:
        """One gradient step on ``batch`` (step 6 of the module docstring); returns the metric vector on device."""
        eps, draws = self._noise(batch.obs.shape[0])
        with self._matmul_precision():
            total, metrics = self._loss_fn(batch.obs, batch.action, batch.next_obs, batch.discount, eps, *draws)
            self.optimizer.zero_grad(set_to_none=True)
            total.backward()
        if self.spec.grad_clip > 0:
            torch.nn.utils.clip_grad_value_(self.params, self.spec.grad_clip, foreach=True)
        self.optimizer.step()
        L.polyak_(self._polyak_target, self._polyak_online, self.spec.tau)
        if self.ema is not None:
            L.polyak_(self._ema_params, self.params_all, self.spec.ema_tau)
        return metrics

    def step(self, data: DeviceData) -> torch.Tensor:
        """Sample a batch on the device and update (the training loop's body)."""
        return self.update(data.batch(self.sample_indices(data.rows)))

    def set_lr_scale(self, scale: float) -> None:
        """Multiply every group's base learning rate by ``scale`` for the next updates (a host float: no sync)."""
        for group, base in zip(self.optimizer.param_groups, self._base_lrs):
            group["lr"] = base * scale

    # ------------------------------------------------------------------ state for checkpoints
    def state(self) -> dict[str, Any]:
        """Weights, target weights, averaged weights (if any), optimiser and generator state (CPU byte tensor)."""
        out = {
            "model": self.model.state_dict(),
            "target_forward": self.target_forward.state_dict(),
            "target_backward": self.target_backward.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
        }
        if self.ema is not None:
            out["ema"] = self.ema.state_dict()
        return out

    def load_state(self, state: dict[str, Any], *, restore_generator: bool = True) -> None:
        """Restore :meth:`state` (tensors may be on any device)."""
        self.model.load_state_dict(state["model"])
        self.target_forward.load_state_dict(state["target_forward"])
        self.target_backward.load_state_dict(state["target_backward"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.ema is not None:  # a run that had no average yet starts it from the restored weights
            self.ema.load_state_dict(state["ema"] if state.get("ema") is not None else state["model"])
        if restore_generator and state.get("generator") is not None:
            self.generator.set_state(state["generator"].cpu())

    def weights_finite(self) -> bool:
        """True when every online and target weight is finite (checked before each checkpoint)."""
        tensors = self.params + self._polyak_target + self._ema_params
        flags = torch.stack([torch.isfinite(t).all() for t in tensors])
        return bool(flags.all().item())
