"""The rollout speed-ups change no number (issue 20's quality bar, docs/results.md "Inference speed").

- :func:`fused_actor` gives the actions of ``Actor.forward`` bit for bit, for every actor layout;
- a tiny walker model's calibration trace and fresh-episode figures with the fast path (fused actor,
  index-read physics) equal those of the reference path (the actor module, dm_control's named physics).
"""

from __future__ import annotations

import pytest
import torch
from dm_control.suite import walker as dm_walker

import fbconstrain.envs.walker as our_walker
import fbconstrain.fb.fused_actor as fused
from fbconstrain.fb.model import FBModel, model_arch

SMALL = dict(preprocessor_hidden=(32, 32), embed_dim=16, forward_hidden=(32, 32), backward_hidden=(32,),
             actor_hidden=(32, 32))
LAYOUTS = {
    "plain": {},
    "layer_norm": {"layer_norm": True},
    "obs_norm": {"layer_norm": True, "obs_shift": [0.1] * 24, "obs_scale": [2.0] * 24},
    "fourier": {"obs_shift": [0.0] * 24, "obs_scale": [1.0] * 24,
                "obs_fourier": [[0.3 * (i - j) for j in range(5)] for i in range(24)]},
    "crl_fb": {"layer_norm": True, "method": "crl-fb", "lambda_cap": 50.0},
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_fused_actor_is_bit_identical_to_the_module(layout):
    torch.manual_seed(0)
    model = FBModel.from_arch(model_arch(24, 6, 8, **SMALL, **LAYOUTS[layout])).eval()
    forward = fused.fused_actor(model.actor)
    for n in (1, 3, 16, 300):
        obs, z = torch.randn(n, 24), torch.randn(n, model.task_dim)
        with torch.no_grad():
            expected = model.actor(obs, z)
        got = forward(obs, z)
        assert torch.equal(got, expected) and not got.requires_grad
    with torch.no_grad():  # in-place weight updates are seen (the closure holds views, not copies)
        model.actor.trunk.layers[-1].bias.add_(0.5)
        assert torch.equal(forward(obs, z), model.actor(obs, z))


@pytest.fixture(scope="module")
def tiny_walker_registry(tmp_path_factory):
    from fbconstrain.data.collect import CollectSpec, collect
    from fbconstrain.fb.spec import resolve_spec
    from fbconstrain.fb.train import pretrain
    from fbconstrain.registry import Registry

    path = tmp_path_factory.mktemp("tiny_walker")
    reg = Registry(path)
    collect(reg, CollectSpec(domain="walker", agent="random", episodes=2, seed=0, workers=1))
    pretrain(reg, "walker", resolve_spec("walker", preset="tiny", overrides={"device": "cpu", "steps": 20}))
    return path


def _calibration(path) -> dict:
    from fbconstrain.inference.session import Session
    from fbconstrain.inference.spec import CalibrateSpec, SessionSpec
    from fbconstrain.inference.stages import run_calibrate
    from fbconstrain.registry import Registry

    session = Session(Registry(path), "walker_run", SessionSpec(samples=1000), init_states=16)
    out = run_calibrate(session, CalibrateSpec(budget=30, episodes=3, eval_episodes=2, init_states=16, seed=5))
    return {"trace": out["trace"], "eval": out["eval"], "lambda": out["lambda"]}


def test_fast_path_calibration_equals_the_reference_path(tiny_walker_registry, monkeypatch):
    fast = _calibration(tiny_walker_registry)

    def module_actor(actor):
        def act(obs, z):
            with torch.no_grad():
                return actor(obs, z)
        return act

    monkeypatch.setattr(fused, "fused_actor", module_actor)
    monkeypatch.setattr(our_walker, "Physics", dm_walker.Physics)
    reference = _calibration(tiny_walker_registry)
    assert fast == reference and len(fast["trace"]) == 3
