"""Algorithm 1's batched latent estimates compute the actor's z-independent embed_s(s) once per call
(Actor.for_states) and it changes no number: the actions and Ĉ/R̂ equal those of the plain repeated pass."""

from __future__ import annotations

import pytest
import torch

from fbconstrain.fb.model import FBModel, model_arch
from fbconstrain.inference.search.latent import latent_values


def _model(width: int, **kw) -> FBModel:
    torch.manual_seed(1)
    arch = model_arch(24, 6, 8, preprocessor_hidden=(width, width), embed_dim=width // 2,
                      forward_hidden=(width, width), backward_hidden=(width,), actor_hidden=(width, width), **kw)
    return FBModel.from_arch(arch).eval()


@pytest.mark.parametrize("width,kw", [(32, {}), (32, {"layer_norm": True}), (256, {"layer_norm": True}),
                                      (32, {"method": "crl-fb", "lambda_cap": 50.0})])
@pytest.mark.parametrize("n", [1, 5, 16, 64, 256])
def test_for_states_equals_the_repeated_forward(width, kw, n):
    model = _model(width, **kw)
    obs = torch.randn(n, 24)
    for k in (1, 3, 10):
        z_rows = torch.randn(k, model.task_dim).repeat_interleave(n, dim=0)
        with torch.no_grad():
            expected = model.policy(obs.repeat(k, 1), z_rows)
            got = model.policy_for_states(obs)(z_rows)
        assert torch.equal(got, expected)


class _Plain(torch.nn.Module):
    """The same model without ``policy_for_states`` (the path every other model takes)."""

    def __init__(self, model):
        super().__init__()
        self.m = model

    def project(self, z):
        return self.m.project(z)

    def policy(self, obs, z):
        return self.m.policy(obs, z)

    def successor(self, obs, a, z):
        return self.m.successor(obs, a, z)


def test_latent_values_are_unchanged_by_the_shared_rows():
    model = _model(32, layer_norm=True)
    obs = torch.randn(64, 24)
    z_r, z_c = torch.randn(8), torch.randn(8)
    lams = [0.0, 0.01, 0.3, 1.0, 7.0, 100.0]
    fast = latent_values(model, z_r, z_c, obs, lams, max_rows=200)  # several chunks
    plain = latent_values(_Plain(model), z_r, z_c, obs, lams, max_rows=200)
    assert torch.equal(fast[0], plain[0]) and torch.equal(fast[1], plain[1])
