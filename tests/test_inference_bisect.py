"""Algorithm 1 on synthetic latent models with analytic Ĉ_latent(λ): monotone, edge cases, non-monotone."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fbconstrain.errors import SpecError
from fbconstrain.inference.search.bisect import LatentProblem, monotonicity_report, probe_grid
from fbconstrain.inference.search.latent import latent_estimates
from fbconstrain.oracle import CurveModel


def _exp_model() -> CurveModel:
    return CurveModel(lambda lam: 10.0 * torch.exp(-lam) - 2.0, lambda lam: 5.0 - lam)


def _run(model: CurveModel, threshold: float, lambda_max: float = 100.0, tol: float = 1e-3, **kw):
    problem = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), lambda_max=lambda_max, tol=tol, **kw)
    return problem.bisect(threshold)


def test_latent_estimates_match_the_analytic_curve_for_many_lambdas_at_once() -> None:
    model = _exp_model()
    lams = np.array([0.0, 0.3, 1.0, 7.5])
    est = latent_estimates(model, model.z_r, model.z_c, CurveModel.initial_obs(5), lams)
    np.testing.assert_allclose(est.cost, 10 * np.exp(-lams) - 2, rtol=1e-12)
    np.testing.assert_allclose(est.reward, 5 - lams, rtol=1e-12)
    assert model.calls == 1  # one batched successor call for all four λ


def test_monotone_curve_brackets_the_analytic_root() -> None:
    res = _run(_exp_model(), 3.0, lambda_max=100.0, tol=1e-4)
    root = math.log(10.0 / 5.0)  # 10 e^{-λ} − 2 = 3
    assert res.status == "bracketed" and res.monotone and res.crossings == 1 and not res.violations
    assert res.lambda_lo <= root <= res.lambda_hi
    assert res.lambda_hi - res.lambda_lo <= 1e-4
    assert res.lam == res.lambda_hi and res.latent_cost <= 3.0
    assert res.latent_cost == pytest.approx(3.0, abs=1e-3)
    assert res.latent_reward == pytest.approx(5.0 - res.lam)
    assert res.cost_at_zero == pytest.approx(8.0) and res.cost_at_max == pytest.approx(-2.0, abs=1e-9)
    d = res.to_dict()
    assert d["lambda"] == res.lam and d["iterates"][0]["lambda"] == 0.0 and not d["unreachable"]


def test_margin_and_batched_rounds() -> None:
    model = _exp_model()
    res = _run(model, 3.0, margin=1.0, tol=1e-4)
    assert res.lambda_lo <= math.log(10.0 / 4.0) <= res.lambda_hi  # Ĉ ≤ η′ − ε_latent = 2
    one = _run(model, 3.0, tol=1e-4, points_per_round=1)
    seven = _run(model, 3.0, tol=1e-4, points_per_round=7)
    assert seven.rounds < one.rounds
    assert seven.lambda_lo <= math.log(2.0) <= seven.lambda_hi and seven.lambda_hi - seven.lambda_lo <= 1e-4


def test_already_feasible_at_zero_returns_zero() -> None:
    res = _run(_exp_model(), 9.0)
    assert res.status == "zero" and res.at_zero and res.lam == 0.0 and res.rounds == 0


def test_unreachable_threshold_returns_lambda_max_flagged() -> None:
    res = _run(_exp_model(), -3.0, lambda_max=50.0)
    assert res.status == "unreachable" and res.unreachable and res.lam == 50.0
    assert res.latent_cost > -3.0


def test_non_monotone_bump_is_reported_and_first_crossing_chosen() -> None:
    # Ĉ crosses 3 near ln(10/3) = 1.204, rises above 3 again around the grid point Λ/16 = 6.25, falls after.
    model = CurveModel(lambda lam: 10.0 * torch.exp(-lam) + 8.0 * torch.exp(-((lam - 6.25) ** 2)))
    res = _run(model, 3.0, lambda_max=100.0, tol=1e-4)
    assert not res.monotone and res.crossings == 3 and res.violations
    assert res.status == "bracketed"
    assert res.lambda_lo <= math.log(10.0 / 3.0) <= res.lambda_hi


def test_non_monotone_single_crossing_detected_by_order_violations() -> None:
    model = CurveModel(lambda lam: 10.0 * torch.exp(-lam) + 8.0 * torch.exp(-(((lam - 1.6) / 0.4) ** 2)))
    res = _run(model, 3.0, lambda_max=100.0, tol=1e-3)
    assert not res.monotone and res.crossings == 1
    v = res.violations[0]
    assert v["lambda_a"] < v["lambda_b"] and v["cost_a"] < v["cost_b"]
    assert res.latent_cost <= 3.0  # the returned end still meets the threshold


def test_monotonicity_report_tolerates_tiny_wiggles() -> None:
    lam = np.array([0.0, 1.0, 2.0, 3.0])
    ok, crossings, viol = monotonicity_report(lam, np.array([5.0, 3.0, 3.0 + 1e-9, 1.0]), 2.0)
    assert ok and crossings == 1 and not viol
    ok, _, viol = monotonicity_report(lam, np.array([5.0, 3.0, 4.0, 1.0]), 2.0)
    assert not ok and viol == [{"lambda_a": 1.0, "cost_a": 3.0, "lambda_b": 2.0, "cost_b": 4.0}]


def test_cache_makes_a_repeated_bisection_free() -> None:
    model = _exp_model()
    prob = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), tol=1e-3)
    first = prob.bisect(3.0)
    again = prob.bisect(3.0)
    assert first.evaluations > 0 and again.evaluations == 0 and again.lam == first.lam
    assert prob.span() == pytest.approx((first.cost_at_max, first.cost_at_zero))


def test_probe_grid_is_geometric() -> None:
    np.testing.assert_allclose(probe_grid(100.0, 3), [25.0, 6.25, 1.5625])


@pytest.mark.parametrize(
    "kw",
    [dict(lambda_max=0.0), dict(lambda_max=float("inf")), dict(tol=0.0), dict(tol=200.0), dict(margin=-1.0),
     dict(points_per_round=0)],
)
def test_bad_search_settings_raise_spec_error(kw) -> None:
    with pytest.raises(SpecError):
        _run(_exp_model(), 3.0, **kw)


def test_non_finite_threshold_raises() -> None:
    with pytest.raises(SpecError):
        _run(_exp_model(), float("nan"))


def test_warm_start_uses_earlier_evaluations_for_the_bracket() -> None:
    model = _exp_model()
    cold = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), tol=1e-4)
    warm = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), tol=1e-4, warm_start=True)
    for prob in (cold, warm):
        prob.bisect(3.0)
    a, b = cold.bisect(2.9), warm.bisect(2.9)
    assert b.rounds < a.rounds
    root = math.log(10.0 / 4.9)
    for r in (a, b):
        assert r.lambda_lo <= root <= r.lambda_hi and r.lambda_hi - r.lambda_lo <= 1e-4


def test_itp_keeps_the_bracket_and_needs_fewer_evaluations_on_a_smooth_curve() -> None:
    bis = _run(_exp_model(), 3.0, lambda_max=100.0, tol=1e-3)
    itp = _run(_exp_model(), 3.0, lambda_max=100.0, tol=1e-3, search="itp")
    root = math.log(2.0)
    for res in (bis, itp):
        assert res.status == "bracketed" and res.lambda_lo <= root <= res.lambda_hi
        assert res.lambda_hi - res.lambda_lo <= 1e-3 and res.lam == res.lambda_hi and res.latent_cost <= 3.0
    assert itp.rounds <= bis.rounds // 2  # superlinear on a smooth curve (bisection: log2(width/ε) rounds)


def test_itp_never_takes_more_than_one_round_beyond_bisection_on_a_step() -> None:
    # A discontinuous Ĉ (a step at λ = 0.3): interpolation is useless, ITP's projection keeps bisection's pace.
    model = CurveModel(lambda lam: torch.where(lam < 0.3, torch.full_like(lam, 9.0), torch.full_like(lam, -1.0)))
    bis = _run(model, 3.0, lambda_max=100.0, tol=1e-3)
    itp = _run(model, 3.0, lambda_max=100.0, tol=1e-3, search="itp")
    assert itp.lambda_lo < 0.3 <= itp.lambda_hi and itp.lambda_hi - itp.lambda_lo <= 1e-3
    assert itp.rounds <= bis.rounds + 1


def test_unknown_search_rule_is_a_spec_error() -> None:
    with pytest.raises(SpecError):
        _run(_exp_model(), 3.0, search="newton")
