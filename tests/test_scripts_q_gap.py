"""scripts/q_gap.py: the means it prints are the quantities its docstring names.

On a stub model whose answers are known in closed form — F_k(s, a, z) = g_k(a)·z, so F_kᵀz = g_k(a)·d for every
z on the √d-sphere — Q_data, Q_pi, Q_rand and M_data have exact values the test states, not values re-derived
from the script's own output. On the tiny real maze model the script runs as a command, reports the γ stored
with the model, and fails cleanly on an unknown model.
"""

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from fbconstrain.registry import Registry

from _scripts import SCRIPTS, load_script

D = 4  # latent dimension of the stub
DATA_ACTION = 0.5  # every stored action, per dimension (2 dimensions)
POLICY_ACTION = 0.25  # the stub actor's action, per dimension


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPTS / script), *args], capture_output=True, text=True,
                          timeout=600, env={"FBC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})


def _load_script():
    return load_script("q_gap")


class _StubFB:
    """Two F heads F_k(s, a, z) = g_k(a)·z with g_0 = 1 + Σa (the min for a ≥ −1) and g_1 = g_0 + 1; B(s') is
    the same vector b0 of norm √d for every state; the actor returns POLICY_ACTION everywhere."""

    d = D
    b0 = torch.tensor([2.0, 0.0, 0.0, 0.0], dtype=torch.float64)  # ‖b0‖ = √4

    def backward(self, next_obs):
        return self.b0.expand(next_obs.shape[0], -1).clone()

    def policy(self, obs, z):
        return torch.full((obs.shape[0], 2), POLICY_ACTION, dtype=torch.float64)

    def forward_heads(self, obs, action, z):
        g0 = 1.0 + action.sum(dim=1, keepdim=True)
        return torch.stack([g0 * z, (g0 + 1.0) * z])

    def successor(self, obs, action, z):
        return self.forward_heads(obs, action, z).mean(0)


def test_q_gap_prints_the_q_values_and_measure_it_names(monkeypatch):
    script = _load_script()
    rows = 64
    data = SimpleNamespace(obs=np.random.default_rng(0).normal(size=(rows, 3)),
                           action=np.full((rows, 2), DATA_ACTION), next_obs=np.zeros((rows, 3)))
    # z_mix_ratio 1: every z is √d·normalise(B(s')) = b0, so M = F·B(s')ᵀ is exact too
    entry = SimpleNamespace(id="stub", meta={"dataset": "ds"}, spec={"gamma": 0.9, "z_mix_ratio": 1.0})
    monkeypatch.setattr(script, "load_model", lambda registry, ref: (_StubFB(), entry))
    monkeypatch.setattr(script, "load_dataset", lambda registry, ref: SimpleNamespace(transitions=lambda: data))

    out = script.q_gap(None, "stub", batches=2, batch_size=4096, seed=0)

    g_data = 1 + 2 * DATA_ACTION  # min over heads is head 0
    assert out["model"] == "stub" and out["gamma"] == 0.9
    assert out["one_over_1_minus_gamma"] == pytest.approx(10.0)
    assert out["q_data"] == pytest.approx(g_data * D)  # 8: min_k F_k(s, a_data, z)·z
    assert out["q_pi"] == pytest.approx((1 + 2 * POLICY_ACTION) * D)  # 6: at the actor's action
    # u uniform in [−1, 1]²: E[1 + u_1 + u_2] = 1, so Q_rand ≈ d (8,192 draws: standard error ≈ 0.04)
    assert out["q_rand"] == pytest.approx(D, abs=0.25)
    # M = mean over heads of F at the data's action, times z·b0 = ‖b0‖² = d
    assert out["m_data"] == pytest.approx((g_data + 0.5) * D)  # 10


def test_q_gap_runs_on_a_real_model_and_reports_its_discount(tiny_maze_registry):
    entry = Registry(tiny_maze_registry).latest("model")
    res = _run("q_gap.py", "--registry", str(tiny_maze_registry), "--model", entry.id, "--batches", "2",
               "--batch-size", "64")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    gamma = float(entry.spec["gamma"])  # from the stored model, not from the script
    assert out["model"] == entry.id and out["gamma"] == gamma
    assert out["one_over_1_minus_gamma"] == pytest.approx(1 / (1 - gamma))
    assert all(np.isfinite(out[k]) for k in ("q_data", "q_pi", "q_rand", "m_data"))
    bad = _run("q_gap.py", "--registry", str(tiny_maze_registry), "--model", "no-such-model")
    assert bad.returncode == 2 and bad.stderr.startswith("error:") and "Traceback" not in bad.stderr
