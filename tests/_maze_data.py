"""Shared test data: small real maze datasets written straight through ``create_dataset``."""

import numpy as np

from fbconstrain.data.dataset import create_dataset
from fbconstrain.envs import flatten_obs, make_env
from fbconstrain.registry import Registry


def maze_rollouts(reg: Registry, episodes: int = 4, length: int = 250, seed: int = 0) -> str:
    """A small real maze dataset: random actions held for 1–20 steps, from the task's own resets."""
    rng = np.random.default_rng(seed)
    env = make_env("maze_reach_top_left", seed)
    with create_dataset(reg, "maze", episode_length=length, spec={"test": "maze_rollouts"}, seed=seed,
                        meta={"agent": "random-hold"}) as (ds_id, writer, _meta):
        for _ in range(episodes):
            ts = env.reset()
            obs, act, phys = [flatten_obs(ts.observation)], [np.zeros(2, np.float32)], [env.physics.get_state()]
            a, hold = np.zeros(2), 0
            for _t in range(length):
                if hold == 0:
                    a, hold = rng.uniform(-1, 1, 2), int(rng.integers(1, 21))
                hold -= 1
                ts = env.step(a)
                obs.append(flatten_obs(ts.observation))
                act.append(a.astype(np.float32))
                phys.append(env.physics.get_state())
            writer.append(np.stack(obs), np.stack(act), np.stack(phys), np.ones(length + 1, np.float32))
    return ds_id
