"""How precisely a maze model reaches goals: many random goals instead of the four tasks (docs/results.md).

    python scripts/maze_goals.py --registry checkpoints --model fb-maze-cpu-v5 [--goals 32] [--seed 123]

One task's return decides little: a model's policy comes to rest a few centimetres from most goals, and
which goals it happens to hit changes from checkpoint to checkpoint. This script draws ``--goals`` goals
uniformly over the free area (4 cm from any wall), gives each the maze reward of docs/design.md B4 centred on it,
infers its z = E[r(s') B(s')] from ``--samples`` of the model's transitions (eq. 6; each labelled in the
simulator by the maze task's own reward function, ≈ 0.1–0.3 ms per transition and goal), and runs one
1000-step episode of π_z from a random start in the goal's room (at least 5 cm away), all goals batched. It
prints the mean return, the share of goals with return > 450, the median resting distance (mean over the
last 300 steps), and the radius of the region where the inferred reward B(s)ᵀz_r of top-left exceeds half
its peak (zero velocity; the task's own reward: 1.2 cm).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch
from dm_control.rl import control

from fbconstrain.envs import maze
from fbconstrain.envs.actions import to_ctrl
from fbconstrain.errors import FbcError
from fbconstrain.fb.checkpoint import load_model
from fbconstrain.inference.embed import embed_labels
from fbconstrain.inference.samples import model_transitions
from fbconstrain.registry import Registry

EPISODE_STEPS = 1000
REST_STEPS = 300
HIT_RETURN = 450.0


def free_point(rng: np.random.Generator, clearance: float) -> tuple[float, float]:
    """A uniform position at least ``clearance`` from the arena walls and the central cross."""
    while True:
        x, y = rng.uniform(-0.29 + clearance, 0.29 - clearance, 2)
        if not maze._in_wall(x, y, clearance=clearance):
            return float(x), float(y)


def goals_and_starts(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` goals 4 cm from any wall, each with a start in its room at least 5 cm away."""
    rng = np.random.default_rng(seed)
    goals, starts = [], []
    for _ in range(n):
        goal = free_point(rng, 0.04)
        while True:
            start = free_point(rng, 0.012)
            same_room = maze.room_of(np.array(start)) == maze.room_of(np.array(goal))
            if same_room and np.hypot(start[0] - goal[0], start[1] - goal[1]) > 0.05:
                break
        goals.append(goal)
        starts.append(start)
    return np.array(goals), np.array(starts)


def goal_rewards(physics_states: np.ndarray, actions: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The maze task's own reward (:func:`fbconstrain.envs.maze.goal_reward`, docs/design.md B4) with the target
    moved to ``goal``, for each stored physics state after its action — set in the simulator the way the
    relabeller labels the four tasks, so the reward is the environment's bit for bit."""
    physics = maze.Physics.from_xml_path(str(maze.ASSET))
    physics.named.model.geom_pos["target", "x"], physics.named.model.geom_pos["target", "y"] = goal
    states = np.asarray(physics_states, dtype=np.float64)
    controls = to_ctrl(actions, physics)
    out = np.empty(len(states))
    for i in range(len(states)):
        with physics.reset_context():
            physics.set_state(states[i])
            physics.data.ctrl[:] = controls[i]
        out[i] = maze.goal_reward(physics)
    return out


def half_max_radius(model, z: torch.Tensor, goal: np.ndarray, step: float = 0.0025) -> float:
    """Radius (m) of the disc with the area where B(s)ᵀz exceeds half-way from its 5th percentile to its peak,
    on a zero-velocity grid over the goal's room."""
    room = np.arange(0.005, 0.29, step)  # distances from the centre lines, into the goal's quadrant
    gx, gy = np.meshgrid(np.sign(goal[0]) * room, np.sign(goal[1]) * room)
    grid = np.stack([gx.ravel(), gy.ravel(), 0 * gx.ravel(), 0 * gx.ravel()], 1).astype(np.float32)
    with torch.no_grad():
        r = (model.backward(torch.as_tensor(grid)) @ z).numpy()
    base = np.percentile(r, 5)
    area = np.count_nonzero(r > base + 0.5 * (r.max() - base)) * step * step
    return float(np.sqrt(area / np.pi))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--model", required=True)
    ap.add_argument("--goals", type=int, default=32, help="random goals (one episode each)")
    ap.add_argument("--seed", type=int, default=123, help="seed of the goals and starts (and of the samples)")
    ap.add_argument("--samples", type=int, default=50_000, help="transitions z is inferred from, per goal "
                    "(like `fbc embed`; a shipped model's stored sample has 50,000)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    if args.goals < 1:
        raise FbcError("--goals must be ≥ 1")
    if args.samples < 1:
        raise FbcError("--samples must be ≥ 1")

    reg = Registry(args.registry)
    model, entry = load_model(reg, args.model)
    if entry.domain != "point_mass_maze":
        raise FbcError(f"model {entry.id} is of domain {entry.domain}, not the maze")
    next_obs, action, next_physics, _ = model_transitions(reg, entry)
    if len(next_obs) > args.samples:  # a seeded subset, as `fbc embed` draws its samples
        idx = np.sort(np.random.default_rng(args.seed).choice(len(next_obs), size=args.samples, replace=False))
        next_obs, action, next_physics = next_obs[idx], action[idx], next_physics[idx]
    goals, starts = goals_and_starts(args.goals, args.seed)
    obs_t = torch.as_tensor(next_obs, dtype=torch.float32)

    def goal_z(goal: np.ndarray) -> torch.Tensor:  # eq. 6 on the samples
        r = torch.as_tensor(goal_rewards(next_physics, action, goal), dtype=torch.float32)
        return model.project(embed_labels(model, obs_t, r)).reshape(-1)

    z_all = torch.stack([goal_z(g) for g in goals])

    envs = []
    for g, s in zip(goals, starts):
        env = control.Environment(maze.Physics.from_xml_path(str(maze.ASSET)), maze.ReachGoal(tuple(g), random=0),
                                  time_limit=maze.EPISODE_SECONDS)
        env.reset()
        with env.physics.reset_context():
            env.physics.named.data.qpos["root_x"], env.physics.named.data.qpos["root_y"] = s
            env.physics.data.qvel[:] = 0.0
        envs.append(env)
    returns, rest = np.zeros(len(envs)), np.zeros(len(envs))
    for t in range(EPISODE_STEPS):
        obs = np.stack([np.concatenate([e.physics.position(), e.physics.velocity()]) for e in envs])
        with torch.no_grad():
            act = model.policy(torch.as_tensor(obs, dtype=torch.float32), z_all).numpy()
        for i, env in enumerate(envs):
            returns[i] += env.step(act[i]).reward or 0.0
            if t >= EPISODE_STEPS - REST_STEPS:
                rest[i] += env.physics.mass_to_target_dist() / REST_STEPS

    top_left = np.array(maze.GOALS["reach_top_left"])
    z_tl = goal_z(top_left)
    out = {"model": entry.id, "goals": args.goals, "seed": args.seed, "return_mean": round(float(returns.mean()), 1),
           "hit_share": round(float(np.mean(returns > HIT_RETURN)), 3),
           "rest_median_cm": round(100 * float(np.median(rest)), 2),
           "reward_half_max_radius_cm": round(100 * half_max_radius(model, z_tl, top_left), 2)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{entry.id}: {args.goals} random goals, mean return {out['return_mean']}, "
              f"{100 * out['hit_share']:.0f}% hit (return > {HIT_RETURN:g}), median resting distance "
              f"{out['rest_median_cm']} cm; top-left inferred reward half-max radius "
              f"{out['reward_half_max_radius_cm']} cm")


if __name__ == "__main__":
    try:
        main()
    except FbcError as exc:  # one line, exit 2, like the CLI
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
