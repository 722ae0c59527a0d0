"""Embeddings (eq. 6) and latent value estimates (eq. 15) on the exact tabular FB model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fbconstrain.errors import DataError
from fbconstrain.inference.embed import embed, embed_labels
from fbconstrain.inference.search.latent import lagrangian_z, latent_estimates, latent_values, policy_z
from fbconstrain.oracle import TabularFB, gridworld_cmdp


@pytest.fixture(scope="module")
def fb() -> TabularFB:
    return TabularFB(gridworld_cmdp())


def test_exact_embedding_recovers_the_reward_and_cost_vectors(fb: TabularFB) -> None:
    obs, r, c = fb.dataset()
    emb = embed(fb, obs, r, c, batch_size=7)  # several chunks
    np.testing.assert_allclose(emb.z_r.numpy(), r, atol=1e-12)
    np.testing.assert_allclose(emb.z_c.numpy(), c, atol=1e-12)
    assert emb.count == fb.d and emb.norm_r == pytest.approx(1.0) and emb.norm_c == pytest.approx(np.sqrt(c.sum()))
    d = emb.to_dict()
    assert d["count"] == fb.d and len(d["z_r"]) == fb.d


def test_non_uniform_data_distribution_is_importance_weighted() -> None:
    cm = gridworld_cmdp()
    rng = np.random.default_rng(0)
    rho = 0.5 / cm.n_states + 0.5 * rng.dirichlet(np.ones(cm.n_states))
    model = TabularFB(cm, rho=rho)
    states = rng.choice(cm.n_states, size=50_000, p=rho)
    emb = embed(model, cm.obs(states), cm.r[states], cm.c[states])
    freq = np.bincount(states, minlength=cm.n_states) / states.size
    np.testing.assert_allclose(emb.z_c.numpy(), freq * cm.c / rho, rtol=1e-10)  # the sample mean, exactly
    np.testing.assert_allclose(emb.z_r.numpy(), cm.r, atol=0.1)  # ≈ E_ρ[r(s') onehot(s')/ρ(s')] = r


def test_embed_labels_handles_several_columns(fb: TabularFB) -> None:
    obs, r, c = fb.dataset()
    z = embed_labels(fb, obs, np.stack([r, c, r + 2 * c], axis=1))
    assert z.shape == (3, fb.d)
    np.testing.assert_allclose(z[2].numpy(), r + 2 * c, atol=1e-12)


def test_embedding_input_errors(fb: TabularFB) -> None:
    obs, r, c = fb.dataset()
    with pytest.raises(DataError):
        embed(fb, obs, r, c[:-1])
    with pytest.raises(DataError):
        embed(fb, obs[:0], r[:0], c[:0])
    bad = r.copy()
    bad[3] = np.nan
    with pytest.raises(DataError):
        embed(fb, obs, bad, c)


def test_lagrangian_vector_shapes() -> None:
    zr, zc = torch.tensor([1.0, 2.0]), torch.tensor([0.5, -1.0])
    assert torch.equal(lagrangian_z(zr, zc, 2.0), torch.tensor([0.0, 4.0]))
    assert lagrangian_z(zr, zc, [0.0, 1.0, 2.0]).shape == (3, 2)


def test_latent_values_read_with_raw_vectors_are_the_exact_discounted_values(fb: TabularFB) -> None:
    cm = fb.cmdp
    obs, r, c = fb.dataset()
    emb = embed(fb, obs, r, c)
    init, _ = cm.initial_obs()
    lams = np.array([0.0, 0.9, 1.5, 4.0])
    est = latent_estimates(fb, emb.z_r, emb.z_c, init, lams)
    for lam, lc, lr in zip(lams, est.cost, est.reward):
        jr, jc = cm.evaluate(fb.policy_actions(policy_z(fb, emb.z_r, emb.z_c, lam)))
        assert lc == pytest.approx(jc, rel=1e-10) and lr == pytest.approx(jr, rel=1e-10)
    assert est.cost[0] > est.cost[-1]  # penalising cost lowers it
    qr, qc = latent_values(fb, emb.z_r, emb.z_c, init, lams, max_rows=3)  # chunked: one λ block per chunk
    np.testing.assert_allclose(qc.mean(dim=1).numpy(), est.cost, rtol=1e-12)
    assert qr.shape == (4, init.shape[0])


def test_projection_happens_before_the_policy(fb: TabularFB) -> None:
    obs, r, c = fb.dataset()
    emb = embed(fb, obs, r, c)
    z = policy_z(fb, emb.z_r, emb.z_c, 1.0)
    assert float(torch.linalg.vector_norm(z)) == pytest.approx(np.sqrt(fb.d))


class _TinyNeuralFB(torch.nn.Module):
    """A small random float32 FB network (nn.Module) to exercise the device/dtype path of a neural model."""

    def __init__(self, obs_dim: int = 3, act_dim: int = 2, d: int = 4) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.d = d
        self.b = torch.nn.Linear(obs_dim, d)
        self.pi = torch.nn.Linear(obs_dim + d, act_dim)
        self.f = torch.nn.Linear(obs_dim + act_dim + d, d)

    def project(self, z: torch.Tensor) -> torch.Tensor:
        return np.sqrt(self.d) * torch.nn.functional.normalize(z, dim=-1)

    def backward(self, next_obs: torch.Tensor) -> torch.Tensor:
        return self.project(self.b(next_obs))

    def policy(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        z = z.expand(obs.shape[0], -1) if z.ndim == 1 else z
        return torch.tanh(self.pi(torch.cat([obs, z], dim=-1)))

    def successor(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.f(torch.cat([obs, action, z], dim=-1))


def test_neural_module_gets_float32_inputs_from_float64_arrays() -> None:
    net = _TinyNeuralFB()
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((50, 3))  # float64, as numpy makes them
    emb = embed(net, obs, rng.random(50), rng.random(50))
    assert emb.z_r.dtype == torch.float32 and emb.z_r.shape == (4,)
    est = latent_estimates(net, emb.z_r.double().numpy(), emb.z_c.double().numpy(), obs[:8], [0.0, 1.0, 5.0])
    assert np.all(np.isfinite(est.cost)) and est.cost.shape == (3,)
    # the per-λ value equals evaluating F at π(s, ẑ_λ) by hand, read with the raw z_c
    z_hat = policy_z(net, emb.z_r, emb.z_c, 1.0)
    x = torch.as_tensor(obs[:8], dtype=torch.float32)
    with torch.no_grad():
        f = net.successor(x, net.policy(x, z_hat), z_hat.expand(8, -1))
    assert est.cost[1] == pytest.approx(float((f @ emb.z_c).mean()), rel=1e-5)
