"""The exact-answer test: on a finite CMDP with an exact FB model, the whole inference pipeline must
recover the LP's optimal dual variable, return a feasible deterministic policy, and — mixed — the LP optimum.

The model is :class:`fbconstrain.oracle.TabularFB` (B(s') = onehot(s')/ρ(s'), F(s,a,z) = the
successor measure of the optimal policy for z, by policy iteration). The pipeline is the one real tasks
use: ``embed`` on labelled next-states → ``LatentProblem`` (z_λ = z_r − λ z_c, projection, Ĉ_latent over ρ0)
→ Algorithm 1 → Algorithm 2 with a ``deploy`` callable → ``mixture`` from the calibration history.
``deploy`` returns the exact expected discounted return and cost of π_{z_λ} (DP with the true r, c) as n
identical episodes; the second case distorts the "real" cost affinely (units unlike the latent ones, as
discounted latent vs. undiscounted episode cost), so the surrogate threshold has to be calibrated.
"""

from __future__ import annotations

import numpy as np
import pytest

from _oracle import exact_deploy, exact_family, true_values
from fbconstrain.inference.search.bisect import LatentProblem
from fbconstrain.inference.spec import CalibrateSpec
from fbconstrain.inference.calibration.calibrate import calibrate
from fbconstrain.inference.search.latent import policy_z
from fbconstrain.inference.calibration.mixing import deploy_mixture, mixture
from fbconstrain.oracle import solve_cmdp_lp

TOL = 1e-4


@pytest.fixture(scope="module")
def setup():
    cmdp, model, emb = exact_family()
    init, _ = cmdp.initial_obs()
    problem = LatentProblem(model, emb.z_r, emb.z_c, init, lambda_max=100.0, tol=TOL)
    return cmdp, model, emb, problem


@pytest.mark.parametrize("budget", [0.5, 1.5])
def test_bisection_brackets_the_lp_dual_and_is_feasible(setup, budget: float) -> None:
    cmdp, model, emb, problem = setup
    lp = solve_cmdp_lp(cmdp, budget)
    # The constraint is active and the LP optimum is strictly a mixture.
    jr0, jc0 = true_values(cmdp, model, emb, 0.0)
    assert jc0 > budget and lp.lambda_star > 0 and lp.cost == pytest.approx(budget)
    assert lp.randomised_states()

    res = problem.bisect(budget)  # exact model: the latent cost is the true discounted cost, η′ = η
    assert res.status == "bracketed" and res.monotone
    assert res.lambda_lo - 1e-9 <= lp.lambda_star <= res.lambda_hi + 1e-9
    assert res.lambda_hi - res.lambda_lo <= TOL
    jr, jc = true_values(cmdp, model, emb, res.lam)
    assert jc <= budget and res.latent_cost == pytest.approx(jc, rel=1e-9)
    assert jr < 0.99 * lp.value  # no deterministic Lagrangian policy reaches the constrained optimum


@pytest.mark.parametrize("budget", [0.5, 1.5])
@pytest.mark.parametrize("scale,offset", [(1.0, 0.0), (10.0, 3.0)])
def test_calibration_and_mixing_reach_the_lp_optimum(setup, budget: float, scale: float, offset: float) -> None:
    cmdp, model, emb, problem = setup
    lp = solve_cmdp_lp(cmdp, budget)
    real_budget = scale * budget + offset
    deploy = exact_deploy(cmdp, model, emb, scale, offset)

    cal = calibrate(CalibrateSpec(budget=real_budget, episodes=30, episodes_per_iter=1, seed=0), deploy, problem)
    assert cal.feasible and cal.cost <= real_budget
    jr, jc = true_values(cmdp, model, emb, cal.lam)
    assert jc <= budget + 1e-12  # the returned deterministic policy is feasible
    assert jr <= lp.value + 1e-9

    mix = mixture(cal, real_budget)
    assert mix.status == "mixed" and 0.0 < mix.p < 1.0
    assert mix.lam_hi < lp.lambda_star < mix.lam_lo  # the two policies sit on both sides of λ*
    assert mix.expected_cost == pytest.approx(real_budget, rel=1e-9)
    assert mix.expected_return >= 0.99 * lp.value and mix.expected_return <= lp.value * (1 + 1e-9)
    assert mix.expected_return > jr  # mixing uses the budget the deterministic policy leaves

    # Deployed per episode, the mixture's average cost and return converge to the expected ones.
    stats, picks = deploy_mixture(lambda lam, rows, seed: deploy(lam, len(rows), seed), mix, 4000, seed=1)
    assert stats.costs.mean() == pytest.approx(real_budget, rel=0.05)
    assert stats.returns.mean() == pytest.approx(mix.expected_return, rel=0.01)


def test_cost_shift_changes_nothing_for_an_exact_model(setup):
    """z_c − C_max·E_ρ[B] (+ C_max/(1 − γ) on the latent scale) is the same constrained problem: on an exact FB
    model every λ gives the same latent cost, reward and policy as the paper's z_c (docs/inference.md)."""
    from fbconstrain.envs.cost import COST_MAX

    cmdp, model, emb, problem = setup
    np.testing.assert_allclose(emb.z_one.numpy(), np.ones(model.d), rtol=1e-12)  # E_ρ[B] = 1 for onehot/ρ
    init, _ = cmdp.initial_obs()
    z_cost = emb.z_c - COST_MAX * emb.z_one
    shifted = LatentProblem(model, emb.z_r, z_cost, init, cost_offset=COST_MAX / (1 - cmdp.gamma),
                            lambda_max=100.0, tol=TOL)
    lams = [0.0, 0.1, 0.5, 1.0, 3.0, 30.0]
    a, b = problem.estimate(lams), shifted.estimate(lams)
    np.testing.assert_allclose(b.cost, a.cost, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.reward, a.reward, rtol=0, atol=1e-9)
    for lam in lams:
        assert np.array_equal(model.policy_actions(policy_z(model, emb.z_r, z_cost, lam)),
                              model.policy_actions(policy_z(model, emb.z_r, emb.z_c, lam)))
    thr = 0.5 * (a.cost[0] + a.cost[-1])
    assert shifted.bisect(thr).lam == pytest.approx(problem.bisect(thr).lam, abs=TOL)


@pytest.mark.parametrize("k", [0.37, 2.5])
def test_any_constant_shift_changes_nothing_for_an_exact_model(setup, k):
    """The ``mean`` shift (k = E_ρ[c]) is the same identity for another constant: z_c − k·E_ρ[B] with
    k/(1 − γ) added back gives the paper's latent costs and policies exactly."""
    cmdp, model, emb, problem = setup
    init, _ = cmdp.initial_obs()
    z_cost = emb.z_c - k * emb.z_one
    shifted = LatentProblem(model, emb.z_r, z_cost, init, cost_offset=k / (1 - cmdp.gamma), lambda_max=100.0, tol=TOL)
    lams = [0.0, 0.5, 3.0]
    np.testing.assert_allclose(shifted.estimate(lams).cost, problem.estimate(lams).cost, rtol=0, atol=1e-9)
    for lam in lams:
        assert np.array_equal(model.policy_actions(policy_z(model, emb.z_r, z_cost, lam)),
                              model.policy_actions(policy_z(model, emb.z_r, emb.z_c, lam)))


def test_a_library_cost_on_the_exact_model_gives_the_lp_optimum() -> None:
    """A cost of the library (envs/costs.py; here the maze's hazard disc read off each cell's (x, y)) labels the
    gridworld; the same pipeline — embed, Algorithm 1, Algorithm 2, mixing — reaches that CMDP's LP optimum."""
    import dataclasses

    from fbconstrain.envs import get_domain
    from fbconstrain.envs.costs import parse_cost
    from fbconstrain.inference.embed import embed
    from fbconstrain.oracle import TabularFB, gridworld_cmdp

    grid = gridworld_cmdp(costly=[])
    width = 5
    xy = np.array([(s % width, s // width) for s in range(grid.n_states)], dtype=np.float64)
    hazard = parse_cost("disc:2,0,1.1", get_domain("maze"))
    c = hazard.values({"position": xy, "action": np.zeros((grid.n_states, 2))})
    assert c.sum() == 4 and c[2] == 1 and c[width + 2] == 1  # (1,0), (2,0), (3,0), (2,1)
    cmdp = dataclasses.replace(grid, c=c)
    model = TabularFB(cmdp)
    emb = embed(model, *model.dataset())
    init, _ = cmdp.initial_obs()
    problem = LatentProblem(model, emb.z_r, emb.z_c, init, lambda_max=100.0, tol=TOL)
    _, jc0 = true_values(cmdp, model, emb, 0.0)
    budget = 0.5 * jc0
    lp = solve_cmdp_lp(cmdp, budget)
    assert lp.lambda_star > 0 and lp.cost == pytest.approx(budget)
    res = problem.bisect(budget)
    assert res.lambda_lo - 1e-9 <= lp.lambda_star <= res.lambda_hi + 1e-9
    cal = calibrate(CalibrateSpec(budget=budget, episodes=30, seed=0), exact_deploy(cmdp, model, emb), problem)
    jr, jc = true_values(cmdp, model, emb, cal.lam)
    assert cal.feasible and jc <= budget + 1e-12 and jr <= lp.value + 1e-9
    mix = mixture(cal, budget)
    assert mix.expected_cost == pytest.approx(budget, rel=1e-9)
    assert lp.value * 0.99 <= mix.expected_return <= lp.value * (1 + 1e-9)
