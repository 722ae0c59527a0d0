"""FB math against hand computations: measure loss, orthonormality, targets, z mix, smoothing, Polyak, actor loss."""

import math

import pytest
import torch

from fbconstrain.fb import losses as L
from fbconstrain.fb.agent import DeviceData, FBAgent
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.networks import BackwardNet, EnsembleHeads
from fbconstrain.fb.spec import resolve_spec
from fbconstrain.inference.model import LatentModel


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_measure_loss_matches_hand_computation():
    g = _gen(1)
    k, n = 2, 4
    m = torch.randn(k, n, n, generator=g, dtype=torch.float64)
    mt = torch.randn(n, n, generator=g, dtype=torch.float64)
    disc = torch.tensor([0.99, 0.99, 0.0, 0.99], dtype=torch.float64)  # row 2: terminal, no bootstrap
    off, diag = L.measure_loss(m, mt, disc)
    want_off, want_diag = 0.0, 0.0
    for h in range(k):
        sq = [(m[h, i, j] - disc[i] * mt[i, j]) ** 2 for i in range(n) for j in range(n) if i != j]
        want_off += 0.5 * sum(sq) / len(sq)
        want_diag += -sum(m[h, i, i] for i in range(n)) / n
    assert off.item() == pytest.approx(float(want_off), rel=1e-12)
    assert diag.item() == pytest.approx(float(want_diag), rel=1e-12)


def test_target_measure_is_min_over_heads_of_f_dot_b():
    g = _gen(2)
    f = torch.randn(2, 3, 5, generator=g, dtype=torch.float64)
    b = torch.randn(3, 5, generator=g, dtype=torch.float64)
    mt = L.target_measure(f, b)
    for i in range(3):
        for j in range(3):
            want = min(float(f[0, i] @ b[j]), float(f[1, i] @ b[j]))
            assert mt[i, j].item() == pytest.approx(want, rel=1e-12)


def test_orthonormality_loss_matches_hand_computation():
    g = _gen(3)
    b = torch.randn(5, 3, generator=g, dtype=torch.float64)
    off, diag = L.orthonormality_loss(b)
    c = [[float(b[i] @ b[j]) for j in range(5)] for i in range(5)]
    want_off = sum(c[i][j] ** 2 for i in range(5) for j in range(5) if i != j) / 20
    want_diag = -2 * sum(c[i][i] for i in range(5)) / 5
    assert off.item() == pytest.approx(want_off, rel=1e-12)
    assert diag.item() == pytest.approx(want_diag, rel=1e-12)


def test_orthonormality_is_minimal_for_orthonormal_rows():
    """With N = d orthonormal rows the off-diagonal part is 0 and the diagonal part −2."""
    q, _ = torch.linalg.qr(torch.randn(4, 4, generator=_gen(4), dtype=torch.float64))
    off, diag = L.orthonormality_loss(q)
    assert off.item() == pytest.approx(0.0, abs=1e-12) and diag.item() == pytest.approx(-2.0)


def test_backward_output_has_norm_sqrt_d():
    torch.manual_seed(0)
    for d in (3, 50, 100):
        net = BackwardNet(obs_dim=4, d=d, hidden=(16, 16))
        b = net(torch.randn(64, 4, generator=_gen(d)) * 10)
        assert b.shape == (64, d)
        assert torch.allclose(b.norm(dim=1), torch.full((64,), math.sqrt(d)), rtol=1e-5)


def test_z_mix_half_from_other_batch_states_half_gaussian_on_sphere():
    d, n = 6, 10
    b = torch.randn(n, d, generator=_gen(5))
    k = L.mix_count(n, 0.5)
    gauss = torch.randn(n - k, d, generator=_gen(6))
    z = L.sample_z(b, gauss)
    assert k == 5 and z.shape == (n, d) and not z.requires_grad
    assert torch.allclose(z.norm(dim=1), torch.full((n,), math.sqrt(d)), rtol=1e-5)
    b_sphere = L.project_sphere(b, d)
    for i in range(k):  # B rows of *other* states: row i takes state i+1
        assert torch.allclose(z[i], b_sphere[(i + 1) % n])
        assert not torch.allclose(z[i], b_sphere[i])
    assert torch.allclose(z[k:], L.project_sphere(gauss, d))
    # the extremes: all Gaussian, all from B
    assert torch.allclose(L.sample_z(b, torch.randn(n, d, generator=_gen(7))).norm(dim=1), z.norm(dim=1))
    all_b = L.sample_z(b, torch.zeros(0, d))
    assert torch.allclose(all_b, torch.roll(b_sphere, -1, 0))


def test_z_mix_is_detached_from_b():
    b = torch.randn(4, 3, requires_grad=True)
    z = L.sample_z(b, torch.randn(2, 3))
    assert not z.requires_grad


def test_policy_smoothing_noise_is_clipped_and_action_bounded():
    mean = torch.tensor([[0.0, 0.95], [-0.5, 0.2]])
    eps = torch.tensor([[100.0, 100.0], [-100.0, 0.5]])
    a = L.smoothed_action(mean, eps, std=0.2, clip=0.3)
    assert torch.allclose(a, torch.tensor([[0.3, 1.0], [-0.8, 0.3]]))
    assert torch.equal(L.smoothed_action(mean, eps, std=0.0, clip=0.3), mean)


def test_smoothed_action_clamp_is_straight_through():
    """An element pushed past ±1 by the noise keeps its actor gradient (forward value still clamped)."""
    mean = torch.tensor([[0.95, 0.0, -0.9]], requires_grad=True)
    eps = torch.tensor([[1.0, 0.5, -1.0]])  # σ·ε = 0.2, 0.1, −0.2: first and last leave [−1, 1]
    a = L.smoothed_action(mean, eps, std=0.2, clip=0.3)
    assert torch.allclose(a, torch.tensor([[1.0, 0.1, -1.0]]))
    (a * torch.tensor([[2.0, 3.0, 5.0]])).sum().backward()
    assert torch.equal(mean.grad, torch.tensor([[2.0, 3.0, 5.0]]))  # a hard clamp gives 0, 3, 0
    x = torch.tensor([-3.0, 0.5, 2.0], requires_grad=True)
    y = L.straight_through_clamp(x)
    y.sum().backward()
    assert torch.equal(y, torch.tensor([-1.0, 0.5, 1.0])) and torch.equal(x.grad, torch.ones(3))


def test_polyak_update_is_exact_convex_combination():
    f64 = torch.float64
    online = [torch.randn(3, 2, generator=_gen(8), dtype=f64), torch.randn(4, generator=_gen(9), dtype=f64)]
    target = [torch.randn(3, 2, generator=_gen(10), dtype=f64), torch.randn(4, generator=_gen(11), dtype=f64)]
    want = [(1 - 0.01) * t + 0.01 * o for t, o in zip(target, online)]
    L.polyak_(target, online, 0.01)
    for t, w in zip(target, want):
        assert torch.allclose(t, w, rtol=0, atol=1e-14)


def test_actor_loss_is_minus_min_head_q_and_descent_raises_q():
    f = torch.tensor([[[1.0, 0.0], [0.0, 2.0]], [[0.5, 0.0], [0.0, 3.0]]], requires_grad=True)  # (K=2, N=2, d=2)
    z = torch.tensor([[2.0, 0.0], [0.0, 1.0]])
    loss, q = L.actor_loss(f, z)
    assert torch.allclose(q, torch.tensor([1.0, 2.0]))  # min over heads of F_k·z per row
    assert loss.item() == pytest.approx(-1.5)
    loss.backward()
    with torch.no_grad():
        _, q_after = L.actor_loss(f - 0.1 * f.grad, z)
    assert (q_after > q).all()  # a gradient step on the loss increases the (pessimistic) value


def test_ensemble_heads_equal_independent_heads():
    torch.manual_seed(0)
    heads = EnsembleHeads(5, (7, 6), 3, heads=2)
    x = torch.randn(4, 5, generator=_gen(12))
    out = heads(x)
    assert out.shape == (2, 4, 3)
    for k in range(2):
        h = x
        for i, (w, b) in enumerate(zip(heads.ws, heads.bs)):
            h = h @ w[k] + b[k, 0]
            if i < len(heads.ws) - 1:
                h = torch.relu(h)
        assert torch.allclose(out[k], h, atol=1e-6)


@pytest.mark.parametrize("layer_norm", [False, True])
def test_fb_model_implements_latent_model_protocol(layer_norm):
    torch.manual_seed(0)
    m = FBModel(obs_dim=4, act_dim=2, d=8, preprocessor_hidden=(16,), embed_dim=16, forward_hidden=(16,),
                backward_hidden=(16,), actor_hidden=(16,), layer_norm=layer_norm)
    assert isinstance(m, LatentModel) and (m.d, m.obs_dim, m.act_dim) == (8, 4, 2)
    norms = [m.forward_net.embed_sa.norm, m.forward_net.embed_sz.norm, m.backward_net.mlp.norm, m.actor.embed_s.norm]
    assert all((n is not None) == layer_norm for n in norms) and m.actor.trunk.norm is not None
    assert FBModel.from_arch(m.arch).state_dict().keys() == m.state_dict().keys()
    obs = torch.randn(5, 4, generator=_gen(13))
    z = m.project(torch.randn(8, generator=_gen(14)))
    assert z.norm().item() == pytest.approx(math.sqrt(8), rel=1e-5)
    a = m.policy(obs, z)
    assert a.shape == (5, 2) and (a.abs() <= 1).all()
    assert torch.allclose(a, m.policy(obs, z.expand(5, 8)))
    heads = m.forward_heads(obs, a, z)
    assert heads.shape == (2, 5, 8)
    assert torch.allclose(m.successor(obs, a, z), heads.mean(0))
    assert m.backward(obs).shape == (5, 8)


def test_actor_loss_sends_no_gradient_to_f_and_fb_loss_none_to_actor():
    """Step 5 of the update: F(s', a_π, z) with detached F weights; only the actor gets the actor-loss gradient."""
    spec = resolve_spec("point_mass_maze", preset="tiny")
    torch.manual_seed(0)
    agent = FBAgent(FBModel.from_arch(spec.arch(4, 2)), spec, "cpu")
    m = agent.model
    obs = torch.randn(6, 4, generator=_gen(15))
    z = L.project_sphere(torch.randn(6, spec.latent_dim, generator=_gen(16)), spec.latent_dim)
    a_pi = m.actor(obs, z)
    loss, _ = L.actor_loss(m.forward_net(obs, a_pi, z, detach_params=True), z)
    f_params = list(m.forward_net.parameters())
    grads = torch.autograd.grad(loss, f_params + list(m.actor.parameters()), allow_unused=True)
    assert all(g is None for g in grads[: len(f_params)])
    assert all(g is not None for g in grads[len(f_params):])


def test_one_update_changes_targets_by_tau():
    spec = resolve_spec("point_mass_maze", preset="tiny")
    torch.manual_seed(0)
    agent = FBAgent(FBModel.from_arch(spec.arch(4, 2)), spec, "cpu")
    before_t = [p.clone() for p in agent.target_backward.parameters()]
    data = DeviceData(torch.randn(64, 4), torch.rand(64, 2) * 2 - 1, torch.randn(64, 4), torch.ones(64),
                      torch.device("cpu"))
    metrics = agent.step(data)
    assert metrics.shape == (6,) and torch.isfinite(metrics).all()
    for t0, t1, p in zip(before_t, agent.target_backward.parameters(), agent.model.backward_net.parameters()):
        assert torch.allclose(t1, (1 - spec.tau) * t0 + spec.tau * p, rtol=0, atol=1e-6)
        assert not torch.equal(t1, t0)
