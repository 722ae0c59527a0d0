"""The actor's forward pass for rollouts, without ``nn.Module`` dispatch (docs/design.md B2).

:func:`fused_actor` runs the same ATen kernels as :meth:`fbconstrain.fb.networks.Actor.forward`, in the same
order, on detached views of the same weights — ``addmm(b, x, Wᵀ)`` is what ``F.linear`` dispatches to for a
2-D input — so its actions are bit-identical (tests/test_fast_rollouts.py). It is simpler than a frozen
TorchScript trace (no tracing, freezing or weight-version cache; any device) and as fast: at batch 1 the
pass is bound by reading the weights, not by dispatch (benchmarks/inference_speed.py; docs/results.md,
"Inference speed"). The views share storage with the parameters,
so in-place weight updates are seen; build a new one after moving the model to another device.
"""

from __future__ import annotations

from typing import Callable

import torch

from fbconstrain.fb.networks import MLP, Actor, ObsEncoder

TensorFn = Callable[[torch.Tensor], torch.Tensor]


def _encoder(enc: ObsEncoder) -> TensorFn | None:
    """ObsEncoder.forward as a closure; None where it is the identity (no statistics, no Fourier features)."""
    norm = enc.norm
    shift = norm.shift.detach() if norm.active else None
    inv_scale = norm.inv_scale.detach() if norm.active else None
    two_pi_w = enc.two_pi_w.detach() if enc.active else None
    if shift is None and two_pi_w is None:
        return None

    def encode(obs: torch.Tensor) -> torch.Tensor:
        x = (obs - shift) * inv_scale if shift is not None else obs
        if two_pi_w is None:
            return x
        phase = x @ two_pi_w
        return torch.cat([x, torch.sin(phase), torch.cos(phase)], dim=-1)

    return encode


def _mlp(mlp: MLP) -> TensorFn:
    """MLP.forward (ReLU between layers, optional LayerNorm + tanh after the first, optional output ReLU)."""
    weights = [(layer.bias.detach(), layer.weight.detach().t()) for layer in mlp.layers]
    norm = None
    if mlp.norm is not None:
        norm = (tuple(mlp.norm.normalized_shape), mlp.norm.weight.detach(), mlp.norm.bias.detach(), mlp.norm.eps)
    first_b, first_wt = weights[0]
    rest = weights[1:]
    out_relu = mlp.out_relu
    addmm, relu_ = torch.addmm, torch.relu_

    def forward(x: torch.Tensor) -> torch.Tensor:
        x = addmm(first_b, x, first_wt)
        if not rest:
            return relu_(x) if out_relu else x
        if norm is not None:
            x = torch.layer_norm(x, norm[0], norm[1], norm[2], norm[3]).tanh_()
        else:
            x = relu_(x)
        last = len(rest) - 1
        for i, (b, wt) in enumerate(rest):
            x = addmm(b, x, wt)
            if i < last:
                x = relu_(x)
        return relu_(x) if out_relu else x

    return forward


def fused_actor(actor: Actor) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """π(s, z) = tanh(trunk([embed_s(s), embed_sz([s, z])])) for 2-D batches, bit-identical to ``actor(obs, z)``.

    Only for inference: no autograd graph is recorded (the weights are detached).
    """
    encode = _encoder(actor.obs_in)
    embed_s, embed_sz, trunk = _mlp(actor.embed_s), _mlp(actor.embed_sz), _mlp(actor.trunk)
    cat = torch.cat

    def act(obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        if encode is not None:
            obs = encode(obs)
        h = cat([embed_s(obs), embed_sz(cat([obs, z], -1))], -1)
        return trunk(h).tanh_()

    return act
