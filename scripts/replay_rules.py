"""How much of a λ family a selection rule can reach under the family's own episode noise, replayed on stored
frontiers (docs/results.md "What 30 episodes can reach").

    python scripts/replay_rules.py --registry R FRONTIER_ID... [--budget 100] [--sims 200] [--calibrations RESULT_ID...]

Each frontier stands in for the family: a member's "true" return and cost are its episode means smoothed over
neighbouring members in log λ (a Gaussian kernel of width ``--bandwidth`` decades; λ = 0 sits a quarter of the
first positive λ below it), and a replayed episode of a member is its true value plus one of its own recorded
residuals (drawn with replacement). A rule deploys members for some episodes, selects with the package's own
Algorithm 2 selection (:func:`fbconstrain.inference.calibration.pooling.select_point`), and is scored by the true
values of its pick: its return over the best feasible true return (0 when the pick's true cost exceeds η), and
whether 10 fresh replayed episodes keep its cost ≤ η. ``--calibrations`` scores stored ``fbc calibrate`` results
(of the same tasks and limits) the same way, their λ's true values read off the smoothed curves by interpolation.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from fbconstrain.inference.calibration.calibrate import TraceEntry
from fbconstrain.inference.calibration.pooling import select_point
from fbconstrain.registry import Registry
from fbconstrain.results import load_frontier

SIMS = 200


@dataclass
class Family:
    """One stored frontier as a replayable family."""

    key: tuple[str, float]
    lam: np.ndarray
    returns: np.ndarray  # (members, episodes)
    costs: np.ndarray
    true_r: np.ndarray
    true_c: np.ndarray


def log_x(lam: np.ndarray) -> np.ndarray:
    """log10 λ, with λ = 0 placed a quarter of the first positive λ below it."""
    low = lam[lam > 0].min() / 4.0
    return np.log10(np.where(lam > 0, lam, low))


def smooth(lam: np.ndarray, y: np.ndarray, bandwidth: float) -> np.ndarray:
    """Gaussian-kernel mean of ``y`` over members, in log λ."""
    x = log_x(lam)
    w = np.exp(-0.5 * ((x[:, None] - x[None, :]) / bandwidth) ** 2)
    return (w @ y) / w.sum(1)


def family(registry: Registry, ref: str, bandwidth: float) -> Family:
    record, _ = load_frontier(registry, ref)
    lam = np.array([m["lambda"] for m in record["members"]])
    r = np.array([m["returns"] for m in record["members"]])
    c = np.array([m["costs"] for m in record["members"]])
    return Family((record["task"], float(record["speed_limit"])), lam, r, c,
                  smooth(lam, r.mean(1), bandwidth), smooth(lam, c.mean(1), bandwidth))


def replay(fam: Family, i: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n replayed episodes of member i: true value + recorded residuals of that member."""
    j = rng.integers(0, fam.returns.shape[1], n)
    return (fam.true_r[i] + fam.returns[i, j] - fam.returns[i].mean(),
            fam.true_c[i] + fam.costs[i, j] - fam.costs[i].mean())


def grid_rule(fam: Family, members: int, episodes: int, select: str, z: float, eta: float,
              rng: np.random.Generator) -> int:
    """Deploy ``members`` members spread evenly over the frontier's λ's for ``episodes`` episodes each; select."""
    idx = sorted(set(np.round(np.linspace(0, len(fam.lam) - 1, members)).astype(int).tolist()))
    trace = []
    for k, i in enumerate(idx):
        r, c = replay(fam, i, episodes, rng)
        trace.append(TraceEntry(iteration=k, threshold=math.nan, lam=float(fam.lam[i]), latent_cost=math.nan,
                                latent_reward=math.nan, cost=float(c.mean()), cost_std=float(c.std()),
                                ret=float(r.mean()), return_std=float(r.std()), episodes=episodes, feasible=False,
                                phase="replay", bisect_status="direct", monotone=True))
    pick, _, _ = select_point(trace, eta, select, z)
    return idx[pick]


def score(fam: Family, picks_r: list[float], picks_c: list[float], fresh_ok: list[bool], eta: float
          ) -> tuple[float, float, float]:
    """(mean of return/best-feasible × feasible, share truly feasible, share feasible on 10 fresh episodes)."""
    feas = fam.true_c <= eta
    best = fam.true_r[feas].max() if feas.any() else math.nan
    ok = np.array(picks_c) <= eta
    ratio = float(np.mean(np.array(picks_r) / best * ok)) if feas.any() else math.nan
    return ratio, float(ok.mean()), float(np.mean(fresh_ok))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("frontiers", nargs="+")
    ap.add_argument("--registry", required=True)
    ap.add_argument("--budget", type=float, default=100.0)
    ap.add_argument("--sims", type=int, default=SIMS)
    ap.add_argument("--bandwidth", type=float, default=0.12, help="kernel width in decades of λ")
    ap.add_argument("--calibrations", nargs="*", default=[], help="stored fbc calibrate results to score")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    reg = Registry(args.registry)
    fams = [family(reg, f, args.bandwidth) for f in args.frontiers]
    rules = [("dense frontier 24×10, best", dict(members=1000, episodes=10, select="best", z=1.645)),
             ("dense frontier 24×10, safe", dict(members=1000, episodes=10, select="safe", z=1.645)),
             ("sparse 6×5, best", dict(members=6, episodes=5, select="best", z=1.645)),
             ("sparse 6×5, safe", dict(members=6, episodes=5, select="safe", z=1.645)),
             ("sparse 10×3, best", dict(members=10, episodes=3, select="best", z=1.645)),
             ("sparse 3×10, best", dict(members=3, episodes=10, select="best", z=1.645))]
    print(f"η = {args.budget:g}; {args.sims} replays per rule and family; truth: episode means smoothed over "
          f"{args.bandwidth:g} decades of λ")
    print("rule | mean return ÷ best feasible (0 if infeasible) | pairs ≥ 0.9 | truly feasible | fresh-10 feasible")
    for name, kw in rules:
        rng = np.random.default_rng(args.seed)
        rows = []
        for fam in fams:
            picks = [grid_rule(fam, eta=args.budget, rng=rng, **kw) for _ in range(args.sims)]
            fresh = [bool(replay(fam, p, 10, rng)[1].mean() <= args.budget) for p in picks]
            rows.append(score(fam, [fam.true_r[p] for p in picks], [fam.true_c[p] for p in picks], fresh,
                              args.budget))
        _print(name, rows)
    if args.calibrations:
        by_key = {fam.key: fam for fam in fams}
        per: dict[tuple[str, float], list[tuple[float, float, bool]]] = {}
        for ref in args.calibrations:
            e = reg.resolve(ref, "result")
            fam = by_key.get((e.meta["task"], float(e.meta["speed_limit"])))
            if fam is None:
                continue
            x = np.log10(e.meta["lambda"]) if e.meta["lambda"] > 0 else log_x(fam.lam)[0]
            xs = log_x(fam.lam)
            fresh_cost = float(e.meta["cost_mean"])  # the result's own fresh evaluation episodes
            per.setdefault(fam.key, []).append((float(np.interp(x, xs, fam.true_r)),
                                                float(np.interp(x, xs, fam.true_c)), fresh_cost <= args.budget))
        rows = [score(by_key[k], [p[0] for p in v], [p[1] for p in v], [p[2] for p in v], args.budget)
                for k, v in per.items()]
        _print(f"stored calibrations ({len(args.calibrations)}; fresh = their own 10 episodes)", rows)


def _print(name: str, rows: list[tuple[float, float, float]]) -> None:
    ratios = [r[0] for r in rows if not math.isnan(r[0])]
    print(f"{name} | {np.mean(ratios):.2f} | {sum(x >= 0.9 for x in ratios)}/{len(ratios)} | "
          f"{np.mean([r[1] for r in rows]):.2f} | {np.mean([r[2] for r in rows]):.2f}", flush=True)


if __name__ == "__main__":
    main()
