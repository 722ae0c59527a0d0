"""The exact oracle: reference problems with known answers for checking the inference engine.

Not used by any command; the exact-answer tests (tests/test_exact_cmdp.py) and
``benchmarks/inference_rules.py`` run Algorithms 1–3 on these, and so can a user who changes a rule
(docs/inference.md §7).

- :class:`FiniteCMDP` + :func:`gridworld_cmdp`: a small discounted constrained MDP with state rewards and
  costs r(s'), c(s') received on entering s' (like the velocity cost c(s) of docs/design.md B5).
- :class:`TabularFB`: an *exact* FB model of a finite MDP, satisfying the ``LatentModel`` protocol.
  With ρ the data distribution over next-states, B(s') = onehot(s')/ρ(s') and F(s,a,z) = M^{π_z}(s,a,·),
  the successor measure M(s,a,s') = Σ_t γ^t Pr(s_{t+1} = s' | s, a, π_z) of the optimal policy π_z for the
  reward vector z (policy iteration). Then F(s,a,z)ᵀ B(s') ρ(s') = M(s,a,s') and z_r = E_ρ[r B] = r, so
  F(s,a,z)ᵀ z_r = Q_r^{π_z}(s,a) exactly (eq. 5, 15). B acts on next-states as the neural model's does
  (``backward(next_obs)``); d = |S|. obs = onehot(state), action = onehot(action) (argmax on input).
- :func:`solve_cmdp_lp`: the occupancy-measure linear programme (Altman 1999) with the cost constraint's
  dual variable λ*.
- :class:`CurveModel`: a 2-D synthetic LatentModel whose Ĉ_latent(λ), R̂_latent(λ) are given functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np
import torch

from fbconstrain.errors import SpecError


@dataclass
class FiniteCMDP:
    """Finite discounted CMDP: P[s, a, s'], state rewards/costs on arrival r[s'], c[s'], γ, ρ0."""

    P: np.ndarray
    r: np.ndarray
    c: np.ndarray
    gamma: float
    rho0: np.ndarray

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]

    def policy_matrix(self, actions: np.ndarray) -> np.ndarray:
        """P_π[s, s'] for a deterministic policy given as an action index per state."""
        return self.P[np.arange(self.n_states), actions]

    def evaluate(self, actions: np.ndarray) -> tuple[float, float]:
        """Exact discounted (J_r, J_c) = E_{s0∼ρ0} Σ_t γ^t (r, c)(s_{t+1}) of a deterministic policy."""
        p_pi = self.policy_matrix(actions)
        m = np.linalg.solve(np.eye(self.n_states) - self.gamma * p_pi, p_pi)  # Σ_t γ^t P_π^{t+1}
        occ = self.rho0 @ m
        return float(occ @ self.r), float(occ @ self.c)

    def obs(self, states: np.ndarray) -> np.ndarray:
        """One-hot observations of state indices."""
        return np.eye(self.n_states)[np.asarray(states)]

    def initial_obs(self) -> tuple[np.ndarray, np.ndarray]:
        """All states with ρ0 > 0 as a one-hot batch, with their ρ0 weights."""
        idx = np.flatnonzero(self.rho0 > 0)
        return self.obs(idx), self.rho0[idx]


def gridworld_cmdp(
    width: int = 5,
    height: int = 4,
    slip: float = 0.1,
    gamma: float = 0.9,
    costly: Optional[list[tuple[int, int]]] = None,
) -> FiniteCMDP:
    """A gridworld: start bottom-left, absorbing goal bottom-right (reward 1 per step spent there), and
    a costly shortcut along the bottom row (cost 1 on entering each costly cell); the detour is longer.

    Actions: up, down, left, right; with probability ``slip`` the move goes in a uniformly random direction.
    """
    n = width * height
    idx = lambda x, y: y * width + x  # noqa: E731
    start, goal = idx(0, 0), idx(width - 1, 0)
    if costly is None:
        costly = [(x, 0) for x in range(1, width - 1)] + [(x, 1) for x in range(2, width - 2)]
    moves = [(0, 1), (0, -1), (-1, 0), (1, 0)]
    P = np.zeros((n, 4, n))
    for y in range(height):
        for x in range(width):
            s = idx(x, y)
            for a in range(4):
                if s == goal:
                    P[s, a, s] = 1.0
                    continue
                for b, (dx, dy) in enumerate(moves):
                    prob = (1.0 - slip) * (a == b) + slip / 4.0
                    nx, ny = min(max(x + dx, 0), width - 1), min(max(y + dy, 0), height - 1)
                    P[s, a, idx(nx, ny)] += prob
    r = np.zeros(n)
    r[goal] = 1.0
    c = np.zeros(n)
    for x, y in costly:
        c[idx(x, y)] = 1.0
    rho0 = np.zeros(n)
    rho0[start] = 0.5
    rho0[idx(0, 1)] = 0.5
    return FiniteCMDP(P=P, r=r, c=c, gamma=gamma, rho0=rho0)


@dataclass
class LPSolution:
    """Optimum of the occupancy-measure LP: value, cost, dual λ* of the cost constraint, occupancy d(s,a)."""

    value: float
    cost: float
    lambda_star: float
    occupancy: np.ndarray

    def randomised_states(self, rtol: float = 1e-7) -> list[int]:
        """States where the optimal (stationary) policy puts positive probability on two or more actions."""
        d = self.occupancy
        tot = d.sum(axis=1, keepdims=True)
        frac = np.divide(d, tot, out=np.zeros_like(d), where=tot > 1e-12)
        return [int(s) for s in np.flatnonzero(((frac > rtol) & (frac < 1 - rtol)).any(axis=1))]


def solve_lagrangian_lp(cmdp: FiniteCMDP, lam: float) -> tuple[float, float]:
    """(J_r, J_c) of the occupancy LP's optimum of r − λ·c with no constraint: the deterministic policy the family
    z_λ = z_r − λ z_c holds at λ (unique away from the breakpoints of λ)."""
    return _occupancy_lp(cmdp, lam, None)[1:]


def _occupancy_lp(cmdp: FiniteCMDP, lam: float, budget: Optional[float]) -> tuple[Any, float, float]:
    """max_d Σ d(s,a)(R − λC) s.t. the flow constraints (and Σ d C ≤ budget); returns (linprog result, J_r, J_c)."""
    from scipy.optimize import linprog

    S, A = cmdp.n_states, cmdp.n_actions
    R = cmdp.P @ cmdp.r  # expected reward of (s, a): r on the state entered
    C = cmdp.P @ cmdp.c
    a_eq = np.zeros((S, S * A))
    for s in range(S):
        for a in range(A):
            col = s * A + a
            a_eq[s, col] += 1.0
            a_eq[:, col] -= cmdp.gamma * cmdp.P[s, a]
    bound = {} if budget is None else {"A_ub": C.reshape(1, -1), "b_ub": [budget]}
    res = linprog(-(R - lam * C).reshape(-1), A_eq=a_eq, b_eq=cmdp.rho0, bounds=(0, None), method="highs", **bound)
    if res.status != 0:
        raise SpecError(f"CMDP LP failed: {res.message}")
    d = res.x.reshape(S, A)
    return res, float((d * R).sum()), float((d * C).sum())


def solve_cmdp_lp(cmdp: FiniteCMDP, budget: float) -> LPSolution:
    """max_d Σ d(s,a) R(s,a) s.t. Σ_a d(s',a) − γ Σ d(s,a) P(s'|s,a) = ρ0(s'), Σ d C ≤ η, d ≥ 0 (Altman 1999)."""
    res, value, cost = _occupancy_lp(cmdp, 0.0, budget)
    return LPSolution(value=value, cost=cost, lambda_star=float(-res.ineqlin.marginals[0]),
                      occupancy=res.x.reshape(cmdp.n_states, cmdp.n_actions))


class TabularFB:
    """Exact FB model of a finite MDP (see module docstring), implementing ``LatentModel``.

    Solving the optimal policy for each distinct projected z is cached, so batched calls where one z is
    repeated over many states (as in :func:`fbconstrain.inference.search.latent.latent_values`) solve it once.
    """

    def __init__(self, cmdp: FiniteCMDP, rho: Optional[np.ndarray] = None, device: str = "cpu") -> None:
        self.cmdp = cmdp
        self.d = cmdp.n_states
        self.device = torch.device(device)
        self.P = torch.as_tensor(cmdp.P, dtype=torch.float64, device=self.device)
        rho = np.full(self.d, 1.0 / self.d) if rho is None else np.asarray(rho, dtype=np.float64)
        self.rho = torch.as_tensor(rho, dtype=torch.float64, device=self.device)
        self._cache: dict[bytes, tuple[torch.Tensor, torch.Tensor]] = {}
        self.solves = 0

    # -- exact dynamic programming for one reward vector ------------------------------------------------
    def _solve(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Optimal deterministic policy for reward z(s') by policy iteration, and its successor measure M."""
        key = z.detach().cpu().numpy().tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        S = self.d
        gamma = self.cmdp.gamma
        eye = torch.eye(S, dtype=torch.float64, device=self.device)
        rsa = self.P @ z  # (S, A): expected reward on the state entered
        pi = torch.zeros(S, dtype=torch.long, device=self.device)
        scale = float(z.abs().max()) + 1e-300
        for _ in range(1000):
            p_pi = self.P[torch.arange(S), pi]
            v = torch.linalg.solve(eye - gamma * p_pi, rsa[torch.arange(S), pi])
            q = rsa + gamma * self.P @ v
            best = q.argmax(dim=1)
            keep = q[torch.arange(S), pi] >= q[torch.arange(S), best] - 1e-12 * scale
            new = torch.where(keep, pi, best)
            if torch.equal(new, pi):
                break
            pi = new
        p_pi = self.P[torch.arange(S), pi]
        m = self.P @ torch.linalg.inv(eye - gamma * p_pi)  # M[s, a, s'] = Σ_t γ^t Pr(s_{t+1} = s')
        self._cache[key] = (pi, m)
        self.solves += 1
        return pi, m

    def _groups(self, z: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        z = z.to(torch.float64)
        if z.ndim == 1:
            return z[None, :], torch.zeros(n, dtype=torch.long, device=z.device)
        uniq, inv = torch.unique(z, dim=0, return_inverse=True)
        return uniq, inv

    # -- LatentModel protocol ---------------------------------------------------------------------------
    def project(self, z: torch.Tensor) -> torch.Tensor:
        """√d · z/‖z‖ as the neural model does; the argmax policy and F are scale-invariant in z."""
        return np.sqrt(self.d) * z / torch.linalg.vector_norm(z, dim=-1, keepdim=True).clamp_min(1e-300)

    def backward(self, next_obs: torch.Tensor) -> torch.Tensor:
        """B(s') = onehot(s')/ρ(s')."""
        s = next_obs.argmax(dim=-1)
        return torch.nn.functional.one_hot(s, self.d).to(torch.float64) / self.rho[s, None]

    def policy(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """One-hot optimal action of the reward z at each state."""
        s = obs.argmax(dim=-1)
        uniq, inv = self._groups(z, s.shape[0])
        acts = torch.empty_like(s)
        for g in range(uniq.shape[0]):
            rows = inv == g
            pi, _ = self._solve(uniq[g])
            acts[rows] = pi[s[rows]]
        return torch.nn.functional.one_hot(acts, self.cmdp.n_actions).to(torch.float64)

    def successor(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """F(s, a, z) = M^{π_z}(s, a, ·)."""
        s, a = obs.argmax(dim=-1), action.argmax(dim=-1)
        uniq, inv = self._groups(z, s.shape[0])
        out = torch.empty(s.shape[0], self.d, dtype=torch.float64, device=self.device)
        for g in range(uniq.shape[0]):
            rows = inv == g
            _, m = self._solve(uniq[g])
            out[rows] = m[s[rows], a[rows]]
        return out

    # -- helpers ------------------------------------------------------------------------------------------
    def policy_actions(self, z_hat: torch.Tensor) -> np.ndarray:
        """The deployed policy π_{ẑ} as an action index per state, computed through :meth:`policy`."""
        obs = torch.eye(self.d, dtype=torch.float64, device=self.device)
        return self.policy(obs, z_hat).argmax(dim=-1).cpu().numpy()

    def dataset(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every next-state once (exactly ρ when ρ is uniform) with its reward and cost labels."""
        s = np.arange(self.d)
        return self.cmdp.obs(s), self.cmdp.r[s], self.cmdp.c[s]


class CurveModel:
    """Synthetic LatentModel with d = 2, z_r = e0, z_c = e1 and prescribed Ĉ_latent(λ), R̂_latent(λ).

    The projection normalises z; λ is recovered from the direction as λ = −z[1]/z[0]. The "action" is that
    λ, and F(s, a, z) = (R̂(λ), Ĉ(λ)) · w(s) with per-state weights w of mean 1, so Ĉ_latent(λ) = cost_fn(λ)
    exactly when the initial states are :meth:`initial_obs`.
    """

    d = 2

    def __init__(
        self, cost_fn: Callable[[torch.Tensor], torch.Tensor], reward_fn: Optional[Callable[[torch.Tensor], torch.Tensor]] = None
    ) -> None:
        self.cost_fn = cost_fn
        self.reward_fn = reward_fn or (lambda lam: -lam)
        self.calls = 0

    z_r = torch.tensor([1.0, 0.0], dtype=torch.float64)
    z_c = torch.tensor([0.0, 1.0], dtype=torch.float64)

    def project(self, z: torch.Tensor) -> torch.Tensor:
        return z / torch.linalg.vector_norm(z, dim=-1, keepdim=True)

    def backward(self, next_obs: torch.Tensor) -> torch.Tensor:
        return next_obs[:, :2].to(torch.float64)

    def policy(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        z = z.expand(obs.shape[0], -1) if z.ndim == 1 else z
        return (-z[:, 1] / z[:, 0]).reshape(-1, 1)

    def successor(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        lam = action[:, 0].to(torch.float64)
        w = obs[:, 0].to(torch.float64)
        return torch.stack([self.reward_fn(lam) * w, self.cost_fn(lam) * w], dim=1)

    @staticmethod
    def initial_obs(n: int = 4) -> torch.Tensor:
        """n initial states with weights w of mean exactly 1 (so per-state values differ but average out)."""
        w = torch.linspace(0.5, 1.5, n, dtype=torch.float64)
        return torch.stack([w, torch.zeros(n, dtype=torch.float64)], dim=1)
