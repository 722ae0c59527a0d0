"""Mixing two deterministic policies to use the budget exactly: probability, pair choice, deployment."""

from __future__ import annotations

import numpy as np
import pytest

from fbconstrain.errors import SpecError
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.inference.calibration.mixing import deploy_mixture, mixing_probability, mixture


def _h(*pts):
    return [{"lambda": lam, "cost": c, "return": r} for lam, c, r in pts]


def test_mixing_probability() -> None:
    assert mixing_probability(60.0, 140.0, 100.0) == pytest.approx(0.5)
    assert mixing_probability(60.0, 160.0, 70.0) == pytest.approx(0.1)
    assert mixing_probability(60.0, 140.0, 50.0) == 0.0  # the feasible one is already over: clip
    assert mixing_probability(60.0, 140.0, 150.0) == 1.0
    assert mixing_probability(80.0, 80.0, 100.0) == 0.0
    with pytest.raises(SpecError):
        mixing_probability(float("nan"), 1.0, 1.0)


def test_mixture_hits_the_budget_in_expectation() -> None:
    hist = _h((2.0, 60.0, 300.0), (1.0, 140.0, 500.0), (0.0, 300.0, 700.0))
    for mode in ("hull", "adjacent"):
        m = mixture(hist, 100.0, mode=mode)
        assert m.status == "mixed" and (m.lam_lo, m.lam_hi) == (2.0, 1.0)
        assert m.p == pytest.approx(0.5) and m.expected_cost == pytest.approx(100.0)
        assert m.expected_return == pytest.approx(400.0)


def test_hull_finds_a_better_pair_than_adjacent() -> None:
    hist = _h((3.0, 50.0, 390.0), (2.0, 95.0, 400.0), (1.0, 105.0, 410.0), (0.0, 150.0, 900.0))
    adj = mixture(hist, 100.0, mode="adjacent")
    assert (adj.lam_lo, adj.lam_hi) == (2.0, 1.0) and adj.expected_return == pytest.approx(405.0)
    hull = mixture(hist, 100.0, mode="hull")
    assert (hull.lam_lo, hull.lam_hi) == (3.0, 0.0) and hull.p == pytest.approx(0.5)
    assert hull.expected_return == pytest.approx(645.0) and hull.expected_cost == pytest.approx(100.0)


def test_pure_and_infeasible_cases() -> None:
    pure = mixture(_h((1.0, 40.0, 10.0), (2.0, 20.0, 5.0)), 100.0)
    assert pure.status == "pure" and pure.lam_lo == 1.0 and pure.p == 0.0 and pure.lam_hi is None
    worse = mixture(_h((1.0, 40.0, 10.0), (0.0, 140.0, 8.0)), 100.0)  # costlier and worse: never mixed in
    assert worse.status == "pure" and worse.lam_lo == 1.0
    none = mixture(_h((0.0, 300.0, 9.0), (1.0, 150.0, 5.0)), 100.0)
    assert none.status == "infeasible" and none.lam_lo == 1.0


def test_history_is_pooled_per_lambda() -> None:
    hist = [{"lambda": 1.0, "cost": 90.0, "return": 1.0, "episodes": 1},
            {"lambda": 1.0, "cost": 130.0, "return": 1.0, "episodes": 3},
            {"lambda": 2.0, "cost": 50.0, "return": 0.5, "episodes": 2}]
    m = mixture(hist, 100.0)
    assert m.cost_hi == pytest.approx(120.0) and m.p == pytest.approx(50.0 / 70.0)


def test_draw_and_deploy_mixture() -> None:
    m = mixture(_h((2.0, 60.0, 300.0), (1.0, 140.0, 500.0)), 80.0)  # p = 0.25
    lams = m.draw(20000, seed=1)
    assert set(np.unique(lams)) == {1.0, 2.0}
    assert np.mean(lams == 1.0) == pytest.approx(0.25, abs=0.01)

    asked = {}

    def run_rows(lam: float, rows: list[int], seed: int) -> EpisodeStats:
        asked[lam] = (rows, seed)
        n = len(rows)
        return EpisodeStats(returns=np.full(n, 500.0 if lam == 1.0 else 300.0), costs=np.full(n, 140.0 if lam == 1.0 else 60.0),
                            speed_limit=0.5, seeds=[seed * 10_000 + r for r in rows])

    stats, picks = deploy_mixture(run_rows, m, 4000, seed=2)
    assert np.all(stats.costs[picks == 1.0] == 140.0) and np.all(stats.costs[picks == 2.0] == 60.0)
    assert stats.costs.mean() == pytest.approx(80.0, abs=3.0)
    # each policy runs on its own episodes of the one stream: together every episode index once, in draw order
    assert sorted(asked[1.0][0] + asked[2.0][0]) == list(range(4000)) and {s for _, s in asked.values()} == {2}
    assert stats.seeds == [20_000 + i for i in range(4000)] and stats.speed_limit == 0.5


def test_bad_mixing_input() -> None:
    with pytest.raises(SpecError):
        mixture([], 100.0)
    with pytest.raises(SpecError):
        mixture(_h((1.0, 1.0, 1.0)), -1.0)
    with pytest.raises(SpecError):
        mixture(_h((1.0, 1.0, 1.0)), 1.0, mode="nope")
