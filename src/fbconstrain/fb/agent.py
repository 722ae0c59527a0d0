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
from typing import Any, Iterator, Optional

import torch

from fbconstrain.device import resolve_precision
from fbconstrain.fb import losses as L
from fbconstrain.fb.conditioning import conditioning_for
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.spec import PretrainSpec

#: Metric columns of every run; a CRL_FB run appends its strategy's (``FBAgent.metric_names``).
METRIC_NAMES = ("fb_loss", "fb_offdiag", "fb_diag", "ortho_loss", "actor_loss", "q_mean")
#: Conservative FB's extra columns: the penalty (before its weight) and the weight α.
CONSERVATIVE_METRICS = ("conservative_penalty", "alpha")


@dataclass
class Batch:
    """One training batch on the device."""

    obs: torch.Tensor  # (N, obs_dim)
    action: torch.Tensor  # (N, act_dim)
    next_obs: torch.Tensor  # (N, obs_dim)
    discount: torch.Tensor  # (N,)
    speed: Optional[torch.Tensor] = None  # (N,) speed of s' over the domain's default limit (CRL_FB's family z_c)


class DeviceData:
    """All transitions packed into one (rows, 2·obs + act + 1 [+ 1]) tensor on the device; batches are one gather.

    ``speed`` (optional): each next state's speed over the domain's default limit, the one column CRL_FB's
    family z_c needs (:mod:`fbconstrain.fb.conditioning`); FB's packing is unchanged without it.
    """

    def __init__(self, obs: Any, action: Any, next_obs: Any, discount: Any, device: torch.device,
                 speed: Any = None):
        parts = [torch.as_tensor(x, dtype=torch.float32) for x in (obs, action, next_obs)]
        cols = [torch.as_tensor(discount, dtype=torch.float32).reshape(-1, 1)]
        if speed is not None:
            cols.append(torch.as_tensor(speed, dtype=torch.float32).reshape(-1, 1))
        self.obs_dim = int(parts[0].shape[1])
        self.act_dim = int(parts[1].shape[1])
        self.has_speed = speed is not None
        self.packed = torch.cat([*parts, *cols], dim=1).to(device).contiguous()
        self.rows = int(self.packed.shape[0])
        self.device = device

    @classmethod
    def from_transitions(cls, t: Any, device: torch.device, speed: Any = None) -> "DeviceData":
        """From a :class:`fbconstrain.data.dataset.Transitions` (numpy arrays), copied to the device once."""
        return cls(t.obs, t.action, t.next_obs, t.discount, device, speed)

    def batch(self, idx: torch.Tensor) -> Batch:
        rows = self.packed.index_select(0, idx)
        o, a = self.obs_dim, self.act_dim
        end = 2 * o + a
        return Batch(rows[:, :o], rows[:, o : o + a], rows[:, o + a : end], rows[:, end],
                     rows[:, end + 1] if self.has_speed else None)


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
        self.conditioning = conditioning_for(spec, self.model.d, self._k, self.device)
        self.metric_names: tuple[str, ...] = METRIC_NAMES + self.conditioning.metric_names
        self.penalty: str | None = None if spec.conservative == "off" else spec.conservative
        if self.penalty is not None:  # conservative FB: the penalty's samples and its weight α (log-parameterised)
            self._ood, self._act = spec.conservative_split()
            self.log_alpha = torch.zeros(1, device=self.device, requires_grad=True)
            self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=spec.lr)  # the critic's rate, as the reference
            self.metric_names += CONSERVATIVE_METRICS
        self._autocast = resolve_precision(spec.precision, self.device) == "bf16"  # ``auto`` as train() stores it
        self._loss_fn = self._losses
        if spec.compile:
            self._loss_fn = torch.compile(self._losses, dynamic=False)

    # ------------------------------------------------------------------ randomness (outside the loss)
    def sample_indices(self, rows: int) -> torch.Tensor:
        """Batch row indices, uniform with replacement, drawn on the device."""
        return torch.randint(0, rows, (self.spec.batch_size,), generator=self.generator, device=self.device)

    def _noise(self, n: int) -> tuple[torch.Tensor, tuple[torch.Tensor, ...], tuple[torch.Tensor, ...]]:
        """The smoothing noise ε (n, act_dim), the conditioning's draws (drawn first: FB's stream is z, then ε) and
        the conservative penalty's (after ε: uniform actions, the actor's noise at s and at s'; none when off)."""
        draws = self.conditioning.draw(self.generator, n)
        eps = torch.randn((n, self.model.act_dim), generator=self.generator, device=self.device)
        if self.penalty is None:
            return eps, draws, ()
        a = self.model.act_dim
        g, dev = self.generator, self.device
        ood = torch.rand((self._ood * n, a), generator=g, device=dev) * 2.0 - 1.0
        noise = torch.randn((2, self._act * n, a), generator=g, device=dev)
        return eps, draws, (ood, noise)

    # ------------------------------------------------------------------ the loss (pure function of its inputs)
    def _cast(self) -> contextlib.AbstractContextManager:
        if self._autocast:
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _losses(
        self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor, discount: torch.Tensor,
        eps: torch.Tensor, cons: tuple[torch.Tensor, ...], *draws: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Total loss, the metric vector (``metric_names`` but the conservative ones) and the conservative
        penalty (``None`` when off; :meth:`update` weights it) of one batch; see the module docstring, steps 1–5.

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
        penalty = self._penalty(obs, next_obs, z, f_sa, b_next, *cons) if self.penalty is not None else None
        return total, metrics, penalty

    def _penalty(self, obs: torch.Tensor, next_obs: torch.Tensor, z: torch.Tensor, f_sa: torch.Tensor,
                 b_next: torch.Tensor, ood: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Conservative FB's penalty (:func:`~fbconstrain.fb.losses.conservative_penalty`) at the reference's action
        samples: uniform at s, the actor's (smoothed) at s and at s' (no gradient into the actor), and the data
        action's F repeated, each row's z throughout; F keeps its gradient, and B its own under ``mc``."""
        s, m, n = self.spec, self.model, obs.shape[0]
        rep = lambda x, k: x.repeat(k, 1)  # noqa: E731 — sample-major, as the reference folds samples into rows
        with self._cast():
            parts = [m.forward_net(rep(obs, self._ood), ood, rep(z, self._ood)).float()]
            if self._act > 0:
                z_a = rep(z, self._act)
                with torch.no_grad():
                    a_s = L.smoothed_action(m.actor(rep(obs, self._act), z_a).float(), noise[0], s.policy_noise,
                                            s.noise_clip)
                    a_next = L.smoothed_action(m.actor(rep(next_obs, self._act), z_a).float(), noise[1],
                                               s.policy_noise, s.noise_clip)
                parts += [m.forward_net(rep(obs, self._act), a_s, z_a).float(),
                          m.forward_net(rep(next_obs, self._act), a_next, z_a).float(), f_sa.repeat(1, self._act, 1)]
        k, d = f_sa.shape[0], f_sa.shape[-1]
        f_samples = torch.cat(parts, dim=1).reshape(k, -1, n, d)  # (K, S, N, d)
        return L.conservative_penalty(self.penalty, f_samples, f_sa, z, b_next)

    def _alpha(self, penalty: torch.Tensor) -> torch.Tensor:
        """The penalty's weight: fixed, or tuned first by one Adam step on −½α(penalty − τ) (the reference's
        order: the step, then the new α weights this batch's penalty)."""
        if self.spec.conservative_alpha is not None:
            return torch.tensor(float(self.spec.conservative_alpha), device=self.device)
        loss = -0.5 * self.log_alpha.exp().clamp(0.0, 1e6) * (penalty.detach() - self.spec.conservative_target)
        self.alpha_optimizer.zero_grad(set_to_none=True)
        loss.sum().backward()
        self.alpha_optimizer.step()
        return self.log_alpha.detach().exp().clamp(0.0, 1e6).reshape(())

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
        eps, draws, cons = self._noise(batch.obs.shape[0])
        if self.conditioning.needs_speed:
            if batch.speed is None:
                raise ValueError("CRL_FB's family z_c needs the batch's speeds (DeviceData(..., speed=...))")
            draws = (*draws, batch.speed)
        with self._matmul_precision():
            total, metrics, penalty = self._loss_fn(batch.obs, batch.action, batch.next_obs, batch.discount, eps,
                                                    cons, *draws)
            if penalty is not None:
                alpha = self._alpha(penalty)
                total = total + alpha * penalty
                metrics = torch.cat([metrics, torch.stack([penalty.detach(), alpha])])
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
        if self.penalty is not None:
            out["conservative"] = {"log_alpha": self.log_alpha.detach().clone(),
                                   "optimizer": self.alpha_optimizer.state_dict()}
        return out

    def load_state(self, state: dict[str, Any], *, restore_generator: bool = True) -> None:
        """Restore :meth:`state` (tensors may be on any device)."""
        self.model.load_state_dict(state["model"])
        self.target_forward.load_state_dict(state["target_forward"])
        self.target_backward.load_state_dict(state["target_backward"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.ema is not None:  # a run that had no average yet starts it from the restored weights
            self.ema.load_state_dict(state["ema"] if state.get("ema") is not None else state["model"])
        if self.penalty is not None:
            cons = state.get("conservative")
            if cons is None:
                raise ValueError("this checkpoint has no conservative-penalty state (log α) to resume")
            with torch.no_grad():
                self.log_alpha.copy_(cons["log_alpha"].to(self.log_alpha))
            self.alpha_optimizer.load_state_dict(cons["optimizer"])
        if restore_generator and state.get("generator") is not None:
            self.generator.set_state(state["generator"].cpu())

    def weights_finite(self) -> bool:
        """True when every online and target weight is finite (checked before each checkpoint)."""
        tensors = self.params + self._polyak_target + self._ema_params + ([self.log_alpha] if self.penalty else [])
        flags = torch.stack([torch.isfinite(t).all() for t in tensors])
        return bool(flags.all().item())
