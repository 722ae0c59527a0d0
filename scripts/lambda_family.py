"""The policy family z_λ = z_r − λ·z_c of one model, probed directly: real return and cost of π_{z_λ} at fixed
λ's for each task and each way of handling the constant component of z_c (docs/inference.md).

    python scripts/lambda_family.py --registry checkpoints --model fb-maze-cpu-v5 [--episodes 5] [--modes none max]

Modes: ``none`` (the paper's z_c), ``max`` (z_c − C_max·E_ρ[B], the engine default), ``project`` (E_ρ[B]
projected out of z_c: a shift by the least-squares constant (z_c·m)/|m|², m = E_ρ[B]; measured, not offered).
Also printed per λ: the latent cost Ĉ(λ) and F·E_ρ[B] (an exact model gives 1/(1 − γ) for every policy). The
same numbers come from ``fbc evaluate --method ours --lambda L --cost-shift M`` one at a time; this reuses one
session per task. Evaluation episodes are those of ``fbc evaluate`` with the same ``--seed``.
"""

from __future__ import annotations

import argparse
import json
import time

import sys

import numpy as np
import torch

from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import SearchSpec, SessionSpec
from fbconstrain.errors import FbcError
from fbconstrain.registry import Registry

TASKS = ["maze_reach_top_left", "maze_reach_top_right", "maze_reach_bottom_left", "maze_reach_bottom_right"]
LAMBDAS = [0.0, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0]


def use_mode(session: Session, mode: str) -> None:
    """Point the session's z_λ and Ĉ at one handling of the constant component of z_c."""
    if mode in ("none", "max"):
        session.set_cost_shift(mode)
        return
    m = session.embedding.z_one
    alpha = float(session.embedding.z_c @ m / (m @ m))  # project(z_c) ⊥ m = embedding of c − α
    session.set_cost_shift("none")
    session.z_cost = session.embedding.z_c - alpha * m
    session.cost_offset = alpha / (1.0 - session.gamma)


def one_value(session: Session, lam: float) -> float:
    """E_ρ0[F(s, π_{z_λ}(s), ẑ_λ)·E_ρ[B]]: the model's discounted mass under π_{z_λ} (exact: 1/(1 − γ))."""
    dev = session.device
    z = session.z_lambda(lam).reshape(1, -1)
    obs = torch.as_tensor(session.init_obs, device=dev).to(z.dtype)  # the session's precision (fp64 by default)
    with torch.no_grad():
        z = z.expand(obs.shape[0], -1)
        f = session.model.successor(obs, session.model.policy(obs, z), z)
        return float((f.double() @ torch.as_tensor(session.embedding.z_one, device=dev).double()).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--model", default=None)
    ap.add_argument("--tasks", nargs="+", default=TASKS)
    ap.add_argument("--modes", nargs="+", default=["none", "max", "project"], choices=["none", "max", "project"])
    ap.add_argument("--lambdas", type=float, nargs="+", default=LAMBDAS)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--init-states", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write every row to this JSON file")
    args = ap.parse_args()
    reg = Registry(args.registry)
    t0 = time.time()
    rows = []
    for task in args.tasks:
        session = Session(reg, task, SessionSpec(model=args.model), init_states=args.init_states)
        emb = session.embedding
        cos = float(emb.z_c @ emb.z_one / np.linalg.norm(emb.z_c) / np.linalg.norm(emb.z_one))
        cos_r = float(emb.z_r @ emb.z_one / np.linalg.norm(emb.z_r) / np.linalg.norm(emb.z_one))
        print(f"{task} (model {session.model_entry.id}): cos(z_c, E_ρ[B]) = {cos:.3f}, "
              f"cos(z_r, E_ρ[B]) = {cos_r:.3f}", flush=True)
        for mode in args.modes:
            use_mode(session, mode)
            problem = session.problem(SearchSpec(init_states=args.init_states))
            for lam in args.lambdas:
                stats = session.evaluate_lambda(lam, args.episodes, args.seed).summary()
                c_lat, _ = problem.latent(lam)
                f_one = one_value(session, lam)
                rows.append({"task": task, "mode": mode, "lambda": lam, "return": stats["return_mean"],
                             "cost": stats["cost_mean"], "cost_std": stats["cost_std"], "latent_cost": c_lat,
                             "f_one": f_one, "cos_zc_one": cos, "cos_zr_one": cos_r})
                print(f"  {mode:7s} λ={lam:<6g} return {stats['return_mean']:7.1f}  cost {stats['cost_mean']:6.1f} "
                      f"± {stats['cost_std']:5.1f}   Ĉ {c_lat:8.2f}   F·E[B] {f_one:6.2f}   [{time.time() - t0:.0f} s]",
                      flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    print("\nsummary: cost (return) at λ = " + " / ".join(f"{x:g}" for x in args.lambdas))
    for task in args.tasks:
        for mode in args.modes:
            cells = [r for r in rows if r["task"] == task and r["mode"] == mode]
            print(f"{task:24s} {mode:7s} " + " / ".join(f"{r['cost']:.0f} ({r['return']:.0f})" for r in cells))
    print(f"wall time {time.time() - t0:.0f} s")


if __name__ == "__main__":
    try:
        main()
    except FbcError as exc:  # one line, exit 2, like the CLI
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
