"""RND exploration (Burda et al., 2019) driving a small TD3-style actor-critic — how ExORL collected its data.

The agent is trained online, purely on an intrinsic reward: the prediction error of a trained predictor
network against a fixed, randomly initialised target network on the (running-normalised) next observation,
divided by a running standard deviation of that error (so its scale stays ≈ 1 as the predictor improves).
Novel states have large errors, so the critic learns to value them and the actor goes there.

Differences from URLB's RND+DDPG (deliberate, for 2-CPU machines): hidden width 256 instead of 1024, RND
representation 64 instead of 512, batch 256 instead of 1024; the rest follows URLB's defaults (lr 1e-4,
γ = 0.99, Polyak τ = 0.01, 3-step returns, exploration σ = 0.2, target smoothing noise clipped at 0.3,
4000 warm-up steps of uniform actions, one update every 2 environment steps). Each collector worker runs
its own agent (its own networks and replay buffer of its own episodes); see docs/data.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fbconstrain.options import option


class RNDConfig(BaseModel):
    """Hyperparameters of the RND explorer (stored in the dataset's meta)."""

    model_config = ConfigDict(extra="forbid")

    hidden: int = Field(256, ge=8, description="width of the actor and critic MLPs (2 hidden layers)")
    rnd_hidden: int = Field(256, ge=8, description="width of the RND target/predictor MLPs (2 hidden layers)")
    rnd_rep_dim: int = Field(64, ge=1, description="output size of the RND target/predictor")
    lr: float = Field(1e-4, gt=0, description="Adam learning rate of actor, critic and predictor")
    batch_size: int = Field(256, ge=1, description="transitions per update")
    update_every: int = Field(2, ge=1, description="environment steps between updates")
    warmup_steps: int = option("rnd agent: steps of uniform random actions per worker before its actor acts and "
                               "learning starts.", flag="--rnd-warmup", default=4000, ge=0)
    gamma: float = Field(0.99, gt=0, lt=1, description="discount of the intrinsic return")
    tau: float = Field(0.01, gt=0, le=1, description="Polyak rate of the target critic")
    nstep: int = Field(3, ge=1, description="steps in the n-step intrinsic return")
    expl_std: float = Field(0.2, ge=0, description="std of the Gaussian exploration noise on actions")
    target_std: float = Field(0.2, ge=0, description="std of the target-policy smoothing noise")
    target_clip: float = Field(0.3, ge=0, description="clip of the target-policy smoothing noise")
    obs_clip: float = Field(5.0, gt=0, description="clip of normalised observations fed to RND")
    buffer_episodes: int = Field(1000, ge=1, description="replay capacity in episodes (per worker)")


class RunningMoments:
    """Running mean and variance over batches (parallel-variance merge of Chan et al.)."""

    def __init__(self, shape: tuple[int, ...] | int):
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 1e-4

    def update(self, batch: np.ndarray) -> None:
        """Fold a batch (N, *shape) into the moments."""
        batch = np.asarray(batch, dtype=np.float64)
        n = batch.shape[0]
        if n == 0:
            return
        b_mean, b_var = batch.mean(axis=0), batch.var(axis=0)
        total = self.count + n
        delta = b_mean - self.mean
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + b_var * n + delta**2 * self.count * n / total) / total
        self.count = total


class RNDAgent:
    """One explorer: actor, twin critic with target, RND target/predictor, replay buffer of whole episodes."""

    def __init__(self, obs_dim: int, act_dim: int, episode_length: int, config: RNDConfig, seed: int):
        import torch
        from torch import nn

        self.torch = torch
        self.cfg = config
        self.obs_dim, self.act_dim, self.length = obs_dim, act_dim, episode_length
        self.rng = np.random.default_rng(seed)
        h, rh = config.hidden, config.rnd_hidden

        def mlp(inp: int, hidden: int, out: int) -> nn.Module:
            return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, out))

        # Initialise under a forked RNG so that building an agent never disturbs the caller's torch state.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            self.actor = nn.Sequential(mlp(obs_dim, h, act_dim), nn.Tanh())
            self.critics = nn.ModuleList([mlp(obs_dim + act_dim, h, 1) for _ in range(2)])
            self.critics_target = nn.ModuleList([mlp(obs_dim + act_dim, h, 1) for _ in range(2)])
            self.rnd_target = mlp(obs_dim, rh, config.rnd_rep_dim)
            self.rnd_predictor = mlp(obs_dim, rh, config.rnd_rep_dim)
        self.critics_target.load_state_dict(self.critics.state_dict())
        for p in list(self.critics_target.parameters()) + list(self.rnd_target.parameters()):
            p.requires_grad_(False)
        self.gen = torch.Generator().manual_seed(int(seed) + 1)
        self._actor_params = list(self.actor.parameters())
        self.actor_opt = torch.optim.Adam(self._actor_params, lr=config.lr)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=config.lr)
        self.rnd_opt = torch.optim.Adam(self.rnd_predictor.parameters(), lr=config.lr)

        self._obs = np.zeros((0, episode_length + 1, obs_dim), dtype=np.float32)
        self._act = np.zeros((0, episode_length + 1, act_dim), dtype=np.float32)
        self.episodes_stored = 0
        self._slot = 0
        self.steps = 0
        self.updates = 0
        self.obs_moments = RunningMoments(obs_dim)
        self.err_moments = RunningMoments(())
        self.metrics: dict[str, float] = {}

    # ------------------------------------------------------------------ acting
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action for one observation: uniform during warm-up, then tanh actor + clipped Gaussian noise."""
        if self.steps < self.cfg.warmup_steps or self.episodes_stored == 0:
            return self.rng.uniform(-1.0, 1.0, self.act_dim)
        torch = self.torch
        with torch.no_grad():
            mu = self.actor(torch.from_numpy(np.asarray(obs, dtype=np.float32)[None]))[0].numpy()
        noise = self.rng.normal(0.0, self.cfg.expl_std, self.act_dim) if self.cfg.expl_std > 0 else 0.0
        return np.clip(mu.astype(np.float64) + noise, -1.0, 1.0)

    def step_done(self) -> None:
        """Count an environment step and run an update every ``update_every`` steps after warm-up."""
        self.steps += 1
        if (self.steps >= self.cfg.warmup_steps and self.episodes_stored > 0
                and self.steps % self.cfg.update_every == 0):
            self.update()

    def add_episode(self, observation: np.ndarray, action: np.ndarray) -> None:
        """Store a finished episode (T+1 rows each; ring buffer of ``buffer_episodes``)."""
        cap = self.cfg.buffer_episodes
        if self._slot >= self._obs.shape[0] and self._obs.shape[0] < cap:
            grow = min(cap, max(4, 2 * self._obs.shape[0])) - self._obs.shape[0]
            self._obs = np.concatenate([self._obs, np.zeros((grow,) + self._obs.shape[1:], np.float32)])
            self._act = np.concatenate([self._act, np.zeros((grow,) + self._act.shape[1:], np.float32)])
        self._obs[self._slot] = observation
        self._act[self._slot] = action
        self._slot = (self._slot + 1) % cap
        self.episodes_stored = min(self.episodes_stored + 1, cap)

    # ------------------------------------------------------------------ learning
    def _normalise(self, x: Any) -> Any:
        torch = self.torch
        mean = torch.as_tensor(self.obs_moments.mean, dtype=torch.float32)
        std = torch.as_tensor(np.sqrt(self.obs_moments.var + 1e-8), dtype=torch.float32)
        return ((x - mean) / std).clamp(-self.cfg.obs_clip, self.cfg.obs_clip)

    def _q(self, nets: Any, obs: Any, act: Any) -> Any:
        """min over the two critic heads of Q(obs, act), shape (batch,)."""
        x = self.torch.cat([obs, act], dim=-1)
        return self.torch.minimum(nets[0](x), nets[1](x)).squeeze(-1)

    def update(self) -> None:
        """One update of predictor, critic and actor on a batch of n-step windows from stored episodes."""
        torch, cfg = self.torch, self.cfg
        n, b = min(cfg.nstep, self.length), cfg.batch_size
        e = self.rng.integers(0, self.episodes_stored, b)
        t = self.rng.integers(0, self.length - n + 1, b)
        obs = torch.from_numpy(self._obs[e, t])
        act = torch.from_numpy(self._act[e, t + 1])

        # RND (URLB's convention with n-step returns): the intrinsic reward of a window is
        # ‖predictor − target‖² at its last, bootstrap observation, over a running std; the predictor
        # is trained on the same observations.
        boot_np = self._obs[e, t + n]
        self.obs_moments.update(boot_np)
        boot = torch.from_numpy(boot_np)
        normed = self._normalise(boot)
        with torch.no_grad():
            target_feat = self.rnd_target(normed)
        err = ((self.rnd_predictor(normed) - target_feat) ** 2).mean(-1)  # (b,)
        pred_loss = err.mean()
        self.rnd_opt.zero_grad(set_to_none=True)
        pred_loss.backward()
        self.rnd_opt.step()
        err_np = err.detach().double().numpy()
        self.err_moments.update(err_np)
        reward = err_np / np.sqrt(self.err_moments.var + 1e-8)
        ret = torch.from_numpy(reward.astype(np.float32))

        # Critic: n-step TD target with the min of twin target critics and a smoothed target action.
        with torch.no_grad():
            noise = (torch.randn(b, self.act_dim, generator=self.gen) * cfg.target_std).clamp(
                -cfg.target_clip, cfg.target_clip)
            next_act = (self.actor(boot) + noise).clamp(-1.0, 1.0)
            q_next = self._q(self.critics_target, boot, next_act)
            y = ret + (cfg.gamma ** n) * q_next
        x = torch.cat([obs, act], dim=-1)
        critic_loss = sum(((c(x).squeeze(-1) - y) ** 2).mean() for c in self.critics)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        # Actor: maximise the pessimistic (min over heads) value of its own action.
        q_pi = self._q(self.critics, obs, self.actor(obs))
        actor_loss = -q_pi.mean()
        params = self._actor_params
        for p, g in zip(params, torch.autograd.grad(actor_loss, params)):  # no critic weight gradients
            p.grad = g
        self.actor_opt.step()

        with torch.no_grad():
            for p, p_t in zip(self.critics.parameters(), self.critics_target.parameters()):
                p_t.mul_(1.0 - cfg.tau).add_(p, alpha=cfg.tau)
        self.updates += 1
        self.metrics = {"intrinsic": float(reward.mean()), "critic_loss": float(critic_loss.item())}
