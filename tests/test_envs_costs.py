"""The cost library (envs/costs.py): every built-in cost on every domain relabels a stored row to exactly the live
step's cost, through the paths the product runs (RolloutPool's per-step costs, Relabeller's rows); parsing and
its refusals; a user's callable validated on load."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fbconstrain.envs import get_domain, make_env
from fbconstrain.envs.costs import (
    KINDS, StepCosts, canonical_spec, feature_table, parse_cost, resolve_cost, stored_cost,
)
from fbconstrain.envs.relabel import Relabeller
from fbconstrain.errors import SpecError
from fbconstrain.evaluate import RolloutPool
from fbconstrain.seeds import episode_seed

TASKS = {"walker": "walker_walk", "quadruped": "quadruped_roll", "maze": "maze_reach_top_right"}
GAP = (0.0, 0.24)  # the maze's top doorway between the top-left and top-right rooms


def _policy(domain, seed: int = 0):
    """A deterministic, state-dependent policy (so a replay of the pool's episode takes the same actions)."""
    w = np.random.default_rng(seed).normal(size=(domain.obs_dim, domain.act_dim))

    def act(obs: np.ndarray) -> np.ndarray:
        return np.tanh(np.asarray(obs, dtype=np.float64) @ w + 0.3).astype(np.float32)

    return act


def _rollout(short: str, steps: int, seed: int = 3):
    """States after each action, the actions, and every feature read live after each step."""
    domain = get_domain(short)
    env = make_env(TASKS[short], seed)
    env.reset()
    if short == "maze":  # start in the doorway so the mass moves between rooms
        with env.physics.reset_context():
            env.physics.data.qpos[:] = GAP
    rng = np.random.default_rng(seed)
    table = feature_table(domain)
    states, actions, feats = [], [], {k: [] for k in table}
    for _ in range(steps):
        a = rng.uniform(-1, 1, domain.act_dim).astype(np.float32)
        env.step(a)
        states.append(env.physics.get_state().copy())
        actions.append(a)
        for k, f in table.items():
            feats[k].append(f(env.physics))
    return env, np.array(states), np.array(actions), {k: np.asarray(v, dtype=np.float64) for k, v in feats.items()}


def _median_specs(short: str, feats: dict, actions: np.ndarray) -> list[str]:
    """A spec of every built-in kind of the domain, its threshold at the rollout's median (both 0 and 1 occur)."""
    med = lambda x: float(np.median(x))  # noqa: E731
    specs = [f"velocity:{med(feats['speed'])}", f"effort:{med(np.mean(np.square(actions.astype(np.float64)), 1))}"]
    if short in ("walker", "quadruped"):
        tilt = np.degrees(np.arccos(np.clip(feats["upright"], -1, 1)))
        specs += [f"height:{med(feats['height'])}", f"tilt:{med(tilt)}"]
    else:
        dist = np.linalg.norm(feats["position"] - np.array(GAP), axis=1)
        specs += ["region:top_right", f"disc:{GAP[0]},{GAP[1]},{med(dist)}"]
    return specs


@pytest.mark.parametrize("short", ["walker", "quadruped", "maze"])
def test_every_builtin_cost_relabels_a_row_to_the_live_cost_exactly(short):
    domain = get_domain(short)
    env, states, actions, feats = _rollout(short, steps=120)
    specs = _median_specs(short, feats, actions)
    assert {s.split(":")[0] for s in specs} == {k for k, v in KINDS.items() if v.domains is None or short in v.domains}
    for spec in specs:
        cost = parse_cost(spec, domain)
        # live: the per-step costs RolloutPool adds up, replayed on a fresh environment with the same actions
        live_env = make_env(TASKS[short], 3)
        live_env.reset()
        if short == "maze":
            with live_env.physics.reset_context():
                live_env.physics.data.qpos[:] = GAP
        step_costs = StepCosts(cost)
        live = []
        for a in actions:
            live_env.step(a)
            live.append(step_costs([live_env.physics], a[None])[0])
        _, relabelled = Relabeller(TASKS[short], cost).reward_cost(states, actions)
        np.testing.assert_array_equal(relabelled, np.array(live), err_msg=spec)
        assert 0 < relabelled.mean() < 1, f"{spec} should take both values on this rollout"


@pytest.mark.parametrize("short", ["walker", "maze"])
def test_rollout_pool_episode_cost_is_the_sum_of_relabelled_rows(short):
    """RolloutPool.run (the product's rollout) against a replay of its episode relabelled row by row."""
    domain = get_domain(short)
    cost = parse_cost("effort:0.4" if short == "walker" else "region:top_left", domain)
    policy = _policy(domain)
    stats = RolloutPool(TASKS[short], cost, batch=2).run(policy, 2, seed=5)
    env = make_env(TASKS[short], seed=0)
    env.task.random.seed(episode_seed(5, 1))  # episode 1 of the call, as the pool seeds it
    obs = env.reset().observation
    from fbconstrain.envs import flatten_obs

    o = flatten_obs(obs)
    states, actions = [], []
    for _ in range(domain.episode_length):
        a = policy(o[None])[0]
        ts = env.step(a)
        states.append(env.physics.get_state().copy())
        actions.append(a)
        o = flatten_obs(ts.observation)
    _, c = Relabeller(TASKS[short], cost).reward_cost(np.array(states), np.array(actions))
    assert stats.costs[1] == c.sum() and stats.speed_limit is None


def test_velocity_is_the_default_and_speed_limit_its_shorthand():
    walker = get_domain("walker")
    assert resolve_cost(walker).spec == "velocity:1.2" and resolve_cost(walker).speed_limit == 1.2
    assert resolve_cost(walker, speed_limit=0.9).spec == resolve_cost(walker, "velocity:0.90").spec == "velocity:0.9"
    assert resolve_cost(walker, "VELOCITY").spec == "velocity:1.2"  # the domain's limit
    with pytest.raises(SpecError, match="not both"):
        resolve_cost(walker, "height:1", 1.0)


def test_stored_objects_without_a_cost_read_as_velocity():
    assert stored_cost({"speed_limit": 0.014}) == "velocity:0.014"
    assert stored_cost({"speed_limit": 1.2, "cost": "height:1.1"}) == "height:1.1"
    assert stored_cost({"speed_limit": None}) is None and stored_cost({"speed_limit": math.nan}) is None
    assert canonical_spec("disc:0.10,0.1,.05") == "disc:0.1,0.1,0.05" and canonical_spec("Region:TOP_LEFT") == \
        "region:top_left"


@pytest.mark.parametrize("spec,words", [
    ("height:1", "defined for walker, quadruped, not maze"),
    ("tilt:1", "defined for walker, quadruped, not maze"),
    ("region:kitchen", "unknown region 'kitchen'"),
    ("disc:0,0", "takes 3 parameters X,Y,R"),
    ("disc:0,0,-1", "radius R must be > 0"),
    ("effort:1.5", "E must lie in [0, 1)"),
    ("velocity:0", "finite number > 0"),
    ("velocity:nan", "finite"),
    ("veloc:1", "unknown cost 'veloc:1': no built-in cost 'veloc'"),
    ("nosuchcost", "unknown cost 'nosuchcost'"),
    ("", "must not be empty"),
])
def test_bad_cost_specs_are_one_line_errors(spec, words):
    with pytest.raises(SpecError) as exc:
        parse_cost(spec, get_domain("maze"))
    assert words in str(exc.value) and "\n" not in str(exc.value)


USER_COSTS = '''
import numpy as np

def tall_and_fast(f, height=1.0, limit=1.0):
    """1 when the torso is above `height` m while moving faster than `limit` m/s."""
    return ((f["height"] > height) & (f["speed"] > limit)).astype(float)
tall_and_fast.reads = ("height", "speed")

def raises(f):
    raise RuntimeError("boom")

def nan(f):
    return np.full(len(f["action"]), np.nan)

def wrong_shape(f):
    return np.zeros((len(f["action"]), 2))

def too_big(f):
    return np.full(len(f["action"]), 2.0)

def contact(f):
    return np.zeros(len(f["action"]))
contact.reads = ("contact_force",)

def unknown(f):
    return np.zeros(len(f["action"]))
unknown.reads = ("wind",)
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_costs_mod.py").write_text(USER_COSTS)
    monkeypatch.chdir(tmp_path)
    yield "my_costs_mod"
    import sys

    sys.modules.pop("my_costs_mod", None)


def test_a_user_cost_is_imported_with_its_parameters_and_relabels_exactly(user_module):
    walker = get_domain("walker")
    cost = parse_cost(f"{user_module}:tall_and_fast:1.1,0.5", walker)
    assert cost.spec == f"{user_module}:tall_and_fast:1.1,0.5" and cost.kind == "user"
    assert cost.key.startswith(cost.spec + "#") and cost.reads == ("height", "speed")
    env, states, actions, feats = _rollout("walker", steps=60)
    _, c = Relabeller("walker_walk", cost).reward_cost(states, actions)
    np.testing.assert_array_equal(c, ((feats["height"] > 1.1) & (feats["speed"] > 0.5)).astype(float))


@pytest.mark.parametrize("name,words", [
    ("raises", "raised RuntimeError: boom"),
    ("nan", "non-finite value"),
    ("wrong_shape", "returned shape"),
    ("too_big", "must lie in [0, 1]"),
    ("contact", "cannot be relabelled"),
    ("unknown", "does not offer"),
    ("missing", "has no callable 'missing'"),
])
def test_a_bad_user_cost_is_refused_on_load_in_one_line(user_module, name, words):
    with pytest.raises(SpecError) as exc:
        parse_cost(f"{user_module}:{name}", get_domain("walker"))
    assert words in str(exc.value) and f"{user_module}:{name}" in str(exc.value) and "\n" not in str(exc.value)


def test_an_entry_point_cost_is_found_by_name(monkeypatch):
    """A package publishing ``[project.entry-points."fbconstrain.costs"] slow = "pkg:fn"`` is posed as --cost slow:P."""
    import importlib.metadata

    from fbconstrain.envs import costs

    def slow(f, limit):
        return (f["speed"] < limit).astype(float)

    ep = importlib.metadata.EntryPoint(name="slow", value="pkg:slow", group=costs.ENTRY_POINT_GROUP)
    monkeypatch.setattr(importlib.metadata.EntryPoint, "load", lambda self: slow)
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: [ep] if group == costs.ENTRY_POINT_GROUP
                        else [])
    cost = parse_cost("slow:0.5", get_domain("walker"))
    assert cost.spec == "slow:0.5" and cost.kind == "user"
    feats = {k: np.zeros(3) for k in ("speed", "height", "upright")} | {"action": np.zeros((3, 6)),
                                                                        "state": np.zeros((3, 18)),
                                                                        "qpos": np.zeros((3, 9)), "qvel": np.zeros((3, 9))}
    feats["speed"] = np.array([0.1, 0.6, 0.4])
    np.testing.assert_array_equal(cost.values(feats), [1.0, 0.0, 1.0])
