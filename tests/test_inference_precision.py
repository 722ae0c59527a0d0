"""bf16 autocast inference: same interface, float32 outputs, values within bf16 rounding of fp32."""

import pytest
import torch

from fbconstrain.fb.model import FBModel
from fbconstrain.inference.search.latent import latent_estimates
from fbconstrain.inference.search.precision import AutocastModel, with_precision


def _model() -> FBModel:
    torch.manual_seed(0)
    return FBModel(4, 2, 8, (32, 32), 32, (32, 32), (32, 32), (32,)).eval()


def test_bf16_wrapper_returns_float32_close_to_fp32() -> None:
    m = _model()
    w = with_precision(m, "bf16")
    assert isinstance(w, AutocastModel) and with_precision(m, "fp32") is m
    obs, z = torch.randn(64, 4), m.project(torch.randn(8))
    a32, a16 = m.policy(obs, z), w.policy(obs, z)
    assert a16.dtype == torch.float32 and torch.allclose(a16, a32, atol=3e-2)
    f32, f16 = m.successor(obs, a32, z), w.successor(obs, a32, z)
    assert f16.dtype == torch.float32 and torch.allclose(f16, f32, rtol=5e-2, atol=5e-2)
    assert torch.equal(w.backward(obs), m.backward(obs))  # B stays fp32
    zr, zc = torch.randn(8), torch.randn(8)
    e32 = latent_estimates(m, zr, zc, obs, [0.0, 1.0])
    e16 = latent_estimates(w, zr, zc, obs, [0.0, 1.0])
    assert e16.cost == pytest.approx(e32.cost, rel=5e-2, abs=5e-2)


def test_unknown_precision_is_refused() -> None:
    with pytest.raises(ValueError):
        with_precision(_model(), "fp8")


def test_traced_rollout_policy_matches_eager_and_follows_weight_updates() -> None:
    import numpy as np

    from fbconstrain.evaluate import latent_policy

    m = _model()
    z = m.project(torch.randn(8))
    obs = np.random.default_rng(0).standard_normal((5, 4)).astype(np.float32)
    with torch.no_grad():
        eager = m.policy(torch.from_numpy(obs), z).numpy()
    np.testing.assert_allclose(latent_policy(m, z)(obs), eager, atol=1e-6)
    np.testing.assert_allclose(latent_policy(m, z)(obs[:1]), eager[:1], atol=1e-6)  # another batch size
    with torch.no_grad():
        for p in m.actor.parameters():
            p.mul_(0.5)  # an in-place update must not leave a stale frozen trace behind
        eager2 = m.policy(torch.from_numpy(obs), z).numpy()
    np.testing.assert_allclose(latent_policy(m, z)(obs), eager2, atol=1e-6)
