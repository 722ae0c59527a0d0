"""Reward-free collection: ExORL layout, the transition convention, determinism, hold, RND, summaries, cleanup."""

import multiprocessing as mp
import queue
from pathlib import Path

import numpy as np
import pytest

from fbconstrain import __version__
from fbconstrain.data.collect import (
    CollectSpec, _held_actions, _reraise, _worker_main, collect, iter_episodes, resolve_workers,
)
from fbconstrain.data.dataset import load_dataset
from fbconstrain.data.rnd import RNDConfig
from fbconstrain.envs.maze import ROOMS
from fbconstrain.data.summary import strided_rows, summarize_arrays, summarize_dataset, summary_stride
from fbconstrain.envs.relabel import Relabeller
from fbconstrain.envs.tasks import flatten_obs, get_domain, make_domain_env
from fbconstrain.errors import UnknownTaskError
from fbconstrain.registry import Registry

ARRAYS = ("observation", "action", "physics", "discount")


def _arrays(reg, ds_id):
    ds = load_dataset(reg, ds_id)
    return {k: getattr(ds, k) for k in ARRAYS}, ds


def _registry_files(root):
    return sorted(p.name for p in root.rglob("*") if p.is_file())


def test_layout_meta_and_transition_convention(tmp_path):
    reg = Registry(tmp_path)
    res = collect(reg, CollectSpec(domain="maze", episodes=2, seed=3, workers=1))
    arrays, ds = _arrays(reg, res.id)
    assert arrays["observation"].shape == (2, 1001, 4) and arrays["observation"].dtype == np.float32
    assert arrays["action"].shape == (2, 1001, 2) and arrays["action"].dtype == np.float32
    assert arrays["physics"].shape == (2, 1001, 4) and arrays["physics"].dtype == np.float64
    assert arrays["discount"].shape == (2, 1001) and np.all(arrays["discount"] == 1.0)
    assert np.all(arrays["action"][:, 0] == 0.0)  # row 0 is ExORL's dummy action
    assert np.all(np.abs(arrays["action"][:, 1:]) <= 1.0) and arrays["action"][:, 1:].std() > 0.5
    # maze observation = [x, y, vx, vy] = qpos | qvel, so it must agree with the stored physics state
    np.testing.assert_allclose(arrays["observation"], arrays["physics"].astype(np.float32))

    # Replaying the stored actions from the stored start state reproduces every stored row:
    # physics[t] / observation[t] are the state after action[t] (docs/design.md B3).
    env = make_domain_env("maze", seed=0)
    env.reset()
    with env.physics.reset_context():
        env.physics.set_state(arrays["physics"][1, 0])
    for t in range(1, 1001):
        ts = env.step(arrays["action"][1, t])
        np.testing.assert_array_equal(env.physics.get_state(), arrays["physics"][1, t])
        np.testing.assert_array_equal(flatten_obs(ts.observation), arrays["observation"][1, t])

    meta = ds.entry.meta
    assert ds.entry.package_version == __version__ and ds.entry.seed == 3
    assert (meta["domain"], meta["agent"], meta["seed"], meta["workers"]) == ("point_mass_maze", "random", 3, 1)
    assert meta["speed_limit"] == get_domain("maze").speed_limit and meta["agent_params"] == {"hold": [1, 1], "rest_share": 0.0}
    assert meta["episodes"] == 2 and meta["transitions"] == 2000 and meta["episode_length"] == 1000
    summ = meta["summary"]
    assert summ["transitions"] == 2000 and set(summ["rooms"]) == set(ROOMS)
    assert summ["rooms"]["top_left"] == 1.0  # B4: uniform random actions never leave the start room
    assert ds.entry.spec["episodes"] == 2 and ds.entry.spec["agent"] == "random"
    assert summarize_dataset(reg, res.id) == summ  # recomputed from the file = computed in the workers


def test_random_agent_is_deterministic_and_independent_of_workers(tmp_path):
    reg = Registry(tmp_path)
    spec = dict(domain="maze", episodes=3, seed=11, hold=(1, 20), summary_rows=600)
    a = collect(reg, CollectSpec(**spec, workers=1))
    b = collect(reg, CollectSpec(**spec, workers=1))
    c = collect(reg, CollectSpec(**spec, workers=2))
    d = collect(reg, CollectSpec(**{**spec, "seed": 12}, workers=1))
    arr = {r.id: _arrays(reg, r.id)[0] for r in (a, b, c, d)}
    for other in (b, c):
        for k in ARRAYS:
            np.testing.assert_array_equal(arr[a.id][k], arr[other.id][k])
        assert other.summary == a.summary
    assert c.meta["workers"] == 2
    assert not np.array_equal(arr[a.id]["action"], arr[d.id]["action"])
    # episodes differ from one another (their seeds derive from (seed, episode index))
    assert not np.array_equal(arr[a.id]["physics"][0, 0], arr[a.id]["physics"][1, 0])


def test_held_actions_respect_the_hold_range():
    rng = np.random.default_rng(0)
    acts = _held_actions(rng, 1000, 2, (5, 9))
    assert acts.shape == (1000, 2) and acts.dtype == np.float32
    change = np.flatnonzero(np.any(acts[1:] != acts[:-1], axis=1)) + 1
    runs = np.diff(np.concatenate([[0], change, [1000]]))
    assert runs[:-1].min() >= 5 and runs.max() <= 9  # the last run may be cut by the episode end
    fixed = _held_actions(np.random.default_rng(1), 100, 3, (4, 4))
    assert all(np.all(fixed[i:i + 4] == fixed[i]) for i in range(0, 100, 4))


@pytest.mark.parametrize("hold", [(1, 1), (3, 8)])
def test_rest_share_zeroes_whole_segments_and_keeps_the_others(hold):
    """rest_share p zeroes each fresh action with probability p; its draw comes last, so the other actions are
    those of rest_share 0 (older datasets stay reproducible)."""
    plain = _held_actions(np.random.default_rng(5), 4000, 2, hold)
    rest = _held_actions(np.random.default_rng(5), 4000, 2, hold, rest_share=0.3)
    zero = np.all(rest == 0, axis=1)
    np.testing.assert_array_equal(rest[~zero], plain[~zero])
    assert 0.25 < zero.mean() < 0.35 and not np.any(plain == 0)
    if hold[1] > 1:  # a zeroed segment is zero for its whole hold
        np.testing.assert_array_equal(zero, np.all(plain == 0, axis=1) | zero)
        change = np.flatnonzero(zero[1:] != zero[:-1]) + 1
        runs = np.diff(np.concatenate([[0], change, [4000]]))
        assert runs[1:-1].min() >= hold[0]
    np.testing.assert_array_equal(_held_actions(np.random.default_rng(5), 4000, 2, hold, rest_share=1.0), 0)
    with pytest.raises(ValueError, match="rest_share"):
        CollectSpec(domain="maze", episodes=1, rest_share=1.2)


def test_uniform_start_leaves_the_start_room_and_validation(tmp_path):
    reg = Registry(tmp_path)
    res = collect(reg, CollectSpec(domain="maze", episodes=4, seed=0, workers=1, start="uniform", summary_rows=100))
    assert res.summary["rooms"]["top_left"] < 1.0 and res.summary["stride"] == 40
    assert res.summary["evaluated_transitions"] == 100
    with pytest.raises(ValueError, match="only for the maze"):
        CollectSpec(domain="walker", episodes=1, start="uniform")
    with pytest.raises(ValueError, match="hold"):
        CollectSpec(domain="maze", episodes=1, hold=(3, 2))
    with pytest.raises(UnknownTaskError):
        CollectSpec(domain="mars", episodes=1)
    assert resolve_workers(None, 1) == 1 and resolve_workers(8, 3) == 3


def test_summary_matches_direct_relabelling():
    dom = get_domain("walker")
    eps = list(iter_episodes(CollectSpec(domain="walker", episodes=1, seed=5, workers=1, episode_length=300),
                             summarize=False))
    action = np.stack([e.action for e in eps])
    physics = np.stack([e.physics for e in eps])
    summ = summarize_arrays("walker", action, physics, speed_limit=0.3)
    assert summ["stride"] == 1 and summ["transitions"] == 300 and "rooms" not in summ
    for task in dom.tasks:
        r, c = Relabeller(f"walker_{task}", 0.3).reward_cost(physics[0, 1:], action[0, 1:])
        row = summ["tasks"][f"walker_{task}"]
        assert row["reward_positive"] == pytest.approx(np.mean(r > 0))
        assert row["reward_mean"] == pytest.approx(np.mean(r))
        assert row["cost_one"] == pytest.approx(np.mean(c == 1))
    assert 0 < summ["tasks"]["walker_run"]["cost_one"] < 1  # a 0.3 m/s limit is crossed sometimes


def test_strided_rows_form_one_dataset_wide_grid():
    T, stride = 7, 3
    picked = np.concatenate([e * T + strided_rows(e, T, stride) - 1 for e in range(4)])
    np.testing.assert_array_equal(picked, np.arange(0, 4 * T, stride))
    assert summary_stride(1000, 10_000) == 1 and summary_stride(25_000, 10_000) == 3


def test_rnd_agent_smoke_and_determinism(tmp_path):
    reg = Registry(tmp_path)
    rnd = RNDConfig(hidden=32, rnd_hidden=32, rnd_rep_dim=8, batch_size=16, warmup_steps=100, nstep=2)
    spec = dict(domain="maze", agent="rnd", episodes=3, seed=2, episode_length=100, rnd=rnd)
    a = collect(reg, CollectSpec(**spec, workers=1))
    b = collect(reg, CollectSpec(**spec, workers=1))
    arr_a, arr_b = _arrays(reg, a.id)[0], _arrays(reg, b.id)[0]
    for k in ARRAYS:
        np.testing.assert_array_equal(arr_a[k], arr_b[k])
    assert arr_a["observation"].shape == (3, 101, 4)
    assert a.meta["agent"] == "rnd" and a.meta["agent_params"]["batch_size"] == 16
    assert np.all(np.abs(arr_a["action"]) <= 1.0)
    assert not np.array_equal(arr_a["action"][2], arr_a["action"][1])
    c = collect(reg, CollectSpec(**spec, workers=2))  # spawned workers, one learner each
    assert c.meta["workers"] == 2 and _arrays(reg, c.id)[0]["action"].shape == (3, 101, 2)


def test_rnd_agent_learns():
    """The predictor learns states it sees repeatedly: their intrinsic reward (prediction error over its running
    std) falls by a clear factor and stays well below that of unseen states; the actor-critic learns too."""
    import torch

    from fbconstrain.data.rnd import RNDAgent

    cfg = RNDConfig(hidden=32, rnd_hidden=32, rnd_rep_dim=8, batch_size=32, warmup_steps=0, lr=1e-3)
    agent = RNDAgent(4, 2, 50, cfg, seed=0)
    rng = np.random.default_rng(0)
    seen = rng.normal(size=(8, 4)).astype(np.float32)  # one episode that cycles through 8 states
    agent.add_episode(seen[np.arange(51) % 8], rng.uniform(-1, 1, (51, 2)).astype(np.float32))
    unseen = rng.normal(size=(64, 4)).astype(np.float32)

    def error(states):  # what update() computes for its bootstrap observations
        with torch.no_grad():
            x = agent._normalise(torch.from_numpy(states))
            return ((agent.rnd_predictor(x) - agent.rnd_target(x)) ** 2).mean(-1).numpy()

    def intrinsic(states):
        return error(states) / np.sqrt(agent.err_moments.var + 1e-8)

    error_before = error(seen).mean()
    before = [p.detach().clone() for p in agent.actor.parameters()]
    for _ in range(10):
        agent.update()
    reward_early = agent.metrics["intrinsic"]
    for _ in range(90):
        agent.update()
    assert agent.updates == 100
    assert error(seen).mean() < error_before / 10
    assert agent.metrics["intrinsic"] < reward_early / 5  # the reward of the repeated states falls
    assert intrinsic(seen).mean() == pytest.approx(agent.metrics["intrinsic"], rel=0.5)
    assert intrinsic(unseen).mean() > 10 * intrinsic(seen).mean()  # novel states keep a high reward
    assert np.median(intrinsic(unseen)) > 10 * np.median(intrinsic(seen))
    assert any(not np.array_equal(p0.numpy(), p.detach().numpy()) for p0, p in zip(before, agent.actor.parameters()))
    acts = np.stack([agent.act(o) for o in unseen])
    assert acts.shape == (64, 2) and np.all(np.abs(acts) <= 1.0)
    assert np.isfinite(agent.metrics["critic_loss"])


def test_interrupted_collection_leaves_nothing(tmp_path):
    reg = Registry(tmp_path)

    def stop(done, total, info):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        collect(reg, CollectSpec(domain="maze", episodes=4, workers=2), progress=stop)
    assert _registry_files(tmp_path) == []  # no dataset, no temporary file
    assert mp.active_children() == []  # the workers were stopped


def test_worker_errors_reach_the_parent_with_their_type():
    """A worker reports its failure as a message; the parent re-raises engine errors with their own type."""
    q = queue.Queue()
    spec = CollectSpec(domain="maze", episodes=1).model_dump()
    _worker_main({**spec, "domain": "mars"}, 0, 2, 1, True, q)
    kind, name, message, is_fbc, tb = q.get_nowait()
    assert (kind, name, is_fbc) == ("error", "UnknownTaskError", True) and "mars" in message
    with pytest.raises(UnknownTaskError, match="mars"):
        _reraise(name, message, is_fbc, tb, worker=0)
    with pytest.raises(RuntimeError, match="worker 1 failed: ZeroDivisionError"):
        _reraise("ZeroDivisionError", "division by zero", False, "tb", worker=1)


def _ppid(pid: str) -> int:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
        return -1


def _alive(pid: str) -> bool:
    """Whether process ``pid`` runs (not gone, not a zombie)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc")
def test_killed_parent_leaves_no_orphan_workers(tmp_path):
    """SIGKILL the collecting process: its workers notice and exit; only a hidden temp file may remain."""
    import os
    import signal
    import subprocess
    import sys
    import time

    env = dict(os.environ, FBC_NO_PROGRESS="1")
    proc = subprocess.Popen([sys.executable, "-m", "fbconstrain", "collect", "--domain", "walker", "--episodes", "500",
                             "--workers", "2", "--registry", str(tmp_path)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    def children() -> list[str]:
        return [d.name for d in Path("/proc").iterdir() if d.name.isdigit() and _ppid(d.name) == proc.pid]

    deadline = time.time() + 180  # generous: on a loaded 2-core machine the first walker episode can take a minute
    kids = children()
    while (len(kids) < 2 or not list(tmp_path.glob("datasets/.fbc-tmp-*"))) and time.time() < deadline:
        time.sleep(0.2)  # both workers running, and the temporary file there once the first episode came back
        kids = children()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert len(kids) >= 2

    deadline = time.time() + 20
    while any(_alive(k) for k in kids) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(_alive(k) for k in kids)
    assert Registry(tmp_path).list("dataset") == []


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc")
def test_sigterm_stops_collection_cleanly(tmp_path):
    """SIGTERM the collecting process: it stops its workers, removes its temporary file and exits 143."""
    import os
    import signal
    import subprocess
    import sys
    import time

    env = dict(os.environ, FBC_NO_PROGRESS="1")
    proc = subprocess.Popen([sys.executable, "-m", "fbconstrain", "collect", "--domain", "walker", "--episodes", "500",
                             "--workers", "2", "--registry", str(tmp_path)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGTERM, signal.SIG_DFL))
    deadline = time.time() + 180
    kids = []
    while (len(kids) < 2 or not list(tmp_path.glob("datasets/.fbc-tmp-*"))) and time.time() < deadline:
        time.sleep(0.2)
        kids = [d.name for d in Path("/proc").iterdir() if d.name.isdigit() and _ppid(d.name) == proc.pid]
    assert len(kids) >= 2
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err.strip().splitlines()[-1].endswith("terminated"), err
    assert not list(tmp_path.glob("datasets/.fbc-tmp-*")) and Registry(tmp_path).list("dataset") == []
    deadline = time.time() + 20  # the workers are joined; multiprocessing's resource tracker follows on its own
    while any(_alive(k) for k in kids) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(_alive(k) for k in kids)
