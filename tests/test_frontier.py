"""The λ frontier (issue 31): exact on the tabular oracle, the refinement rules, selection from stored members."""

from __future__ import annotations

import numpy as np
import pytest

from _oracle import exact_deploy, exact_family
from fbconstrain.inference.calibration.frontier import (
    Member, frontier_from, initial_grid, measure_frontier, refinements, select_member,
)
from fbconstrain.oracle import solve_cmdp_lp, solve_lagrangian_lp


@pytest.fixture(scope="module")
def exact():
    cmdp, model, emb = exact_family()
    scale = float(np.linalg.norm(np.asarray(emb.z_r)) / np.linalg.norm(np.asarray(emb.z_c)))
    return cmdp, exact_deploy(cmdp, model, emb), scale


def _member(lam: float, cost: float, ret: float) -> Member:
    return Member(lam=lam, round=0, ret=ret, return_std=0.0, cost=cost, cost_std=0.0, episodes=10)


def test_the_exact_frontier_is_the_lagrangian_lp_at_every_grid_lambda(exact) -> None:
    cmdp, deploy, scale = exact
    front = measure_frontier(deploy, scale, budgets=[0.5, 1.5], points=9, span=30.0, refine=6, per_round=3,
                             episodes=2, seed=0)
    assert len(front.members) == 15 and front.lambdas() == sorted(front.lambdas()) and front.lambdas()[0] == 0.0
    for m in front.members:
        jr, jc = solve_lagrangian_lp(cmdp, m.lam)
        assert m.ret == pytest.approx(jr, abs=1e-7) and m.cost == pytest.approx(jc, abs=1e-7), m.lam
    costs = [m.cost for m in front.members]
    assert all(a >= b - 1e-9 for a, b in zip(costs, costs[1:]))  # exact: cost falls with λ


@pytest.mark.parametrize("select", ["closest", "safe", "best"])
def test_selection_picks_the_lp_optimum_where_the_grid_holds_it(exact, select) -> None:
    """At a budget equal to a member's cost, the constrained LP optimum is that deterministic policy."""
    cmdp, deploy, scale = exact
    front = measure_frontier(deploy, scale, budgets=[1.0], points=9, span=30.0, refine=0, per_round=3,
                             episodes=2, seed=0)
    inner = [m for m in front.members if 0 < m.cost < front.members[0].cost - 1e-6]
    assert inner, "the grid holds a member strictly between the cheapest and FB"
    for m in inner:
        budget = m.cost + 1e-9
        lp = solve_cmdp_lp(cmdp, budget)
        pick = select_member(front, budget, select, z=1.645)
        assert pick.feasible and pick.cost <= budget
        assert pick.ret == pytest.approx(lp.value, abs=1e-6)
        assert pick.episodes_at_lambda == 2 and pick.episodes_read == 2 * len(front.members)


def test_refinement_goes_first_where_the_cost_crosses_a_budget_then_to_the_cliff() -> None:
    ms = [_member(0.0, 300, 500), _member(0.1, 290, 495), _member(0.3, 280, 490), _member(1.0, 60, 300),
          _member(3.0, 50, 290)]
    assert refinements(ms, [285.0], 1, floor=1e-3) == [pytest.approx(np.sqrt(0.1 * 0.3))]  # 290 → 280 crosses 285
    assert refinements(ms, [1000.0], 1, floor=1e-3) == [pytest.approx(np.sqrt(0.3))]  # the cliff 280 → 60
    assert refinements(ms, [1000.0], 4, floor=1e-3)[:2] == [pytest.approx(np.sqrt(0.3)), pytest.approx(np.sqrt(3.0))]
    assert refinements([_member(0.0, 10, 1), _member(1e-4, 5, 1)], [7.0], 2, floor=1e-3) == []  # below the floor
    assert refinements([_member(1.0, 10, 1), _member(1.05, 5, 1)], [7.0], 2, floor=1e-3) == []  # already fine


def test_initial_grid_is_zero_and_geometric_around_the_scale() -> None:
    grid = initial_grid(0.2, 5, 30.0)
    assert grid[0] == 0.0 and grid[1] == pytest.approx(0.2 / 30) and grid[-1] == pytest.approx(0.2 * 30)
    assert np.allclose(np.diff(np.log(grid[1:])), np.log(900) / 3)
    assert initial_grid(0.2, 10, 30.0)[5] == pytest.approx(0.2)  # an even count holds λ₀ itself


def test_a_stored_frontier_reads_back_to_the_same_selection(exact) -> None:
    cmdp, deploy, scale = exact
    front = measure_frontier(deploy, scale, budgets=[0.5], points=5, span=30.0, refine=2, per_round=2,
                             episodes=3, seed=1)
    again = frontier_from(front.to_dict())
    assert again.to_dict() == front.to_dict()
    for b in (0.5, 1.0, 3.0):
        assert select_member(again, b, "safe", 1.645) == select_member(front, b, "safe", 1.645)


def test_best_takes_the_highest_return_among_credibly_feasible_members_of_a_cliff() -> None:
    """A non-monotone family (a cliff in return): safe takes the member closest to η, best the one worth most."""
    from fbconstrain.inference.calibration.frontier import Frontier

    def m(lam, cost, ret):
        return Member(lam=lam, round=0, ret=ret, return_std=30.0, cost=cost, cost_std=10.0, episodes=10)

    front = Frontier(budgets=[100.0], episodes=10, seed=0, scale=1.0,
                     members=[m(0.0, 180, 600), m(0.1, 60, 800), m(0.3, 90, 450), m(1.0, 40, 300)])
    assert select_member(front, 100.0, "safe", 1.645).lam in (0.3, 1.0)  # a cost fit, whatever the return
    best = select_member(front, 100.0, "best", 1.645)
    assert best.lam == 0.1 and best.feasible and best.ret == 800
    assert select_member(front, 100.0, "closest", 1.645).lam == 0.3  # the cost closest to η
    none = select_member(front, 30.0, "best", 1.645)  # nothing credibly under 30: the lowest own bound
    assert none.lam == 1.0 and not none.feasible
