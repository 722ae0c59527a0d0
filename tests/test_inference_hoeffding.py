"""Algorithm 3: the Hoeffding radius (exact numbers), the growth of n, the stop reasons, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pydantic import ValidationError

from fbconstrain.errors import SpecError
from fbconstrain.inference.search.bisect import LatentProblem
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.inference.calibration.hoeffding import episodes_needed, hoeffding_calibrate, hoeffding_radius
from fbconstrain.inference.spec import HoeffdingSpec


def test_radius_exact_numbers() -> None:
    # ε = C_max·sqrt(log(2/δ)/(2n))
    assert hoeffding_radius(100, 1000.0, 0.05) == pytest.approx(135.81015, abs=1e-5)
    assert hoeffding_radius(1, 1.0, 0.5) == pytest.approx(math.sqrt(math.log(4.0) / 2.0), rel=1e-15)
    assert hoeffding_radius(1, 1.0, 0.5) == pytest.approx(0.8325546, abs=1e-7)
    assert hoeffding_radius(30, 1000.0, 0.05) == pytest.approx(1000.0 * math.sqrt(math.log(40.0) / 60.0), rel=1e-15)
    assert hoeffding_radius(0, 1.0, 0.05) == math.inf
    # halving ε needs four times the episodes
    assert hoeffding_radius(400, 7.0, 0.1) == pytest.approx(hoeffding_radius(100, 7.0, 0.1) / 2.0, rel=1e-12)


def test_episodes_needed() -> None:
    assert episodes_needed(100.0, 1000.0, 0.05) == 185  # 10^6·log(40)/(2·10^4) = 184.44
    n = episodes_needed(50.0, 200.0, 0.05)
    assert hoeffding_radius(n, 200.0, 0.05) <= 50.0 < hoeffding_radius(n - 1, 200.0, 0.05)


@pytest.mark.parametrize("delta", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_delta_outside_open_unit_interval_is_refused(delta: float) -> None:
    with pytest.raises(SpecError):
        hoeffding_radius(10, 1.0, delta)


@pytest.mark.parametrize("cmax", [0.0, -1.0, float("inf")])
def test_cost_max_must_be_positive_and_finite(cmax: float) -> None:
    with pytest.raises(SpecError):
        hoeffding_radius(10, cmax, 0.05)


def _setup(real_scale: float):
    """Latent Ĉ(λ) = 200 e^{-λ}; real per-episode cost = real_scale·Ĉ(λ) exactly (no noise)."""
    from fbconstrain.oracle import CurveModel

    model = CurveModel(lambda lam: 200.0 * torch.exp(-lam))
    prob = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), lambda_max=50.0, tol=1e-6)

    def deploy(lam: float, n: int, seed: int) -> EpisodeStats:
        return EpisodeStats(returns=np.full(n, -lam), costs=np.full(n, real_scale * 200.0 * math.exp(-lam)))

    return prob, deploy


def test_certifies_after_doubling_the_episodes_of_one_lambda() -> None:
    prob, deploy = _setup(0.5)  # η′ = η = 100 → Ĉ ≈ 100 → real cost 50
    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, delta=0.05, max_episodes=200, episodes_init=1),
                              deploy, prob, cost_max=200.0)
    # ε(n) = 200·sqrt(log 40/(2n)) ≤ 100 − 50 needs n ≥ 29.5: pooled counts 1, 2, 4, 8, 16, 32
    assert [t.episodes for t in res.trace] == [1, 2, 4, 8, 16, 32]
    assert [t.new_episodes for t in res.trace] == [1, 1, 2, 4, 8, 16]
    assert [t.decision for t in res.trace] == ["undecided"] * 5 + ["certified"]
    assert res.certified and res.stop_reason == "certified" and res.episodes_used == 32
    assert res.cost == pytest.approx(50.0, abs=1e-3) and res.cost <= 100.0 - res.epsilon
    assert res.to_dict()["upper_bound"] == pytest.approx(res.cost + res.epsilon)


def test_additive_growth() -> None:
    prob, deploy = _setup(0.5)
    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=200, episodes_init=5, growth="add"),
                              deploy, prob, cost_max=200.0)
    assert [t.episodes for t in res.trace] == [5, 10, 15, 20, 25, 30]  # ε ≤ 50 first at n = 30
    assert res.certified


def test_allowance_runs_out() -> None:
    prob, deploy = _setup(0.5)
    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=10, episodes_init=1, futility=False),
                              deploy, prob, cost_max=200.0)
    assert not res.certified and res.stop_reason == "allowance" and res.episodes_used == 10
    assert [t.new_episodes for t in res.trace] == [1, 1, 2, 4, 2]  # the last batch is clipped to the allowance
    assert res.lam == res.trace[0].lam and res.episodes == 10


def test_futility_gives_up_on_a_policy_that_cannot_be_certified_in_time() -> None:
    # 10 episodes can never give ε ≤ 50 (needs 30): move η′ down at once, certify a cheaper λ instead.
    prob, deploy = _setup(0.5)
    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=10, episodes_init=1),
                              deploy, prob, cost_max=200.0)
    assert res.trace[0].decision == "futile" and res.certified and res.cost < 100.0 - res.epsilon


def test_decreases_threshold_when_confidently_infeasible() -> None:
    prob, deploy = _setup(2.0)  # real cost = 2·latent: η′ = η gives real cost 200
    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, delta=0.05, max_episodes=100, episodes_init=1,
                                            futility=False),
                              deploy, prob, cost_max=400.0)
    decisions = [t.decision for t in res.trace]
    # ε(32) = 96.0 < 200 − 100: decided "decrease" after the pooled count reached 32, then η′ = 100 − 50
    assert decisions[:6] == ["undecided"] * 5 + ["decrease"] and res.trace[5].episodes == 32
    assert res.trace[6].threshold == pytest.approx(50.0)
    smart = hoeffding_calibrate(HoeffdingSpec(budget=100.0, delta=0.05, max_episodes=5000, episodes_init=1),
                                deploy, prob, cost_max=400.0)
    assert smart.certified and smart.cost <= 100.0 - smart.epsilon
    assert min(t.threshold for t in smart.trace) < 100.0


def test_a_decrease_starts_below_the_latent_cost_of_lambda_zero() -> None:
    """Ĉ(λ) = 50 e^{-λ} − 150 lies far below η = 100 (Ĉ(0) = −100, as on the shipped models), real cost 150 e^{-λ}:
    the first decrease goes to Ĉ(0) − s = −112.5 (s = span/4 = 12.5), not to η − s, which still gives λ = 0."""
    from fbconstrain.oracle import CurveModel

    model = CurveModel(lambda lam: 50.0 * torch.exp(-lam) - 150.0)
    prob = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), lambda_max=50.0, tol=1e-9)

    def deploy(lam: float, n: int, seed: int) -> EpisodeStats:
        return EpisodeStats(returns=np.full(n, -lam), costs=np.full(n, 150.0 * math.exp(-lam)))

    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=1000, episodes_init=8),
                              deploy, prob, cost_max=200.0)
    assert res.trace[0].lam == 0.0 and res.trace[0].decision in ("decrease", "futile")
    first_move = next(t for t in res.trace if t.threshold != 100.0)
    assert first_move.threshold == pytest.approx(-112.5)
    assert first_move.lam == pytest.approx(math.log(4 / 3), abs=1e-6)  # Ĉ = −112.5 ⇔ e^{-λ} = 3/4
    assert res.certified and res.lam == pytest.approx(math.log(2), abs=1e-6)  # η′ = −125: real cost 75
    assert res.cost == pytest.approx(75.0, abs=1e-3)


def test_paper_literal_keeps_redeploying_a_policy_at_the_budget() -> None:
    # η′: 100 → 50 (step = span/4) gives a real cost of exactly η = 100: never decided without futility.
    prob, deploy = _setup(2.0)
    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=300, episodes_init=1, futility=False),
                              deploy, prob, cost_max=400.0)
    assert res.stop_reason == "allowance" and not res.certified and res.episodes_used == 300
    assert [t.decision for t in res.trace][-1] == "undecided" and res.trace[-1].cost == pytest.approx(100.0)
    smart = hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=300, episodes_init=1, futility=True),
                                deploy, prob, cost_max=400.0)
    assert "futile" in [t.decision for t in smart.trace] and smart.certified and smart.episodes_used < 300


def test_spent_delta_widens_the_radius() -> None:
    prob, deploy = _setup(0.5)
    res = hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=400, episodes_init=1, spend_delta=True),
                              deploy, prob, cost_max=200.0)
    d = [t.delta for t in res.trace]
    assert d[0] == pytest.approx(0.05 * 6 / math.pi**2) and d[1] == pytest.approx(d[0] / 4)
    assert res.certified and res.episodes_used > 32  # the wider radius needs more episodes


def test_costs_outside_the_bound_are_refused() -> None:
    prob, deploy = _setup(0.5)
    with pytest.raises(SpecError):
        hoeffding_calibrate(HoeffdingSpec(budget=100.0, max_episodes=10, episodes_init=1), deploy, prob, cost_max=10.0)


@pytest.mark.parametrize(
    "kw", [dict(delta=0.0), dict(delta=1.0), dict(cost_max=-5.0), dict(max_episodes=0), dict(growth="triple"),
           dict(episodes_init=0), dict(budget=-1.0)],
)
def test_bad_input_is_refused_by_the_spec(kw) -> None:
    """The engine takes a validated HoeffdingSpec: bad δ, C_max, allowance, growth or budget never reach it."""
    args = dict(budget=100.0, cost_max=200.0, max_episodes=10, episodes_init=1)
    args.update(kw)
    with pytest.raises(ValidationError) as info:
        HoeffdingSpec(**args)
    assert len(info.value.errors()) == 1
