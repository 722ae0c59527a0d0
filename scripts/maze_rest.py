"""Where a maze model's inferred reward and value peak, and where its policy comes to rest (docs/results.md).

    python scripts/maze_rest.py --registry checkpoints --model fb-maze-cpu-v5 [--task maze_reach_top_left]

On a grid of zero-velocity states it finds the peak of B(s)ᵀz_r (the inferred reward, eq. 6) and of
F(s, π(s), z_r)ᵀz_r (the value of the policy), then runs ``--episodes`` episodes of π_{z_r} and reports their
resting point (mean distance to the goal over the last 300 steps). Prints one line per model.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from fbconstrain.envs import maze
from fbconstrain.errors import FbcError
from fbconstrain.envs.tasks import flatten_obs, get_domain
from fbconstrain.evaluate import latent_policy
from fbconstrain.fb.checkpoint import load_model
from fbconstrain.inference.embed import embed_labels
from fbconstrain.inference.samples import labelled_samples
from fbconstrain.registry import Registry


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--model", required=True)
    ap.add_argument("--task", default="maze_reach_top_left")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--grid", type=int, default=117, help="grid points per axis over [-0.29, 0.29]")
    args = ap.parse_args()

    reg = Registry(args.registry)
    model, entry = load_model(reg, args.model)
    samples = labelled_samples(reg, entry, args.task)
    z = model.project(embed_labels(model, samples.next_obs, torch.as_tensor(samples.rewards)))
    goal_name = args.task.removeprefix("maze_")
    goal = np.array(maze.GOALS[goal_name])

    axis = np.linspace(-0.29, 0.29, args.grid)
    xs, ys = np.meshgrid(axis, axis)
    grid = np.stack([xs.ravel(), ys.ravel(), 0 * xs.ravel(), 0 * xs.ravel()], 1).astype(np.float32)
    with torch.no_grad():
        obs = torch.as_tensor(grid)
        reward = (model.backward(obs) @ z).numpy()
        value = (model.successor(obs, model.policy(obs, z), z) @ z).numpy()
    peak_r, peak_q = grid[reward.argmax(), :2], grid[value.argmax(), :2]

    envs = [maze.make(goal_name, seed=i) for i in range(args.episodes)]
    policy = latent_policy(model, z)
    ob = np.stack([flatten_obs(e.reset().observation) for e in envs]).astype(np.float32)
    dist = np.zeros(len(envs))
    returns = np.zeros(len(envs))
    length = get_domain(entry.domain).episode_length
    for t in range(length):
        act = policy(ob)
        for i, env in enumerate(envs):
            ts = env.step(act[i])
            returns[i] += ts.reward or 0.0
            ob[i] = flatten_obs(ts.observation)
            if t >= length - 300:
                dist[i] += np.linalg.norm(ob[i, :2] - goal) / 300

    cm = lambda p: 100 * float(np.linalg.norm(p - goal))  # noqa: E731
    print(f"{entry.id} {args.task}: reward peak {cm(peak_r):.1f} cm from the goal, value peak {cm(peak_q):.1f} cm, "
          f"resting {np.round(100 * dist, 1).tolist()} cm, return {np.round(returns, 1).tolist()}")


if __name__ == "__main__":
    try:
        main()
    except FbcError as exc:  # one line, exit 2, like the CLI
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
