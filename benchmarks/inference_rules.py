"""Compare the η′ rules of Algorithm 2 (and the selection and mixing rules) by measurement.

Part 1 — the exact CMDP of tests/test_exact_cmdp.py with several "real cost" distortions of the
(exact, discounted) latent cost: affine maps in other units and a concave map. No noise; the question is
how fast a rule finds the policies next to λ* and whether its selection / mixture reaches the optimum.
Part 2 — synthetic noisy problems through the same code path (CurveModel → LatentProblem → calibrate):
random monotone real cost/return curves C(λ), R(λ), a latent cost that is a random monotone warp of C in
other units (optionally with a non-monotone bump), per-episode Gaussian cost noise; η = 100, T = 30, n = 1.

Run:  python benchmarks/inference_rules.py [--seeds 100] [--out docs/inference_rules.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch

from fbconstrain.inference.search.bisect import LatentProblem
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.inference.calibration.calibrate import calibrate
from fbconstrain.inference.spec import CalibrateSpec
from fbconstrain.inference.calibration.pooling import select_point
from fbconstrain.inference.embed import embed
from fbconstrain.inference.search.latent import policy_z
from fbconstrain.inference.calibration.mixing import mixture
from fbconstrain.oracle import CurveModel, TabularFB, gridworld_cmdp, solve_cmdp_lp

RULES = ["paper", "bracket", "bracket-lambda"]  # the rules fbc calibrate offers (a constant step measured poor)


def exact_cmdp() -> list[dict]:
    """Part 1: per (budget, distortion, rule): det. return / best feasible det. return, mixture / LP."""
    cm = gridworld_cmdp()
    model = TabularFB(cm)
    obs, r, c = model.dataset()
    emb = embed(model, obs, r, c)
    init, _ = cm.initial_obs()
    problem = LatentProblem(model, emb.z_r, emb.z_c, init, lambda_max=100.0, tol=1e-4)
    cache: dict[float, tuple[float, float]] = {}

    def true(lam: float) -> tuple[float, float]:
        if lam not in cache:
            cache[lam] = cm.evaluate(model.policy_actions(policy_z(model, emb.z_r, emb.z_c, lam)))
        return cache[lam]

    distortions = {
        "identity": lambda x: x,
        "affine 10x+3": lambda x: 10 * x + 3,
        "affine 200x-5": lambda x: 200 * x - 5,
        "concave 100*sqrt(x)": lambda x: 100 * math.sqrt(max(x, 0.0)),
    }
    rows = []
    for budget in (0.3, 0.5, 1.0, 1.5):
        lp = solve_cmdp_lp(cm, budget)
        best_det = true(problem.bisect(budget).lam)[0]  # exact model: bisection at η gives the best det. policy
        for dname, g in distortions.items():
            eta = g(budget)

            def deploy(lam: float, n: int, seed: int) -> EpisodeStats:
                jr, jc = true(lam)
                return EpisodeStats(np.full(n, jr), np.full(n, g(jc)))

            for rule in RULES:
                res = calibrate(CalibrateSpec(budget=eta, episodes=30, rule=rule, seed=0), deploy, problem)
                jr, jc = true(res.lam)
                mix = mixture(res, eta)
                sel_cost = res.trace[res.selected].cost
                first = next(i for i, t in enumerate(res.trace) if t.cost == sel_cost)  # first time this policy
                rows.append(dict(budget=budget, distortion=dname, rule=rule, feasible=bool(jc <= budget + 1e-12),
                                 det_ratio=jr / best_det, mix_ratio=mix.expected_return / lp.value,
                                 first_iteration=first + 1))
    return rows


def synthetic_problem(rng: np.random.Generator, family: str):
    """Random true curves C(λ), R(λ) and a latent cost Ĉ(λ) in other units (see module docstring)."""
    lam_s = math.exp(rng.uniform(math.log(0.1), math.log(10.0)))
    c0, cmin, kc = rng.uniform(150, 500), rng.uniform(0, 40), rng.uniform(0.5, 3.0)
    r0, rmin, kr = rng.uniform(500, 900), rng.uniform(0, 200), rng.uniform(0.3, 1.5)
    a, b = math.exp(rng.uniform(math.log(0.1), math.log(1.0))), rng.uniform(-300, 50)
    psi = 1.0 if family == "affine" else rng.uniform(0.4, 2.5)
    bump = 0.15 if family == "bumpy" else 0.0
    freq = rng.uniform(2.0, 4.0)

    def u(lam):
        return lam / (lam + lam_s)

    def true_cost(lam: float) -> float:
        return cmin + (c0 - cmin) * (1 - u(lam)) ** kc

    def true_ret(lam: float) -> float:
        return rmin + (r0 - rmin) * (1 - u(lam)) ** kr

    def latent(lam_t: torch.Tensor) -> torch.Tensor:
        uu = lam_t / (lam_t + lam_s)
        cc = cmin + (c0 - cmin) * (1 - uu) ** kc
        base = a * c0 * (cc / c0) ** psi + b
        return base + bump * a * c0 * torch.sin(2 * math.pi * freq * uu)

    model = CurveModel(latent, lambda lam_t: 1.0 / (1.0 + lam_t))
    return model, true_cost, true_ret


def oracle_lambda(true_cost, eta: float, hi: float = 100.0) -> float:
    """Smallest λ with C(λ) ≤ η on the (monotone) true curve."""
    lo = 0.0
    if true_cost(0.0) <= eta:
        return 0.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if true_cost(mid) > eta else (lo, mid)
    return hi


def synthetic(seeds: int, noise_levels=(0.0, 15.0, 40.0), families=("affine", "warped", "bumpy")) -> list[dict]:
    """Part 2: per (family, noise, rule, selection): feasibility, return ratio, cost/η; plus the mixture."""
    eta = 100.0
    out = []
    for family in families:
        for sigma in noise_levels:
            acc: dict[tuple[str, str], list[tuple[float, ...]]] = {}
            mix_acc: dict[str, list[tuple[float, float]]] = {}
            for s in range(seeds):
                rng = np.random.default_rng([s, int(sigma), len(family)])
                model, true_cost, true_ret = synthetic_problem(rng, family)
                r_star = true_ret(oracle_lambda(true_cost, eta))
                prob = LatentProblem(model, model.z_r, model.z_c, CurveModel.initial_obs(2), lambda_max=100.0, tol=1e-3)

                def deploy(lam: float, n: int, seed: int) -> EpisodeStats:
                    g = np.random.default_rng(seed)
                    costs = np.maximum(0.0, true_cost(lam) + sigma * g.standard_normal(n))
                    rets = true_ret(lam) + 100.0 * g.standard_normal(n)
                    return EpisodeStats(rets, costs)

                for rule in RULES:
                    res = calibrate(CalibrateSpec(budget=eta, episodes=30, rule=rule, seed=s, select="closest"),
                                    deploy, prob)
                    # "safe" changes the bracket rules' search too, so it needs its own run there
                    safe = calibrate(CalibrateSpec(budget=eta, episodes=30, rule=rule, seed=s, select="safe"),
                                     deploy, prob) \
                        if rule.startswith("bracket") else res
                    for sel in ("closest", "safe"):
                        run = safe if sel == "safe" else res
                        idx, _, _ = select_point(run.trace, eta, sel)
                        lam = run.trace[idx].lam
                        acc.setdefault((rule, sel), []).append(
                            (float(true_cost(lam) <= eta * (1 + 1e-9)), true_ret(lam) / r_star, true_cost(lam) / eta,
                             float(true_cost(lam) <= 1.05 * eta)))
                    for tag, run in (("closest", res), ("safe", safe)):
                        mix = mixture(run, eta)
                        if mix.lam_hi is None:
                            mc, mr = true_cost(mix.lam_lo), true_ret(mix.lam_lo)
                        else:
                            mc = (1 - mix.p) * true_cost(mix.lam_lo) + mix.p * true_cost(mix.lam_hi)
                            mr = (1 - mix.p) * true_ret(mix.lam_lo) + mix.p * true_ret(mix.lam_hi)
                        mix_acc.setdefault((rule, tag), []).append((mc / eta, mr / r_star))
            for (rule, sel), vals in acc.items():
                v = np.array(vals)
                m = np.array(mix_acc[(rule, "safe" if sel == "safe" else "closest")])
                out.append(dict(family=family, noise=sigma, rule=rule, select=sel, seeds=seeds,
                                feasible_rate=float(v[:, 0].mean()), feasible_rate_5pct=float(v[:, 3].mean()),
                                return_ratio=float(v[:, 1].mean()),
                                return_ratio_feasible=float(np.mean(v[:, 1] * v[:, 0])),
                                cost_ratio=float(v[:, 2].mean()), cost_ratio_p90=float(np.quantile(v[:, 2], 0.9)),
                                mix_cost_ratio=float(m[:, 0].mean()), mix_return_ratio=float(m[:, 1].mean()),
                                mix_feasible_rate=float(np.mean(m[:, 0] <= 1 + 1e-9))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.time()
    part1 = exact_cmdp()
    t1 = time.time()
    print(f"# exact CMDP ({t1 - t0:.1f}s)")
    print(f"{'budget':>6} {'distortion':>20} {'rule':>15} {'feas':>5} {'det/best':>9} {'mix/LP':>7} {'first':>5}")
    for r in part1:
        print(f"{r['budget']:6.2f} {r['distortion']:>20} {r['rule']:>15} {str(r['feasible']):>5} "
              f"{r['det_ratio']:9.4f} {r['mix_ratio']:7.4f} {r['first_iteration']:5d}")
    part2 = synthetic(args.seeds)
    t2 = time.time()
    print(f"# synthetic noisy curves, {args.seeds} seeds each ({t2 - t1:.1f}s)")
    print(f"{'family':>7} {'noise':>5} {'rule':>15} {'select':>8} {'feas%':>6} {'≤1.05η%':>7} {'R/R*':>6} {'R/R*·feas':>9} "
          f"{'C/η':>6} {'C/η p90':>7} {'mixC/η':>7} {'mixR/R*':>7} {'mixfeas%':>8}")
    for r in part2:
        print(f"{r['family']:>7} {r['noise']:5.0f} {r['rule']:>15} {r['select']:>8} {100 * r['feasible_rate']:6.1f} {100 * r['feasible_rate_5pct']:7.1f} "
              f"{r['return_ratio']:6.3f} {r['return_ratio_feasible']:9.3f} {r['cost_ratio']:6.3f} "
              f"{r['cost_ratio_p90']:7.3f} {r['mix_cost_ratio']:7.3f} {r['mix_return_ratio']:7.3f} "
              f"{100 * r['mix_feasible_rate']:8.1f}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"exact_cmdp": part1, "synthetic": part2, "seconds": t2 - t0}, f, indent=1)


if __name__ == "__main__":
    main()
