"""A plain eager PyTorch FB update, written the straightforward way: the throughput baseline.

Same architecture and batch as :mod:`fbconstrain.fb` (embeddings of (s, a) and (s, z), two F heads, B on
the √d sphere, tanh actor with a LayerNorm+tanh first trunk layer), same losses (docs/design.md B2), but coded as
one usually first writes it: two separate ``nn.Sequential`` F heads, boolean masks for the off-diagonal,
B of a permuted batch for the z mix, a separate actor update that re-runs the actor and F (with F weight
gradients that are then thrown away), two default Adam optimisers, Python loops for clamping and Polyak.
It is not used by the package; ``benchmarks/pretrain_throughput.py`` times it next to ``FBAgent``.
"""

from __future__ import annotations

import copy
import math
from typing import Sequence

import torch
from torch import nn


def mlp(
    in_dim: int, hidden: Sequence[int], out_dim: int, first_norm: bool = False, out_relu: bool = False
) -> nn.Sequential:
    """Linear/ReLU stack; LayerNorm+tanh after the first layer if asked; ReLU on the output if asked."""
    dims = [in_dim, *hidden, out_dim]
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            if i == 0 and first_norm:
                layers += [nn.LayerNorm(b), nn.Tanh()]
            else:
                layers.append(nn.ReLU())
    if out_relu:
        layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Forward(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, d: int, pre: Sequence[int], embed: int, hidden: Sequence[int],
                 ln: bool = False):
        super().__init__()
        self.sa = mlp(obs_dim + act_dim, pre, embed, first_norm=ln, out_relu=True)
        self.sz = mlp(obs_dim + d, pre, embed, first_norm=ln, out_relu=True)
        self.f1 = mlp(2 * embed, hidden, d)
        self.f2 = mlp(2 * embed, hidden, d)

    def forward(self, obs, action, z):
        h = torch.cat([self.sa(torch.cat([obs, action], -1)), self.sz(torch.cat([obs, z], -1))], -1)
        return self.f1(h), self.f2(h)


class Backward(nn.Module):
    def __init__(self, obs_dim: int, d: int, hidden: Sequence[int], ln: bool = False):
        super().__init__()
        self.d = d
        self.net = mlp(obs_dim, hidden, d, first_norm=ln)

    def forward(self, obs):
        return math.sqrt(self.d) * nn.functional.normalize(self.net(obs), dim=-1)


class Actor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, d: int, pre: Sequence[int], embed: int, hidden: Sequence[int],
                 ln: bool = False):
        super().__init__()
        self.s = mlp(obs_dim, pre, embed, first_norm=ln, out_relu=True)
        self.sz = mlp(obs_dim + d, pre, embed, first_norm=ln, out_relu=True)
        self.trunk = mlp(2 * embed, hidden, act_dim, first_norm=True)

    def forward(self, obs, z):
        return torch.tanh(self.trunk(torch.cat([self.s(obs), self.sz(torch.cat([obs, z], -1))], -1)))


class BaselineFB:
    """Plain FB: ``update(obs, action, next_obs, discount)`` does one gradient step of F, B and the actor."""

    def __init__(
        self, obs_dim: int, act_dim: int, d: int, preprocessor_hidden: Sequence[int], embed_dim: int,
        forward_hidden: Sequence[int], backward_hidden: Sequence[int], actor_hidden: Sequence[int],
        lr: float = 1e-4, gamma: float = 0.98, tau: float = 0.01, sigma: float = 0.2, clip: float = 0.3,
        device: str = "cpu", layer_norm: bool = False, **_: object,
    ):
        self.d, self.gamma, self.tau, self.sigma, self.clip = d, gamma, tau, sigma, clip
        self.device = torch.device(device)
        ln = layer_norm
        self.F = Forward(obs_dim, act_dim, d, preprocessor_hidden, embed_dim, forward_hidden, ln).to(self.device)
        self.B = Backward(obs_dim, d, backward_hidden, ln).to(self.device)
        self.actor = Actor(obs_dim, act_dim, d, preprocessor_hidden, embed_dim, actor_hidden, ln).to(self.device)
        self.F_target = copy.deepcopy(self.F)
        self.B_target = copy.deepcopy(self.B)
        self.fb_opt = torch.optim.Adam(list(self.F.parameters()) + list(self.B.parameters()), lr=lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)

    def act(self, obs, z):
        mu = self.actor(obs, z)
        noise = (torch.randn_like(mu) * self.sigma).clamp(-self.clip, self.clip)
        return (mu + noise).clamp(-1, 1)

    def sample_z(self, obs):
        n = obs.shape[0]
        z = math.sqrt(self.d) * nn.functional.normalize(torch.randn(n, self.d, device=self.device), dim=-1)
        perm = torch.randperm(n, device=self.device)
        mix = torch.nonzero(torch.rand(n, device=self.device) < 0.5).squeeze(1)
        with torch.no_grad():
            z[mix] = self.B(obs[perm][mix])
        return z

    def update(self, obs, action, next_obs, discount):
        z = self.sample_z(obs)
        n = obs.shape[0]
        # ---- F and B
        with torch.no_grad():
            next_action = self.act(next_obs, z)
            tf1, tf2 = self.F_target(next_obs, next_action, z)
            tb = self.B_target(next_obs)
            target_m = torch.min(tf1 @ tb.T, tf2 @ tb.T)
        f1, f2 = self.F(obs, action, z)
        b = self.B(next_obs)
        off = ~torch.eye(n, dtype=torch.bool, device=self.device)
        fb_off = 0.0
        fb_diag = 0.0
        for f in (f1, f2):
            m = f @ b.T
            fb_off = fb_off + 0.5 * (m - self.gamma * discount[:, None] * target_m)[off].pow(2).mean()
            fb_diag = fb_diag - m.diag().mean()
        cov = b @ b.T
        ortho = cov[off].pow(2).mean() - 2 * cov.diag().mean()
        fb_loss = fb_off + fb_diag + ortho
        self.fb_opt.zero_grad()
        fb_loss.backward()
        for p in list(self.F.parameters()) + list(self.B.parameters()):
            p.grad.data.clamp_(-1, 1)
        self.fb_opt.step()
        # ---- actor
        a = self.act(obs, z)
        f1, f2 = self.F(obs, a, z)
        q = torch.min((f1 * z).sum(-1), (f2 * z).sum(-1))
        actor_loss = -q.mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        for p in self.actor.parameters():
            p.grad.data.clamp_(-1, 1)
        self.actor_opt.step()
        # ---- targets
        with torch.no_grad():
            for net, tgt in ((self.F, self.F_target), (self.B, self.B_target)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.data.mul_(1 - self.tau).add_(self.tau * p.data)
        return fb_loss.detach(), actor_loss.detach()
