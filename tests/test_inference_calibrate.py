"""Algorithm 2: the η′ update rules, the history selection rule (Alg. 2 line 23), pooling, validation."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pydantic import ValidationError

from fbconstrain.errors import DataError, SpecError
from fbconstrain.inference.spec import CalibrateSpec
from fbconstrain.inference.search.bisect import LatentProblem
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.inference.calibration.calibrate import TraceEntry, calibrate
from fbconstrain.inference.calibration.pooling import isotonic_blocks, own_estimates, pool_history, select_point
from fbconstrain.inference.calibration.threshold_rules import PaperRule
from fbconstrain.seeds import episode_seed
from fbconstrain.oracle import CurveModel


def select_entry(trace, budget: float, select: str, z: float = 1.645) -> tuple[int, bool]:
    idx, ok, _ = select_point(trace, budget, select, z)
    return idx, ok


def _entry(i: int, lam: float, cost: float, ret: float = 0.0, thr: float = 0.0, n: int = 1) -> TraceEntry:
    return TraceEntry(i, thr, lam, 0.0, 0.0, cost, 0.0, ret, 0.0, n, False, "t", "bracketed", True)


def _problem() -> LatentProblem:
    # Ĉ_latent(λ) = 200 e^{-λ} − 100 ∈ (−100, 100]: latent units differ from the real cost below.
    model = CurveModel(lambda lam: 200.0 * torch.exp(-lam) - 100.0, lambda lam: 500.0 / (1.0 + lam))
    return LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), lambda_max=50.0, tol=1e-4)


def _deploy(real_cost, real_return=lambda lam: 500.0 / (1.0 + lam), noise: float = 0.0, calls=None):
    def deploy(lam: float, n: int, seed: int) -> EpisodeStats:
        if calls is not None:
            calls.append((lam, n, seed))
        rng = np.random.default_rng(seed)
        c = real_cost(lam) + noise * rng.standard_normal(n)
        return EpisodeStats(returns=np.full(n, real_return(lam)), costs=c)

    return deploy


def test_paper_rule_steps_and_halves_on_reversal() -> None:
    rule = PaperRule(budget=100.0, step=None)
    trace: list[TraceEntry] = []
    thresholds = [rule.propose(trace, (-50.0, 80.0)).threshold]
    for i, cost in enumerate([150.0, 50.0, 120.0, 130.0, 100.0]):
        trace.append(_entry(i, 0.0, cost, thr=thresholds[-1]))
        thresholds.append(rule.propose(trace, (-50.0, 80.0)).threshold)
    # η′: 100 (start) → 0 (down by s = η) → 50 (up: reversal, s = 50) → 25 (down: reversal, s = 25)
    #     → 0 (down again, s stays 25) → 0 (C = η: stay)
    assert thresholds == [100.0, 0.0, 50.0, 25.0, 0.0, 0.0]


def test_selection_is_the_feasible_entry_closest_to_the_budget() -> None:
    trace = [_entry(0, 0.0, 130.0), _entry(1, 1.0, 97.0), _entry(2, 2.0, 60.0), _entry(3, 0.5, 100.5)]
    assert select_entry(trace, 100.0, "closest") == (1, True)
    assert select_entry([_entry(0, 0.0, 130.0), _entry(1, 1.0, 110.0)], 100.0, "closest") == (1, False)


def test_isotonic_fit_and_pooling() -> None:
    fit, weight, blocks = isotonic_blocks(np.array([5.0, 6, 3, 4, 1]), np.ones(5))
    np.testing.assert_allclose(fit, [5.5, 5.5, 3.5, 3.5, 1])
    assert weight.tolist() == [2.0, 2.0, 2.0, 2.0, 1.0] and blocks == 3
    pts = pool_history([_entry(0, 2.0, 10.0, n=1), _entry(1, 1.0, 50.0, n=1), _entry(2, 2.0, 40.0, n=3)])
    assert [p.lam for p in pts] == [1.0, 2.0] and [p.episodes for p in pts] == [1, 4]
    assert pts[1].cost == pytest.approx(32.5) and pts[0].cost_fit == pytest.approx(50.0)


@pytest.mark.parametrize("rule", ["paper", "bracket", "bracket-lambda"])
def test_every_rule_ends_feasible_on_a_distorted_monotone_cost(rule: str) -> None:
    # Real episode cost 600·e^{-λ} (so C_real = 100 at λ = ln 6), unrelated to the latent units.
    calls: list = []
    res = calibrate(CalibrateSpec(budget=100.0, episodes=30, rule=rule),
                    _deploy(lambda lam: 600.0 * math.exp(-lam), calls=calls), _problem())
    assert res.feasible and res.cost <= 100.0
    assert len(res.trace) == 30 and res.episodes_used == 30 and all(n == 1 for _, n, _ in calls)
    assert len({s for _, _, s in calls}) == 30  # a fresh environment seed per iteration
    if rule.startswith("bracket"):
        assert res.cost >= 99.0  # the secant refinement gets close to the budget
        assert {"start", "expand"} <= {t.phase for t in res.trace}
    d = res.to_dict()
    assert {"threshold", "lambda", "latent_cost", "cost", "return"} <= set(d["trace"][0])
    assert d["lambda"] == res.lam and d["threshold"] == res.trace[res.selected].threshold


def test_bracket_rule_stops_moving_when_lambda_zero_is_feasible() -> None:
    res = calibrate(CalibrateSpec(budget=100.0, episodes=6, rule="bracket"),
                    _deploy(lambda lam: 50.0 * math.exp(-lam)), _problem())
    assert res.lam == 0.0 and res.feasible
    assert [t.phase for t in res.trace][1:] == ["remeasure"] * 5


def test_unreachable_budget_returns_cheapest_flagged() -> None:
    res = calibrate(CalibrateSpec(budget=100.0, episodes=8, rule="bracket"),
                    _deploy(lambda lam: 300.0 + 100 * math.exp(-lam)), _problem())
    assert not res.feasible and res.cost == min(t.cost for t in res.trace)
    assert any(t.lam == 50.0 for t in res.trace)  # it tried λ = Λ ...
    assert any("no feasible" in n for n in res.notes) and any("unreachable" in n for n in res.notes)


def test_bracket_rule_is_robust_to_episode_noise() -> None:
    res = calibrate(CalibrateSpec(budget=100.0, episodes=30, rule="bracket", select="safe", seed=3),
                    _deploy(lambda lam: 600.0 * math.exp(-lam), noise=10.0), _problem())
    true_cost = 600.0 * math.exp(-res.lam)
    assert res.feasible and true_cost <= 115.0 and true_cost >= 60.0


def test_episodes_per_iter_and_leftover() -> None:
    calls: list = []
    res = calibrate(CalibrateSpec(budget=100.0, episodes=10, episodes_per_iter=3, rule="paper"),
                    _deploy(lambda lam: 600.0 * math.exp(-lam), calls=calls), _problem())
    assert len(res.trace) == 3 and all(n == 3 for _, n, _ in calls) and res.episodes_used == 9
    assert any("unused" in n for n in res.notes)


@pytest.mark.parametrize(
    "kw",
    [dict(budget=-1.0), dict(budget=float("inf")), dict(budget=float("nan")), dict(episodes=2, episodes_per_iter=3),
     dict(episodes_per_iter=0), dict(rule="nope"), dict(rule="paper-fixed"), dict(select="nope"), dict(select="pooled"), dict(step=-1.0)],
)
def test_bad_calibration_input_is_refused_by_the_spec(kw) -> None:
    """The engine takes a validated CalibrateSpec: a bad budget, count, rule or step never reaches it."""
    args = dict(budget=100.0, episodes=30, episodes_per_iter=1)
    args.update(kw)
    with pytest.raises(ValidationError) as info:
        CalibrateSpec(**args)
    assert len(info.value.errors()) == 1


def test_bracket_rules_need_a_latent_function() -> None:
    fake = SimpleNamespace(lam=0.0, latent_cost=0.0, latent_reward=0.0, status="zero", monotone=True,
                           cost_at_zero=0.0, cost_at_max=-1.0, tol=1e-3)
    with pytest.raises(SpecError):
        calibrate(CalibrateSpec(budget=1.0, episodes=2, rule="bracket"), _deploy(lambda lam: 0.0), lambda thr: fake)
    assert calibrate(CalibrateSpec(budget=1.0, episodes=2, rule="paper"),
                     _deploy(lambda lam: 0.0), lambda thr: fake).lam == 0.0


def test_malformed_deploy_output_raises_data_error() -> None:
    bad = lambda lam, n, seed: EpisodeStats(returns=np.zeros(n + 1), costs=np.zeros(n))  # noqa: E731
    with pytest.raises(DataError):
        calibrate(CalibrateSpec(budget=100.0, episodes=2), bad, _problem())
    nan = lambda lam, n, seed: EpisodeStats(returns=np.zeros(n), costs=np.full(n, np.nan))  # noqa: E731
    with pytest.raises(DataError):
        calibrate(CalibrateSpec(budget=100.0, episodes=2), nan, _problem())


def test_episode_seeds_differ_across_runs_and_iterations() -> None:
    seeds = {episode_seed(s, t) for s in range(5) for t in range(30)}
    assert len(seeds) == 150 and all(0 <= x < 2**31 for x in seeds)


def test_safe_selection_keeps_a_margin_of_the_estimated_noise() -> None:
    costs = {1.0: [98.0, 99.0], 2.0: [70.0, 72.0, 68.0, 70.0], 0.0: [150.0]}
    trace = [_entry(i, lam, c) for i, (lam, c) in enumerate((lam, c) for lam, cs in costs.items() for c in cs)]
    # σ̂² = (0.5 + 8) / (7 episodes − 3 blocks); UCB(λ=1) = 98.5 + 1.645·σ̂/√2 = 100.196 > 100
    pts = {p.lam: p for p in pool_history(trace)}
    assert pts[1.0].cost_ucb == pytest.approx(98.5 + 1.645 * math.sqrt(8.5 / 4) / math.sqrt(2))
    assert trace[select_entry(trace, 100.0, "closest")[0]].lam == 1.0
    idx, ok = select_entry(trace, 100.0, "safe")
    assert trace[idx].lam == 2.0 and ok
    assert trace[select_entry(trace, 100.0, "safe", z=0.5)[0]].lam == 1.0  # a smaller margin accepts λ = 1


def test_cost_that_rises_with_lambda_keeps_the_cheap_lambda_zero() -> None:
    # λ = 0 costs 70 ± 25 per episode, every λ > 0 costs 200 (seen on the maze's far goals, docs/results.md).
    # With seed 0 the third λ = 0 episode costs 104, the search tries λ > 0, and the isotonic fit would pool
    # λ = 0 with the dearer λ's above it and return λ = Λ flagged infeasible; the per-λ estimates keep λ = 0.
    cost = lambda lam: 70.0 if lam == 0.0 else 200.0  # noqa: E731
    res = calibrate(CalibrateSpec(budget=100.0, episodes=30, rule="bracket", select="safe", seed=0),
                    _deploy(cost, noise=25.0), _problem())
    assert any(t.lam > 0 for t in res.trace)
    assert res.lam == 0.0 and res.feasible
    assert any("rose with λ" in n for n in res.notes)
    assert sum(t.lam == 0.0 for t in res.trace) >= 25  # the remaining episodes went back to λ = 0


def test_monotonicity_is_rejected_only_beyond_the_noise() -> None:
    flat = [_entry(0, 0.0, 50.0), _entry(1, 0.0, 60.0), _entry(2, 1.0, 58.0), _entry(3, 1.0, 62.0)]
    assert all(p.isotonic for p in pool_history(flat))  # means 55 → 60: +5 against s.e. σ_pe·√(1/2 + 1/2) = √29
    rising = [_entry(0, 0.0, 20.0), _entry(1, 0.0, 22.0), _entry(2, 1.0, 120.0), _entry(3, 1.0, 118.0)]
    pts = pool_history(rising)
    assert not any(p.isotonic for p in pts)
    assert [p.cost_fit for p in pts] == [21.0, 119.0]
    assert pts[0].cost_ucb == pytest.approx(21.0 + 1.645 * math.sqrt(2.0) / math.sqrt(2))  # σ_pe² = 4 / (4 − 2)
    assert select_entry(rising, 50.0, "safe") == (1, True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_unreachable_budget_keeps_measuring_the_cheap_lambda_zero(seed: int) -> None:
    # λ = 0 costs 130 ± 25, every λ > 0 costs 150 ± 25: η = 100 is out of reach. Within 3 standard errors the
    # isotonic fit pools λ = 0 with the dearer λ's, so a fit-only rule re-measured Λ and returned a dearer λ
    # (seeds 0–2 all did); judged by its own episodes λ = 0 keeps being re-measured and is returned.
    cost = lambda lam: 130.0 if lam == 0.0 else 150.0  # noqa: E731
    res = calibrate(CalibrateSpec(budget=100.0, episodes=30, rule="bracket", select="safe", seed=seed),
                    _deploy(cost, noise=25.0), _problem())
    assert not res.feasible and res.lam == 0.0
    assert sum(t.lam == 0.0 for t in res.trace) >= 10
    zero = [t.cost for t in res.trace if t.lam == 0.0]
    assert res.cost == pytest.approx(sum(zero) / len(zero))  # the reported cost is λ = 0's own mean


def test_no_feasible_fallback_judges_each_lambda_by_its_own_episodes() -> None:
    # λ = 0: 12 episodes at 20/80 (mean 50); λ = 1: 2 episodes at 90/110 (mean 100, better return). 50 apart is
    # under 3 s.e. (69), so the isotonic fit pools both (57.1; bound 72.2 > η = 66) and ties them: by return
    # alone λ = 1 would win. Each λ's own bound: λ = 0 64.4 ≤ 66, λ = 1 135.
    trace = [_entry(i, 0.0, 80.0 if i % 2 else 20.0) for i in range(12)]
    trace += [_entry(12, 1.0, 90.0, ret=10.0), _entry(13, 1.0, 110.0, ret=10.0)]
    pts = pool_history(trace)
    assert pts[0].isotonic and pts[0].cost_ucb == pytest.approx(pts[1].cost_ucb) and pts[0].cost_ucb > 66.0
    own = {p.lam: p for p in own_estimates(trace)}
    sigma = math.sqrt((12 * 900.0 + 2 * 100.0) / (14 - 2))  # σ_pe² = within-λ sum of squares / (N − #λ)
    assert own[0.0].cost_ucb == pytest.approx(50.0 + 1.645 * sigma / math.sqrt(12))
    assert own[1.0].cost_ucb == pytest.approx(100.0 + 1.645 * sigma / math.sqrt(2))
    idx, ok = select_entry(trace, 66.0, "safe")
    assert trace[idx].lam == 0.0 and ok
    idx, ok = select_entry(trace, 45.0, "safe")
    assert trace[idx].lam == 0.0 and not ok  # still the cheapest, flagged
    idx, ok = select_entry(trace, 65.0, "safe")  # own bound 64.4 ≤ 65: feasible by its own episodes
    assert trace[idx].lam == 0.0 and ok


@pytest.mark.parametrize("select", ["closest", "safe"])
def test_lambda_max_dearer_than_fb_probes_lower_lambdas(select: str) -> None:
    """The latent cost never reaches η = 50 (its floor is 60), so the bisection returns Λ = 50 — which costs 190,
    more than FB's 90 (the maze model's family, docs/results.md). The rule then probes Λ/10, Λ/100 and 0 below
    every tried λ, finds the feasible middle of the family (40 for 0.3 ≤ λ ≤ 6) and returns it."""
    model = CurveModel(lambda lam: 100.0 * torch.exp(-lam) + 60.0, lambda lam: 500.0 / (1.0 + lam))
    problem = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(), lambda_max=50.0, tol=1e-4)
    cost = lambda lam: 90.0 if lam < 0.3 else (40.0 if lam <= 6.0 else 190.0)  # noqa: E731
    res = calibrate(CalibrateSpec(budget=50.0, episodes=30, rule="bracket", select=select, seed=0),
                    _deploy(cost, noise=5.0), problem)
    assert res.trace[0].lam == 50.0 and [t.phase for t in res.trace[1:3]] == ["probe", "probe"]
    assert [t.lam for t in res.trace[1:3]] == [5.0, 0.5]
    assert res.feasible and 0.3 <= res.lam <= 6.0 and res.cost <= 50.0
