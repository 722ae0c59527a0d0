"""ExORL import: round trip on .npz episodes written here from real rollouts; every bad input → one line, exit 2,
nothing left in the registry."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.data.dataset import load_dataset
from fbconstrain.data.exorl import find_episode_files, import_exorl
from fbconstrain.envs.tasks import flatten_obs, get_domain, make_domain_env
from fbconstrain.errors import DataError
from fbconstrain.registry import Registry


def rollout(domain: str, seed: int, steps: int = 1000) -> dict[str, np.ndarray]:
    """One real episode in ExORL's own layout (B3): reward and discount (T+1, 1), dummy action row 0."""
    dom = get_domain(domain)
    env = make_domain_env(domain, seed=seed)
    rng = np.random.default_rng(seed)
    ts = env.reset()
    obs, act, phys, rew = [flatten_obs(ts.observation)], [np.zeros(dom.act_dim, np.float32)], [], [0.0]
    phys.append(env.physics.get_state())
    for _ in range(steps):
        a = rng.uniform(-1, 1, dom.act_dim).astype(np.float32)
        ts = env.step(a)
        obs.append(flatten_obs(ts.observation))
        act.append(a)
        phys.append(env.physics.get_state())
        rew.append(ts.reward)
    n = steps + 1
    return {"observation": np.array(obs, np.float32), "action": np.array(act, np.float32),
            "reward": np.array(rew, np.float32).reshape(n, 1), "discount": np.ones((n, 1), np.float32),
            "physics": np.array(phys, np.float64)}


def write_episode(folder: Path, index: int, episode: dict, drop: tuple[str, ...] = ()) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"20220101T0000{index:02d}_{index}_{episode['observation'].shape[0] - 1}.npz"
    np.savez_compressed(path, **{k: v for k, v in episode.items() if k not in drop})
    return path


@pytest.fixture(scope="module")
def maze_episodes():
    return [rollout("maze", seed) for seed in (0, 1)]


def _files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def test_round_trip(tmp_path, maze_episodes):
    buffer = tmp_path / "point_mass_maze" / "rnd" / "buffer"
    # written out of order on purpose: the importer orders by episode index
    write_episode(buffer, 1, maze_episodes[1])
    write_episode(buffer, 0, maze_episodes[0])
    reg = Registry(tmp_path / "reg")
    seen = []
    res = import_exorl(buffer.parent, "maze", reg, progress=lambda d, t, i: seen.append((d, t)))
    assert seen == [(1, 2), (2, 2)]
    ds = load_dataset(reg, res.id)
    for e, ep in enumerate(maze_episodes):
        np.testing.assert_array_equal(ds.observation[e], ep["observation"])
        np.testing.assert_array_equal(ds.action[e], ep["action"])
        np.testing.assert_array_equal(ds.physics[e], ep["physics"])
        np.testing.assert_array_equal(ds.discount[e], ep["discount"][:, 0])
    tr = ds.transitions()
    assert len(tr) == 2000
    np.testing.assert_array_equal(tr.next_obs[999], maze_episodes[0]["observation"][1000])
    np.testing.assert_array_equal(tr.obs[1000], maze_episodes[1]["observation"][0])
    meta = ds.entry.meta
    assert meta["source"] == "exorl" and meta["agent"] == "exorl:rnd" and meta["files"] == 2
    assert meta["first_file"].endswith("_0_1000.npz") and meta["episodes"] == 2
    summ = meta["summary"]
    assert summ["transitions"] == 2000 and summ["rooms"]["top_left"] == 1.0
    # the live reward stored in the files (float32, as ExORL) agrees with the relabelled mean of the start task
    live = np.concatenate([ep["reward"][1:, 0] for ep in maze_episodes]).astype(np.float64)
    assert summ["tasks"]["maze_reach_top_left"]["reward_mean"] == pytest.approx(np.mean(live), rel=1e-5)

    limited = import_exorl(buffer, "point_mass_maze", reg, max_episodes=1, speed_limit=0.02)
    assert limited.meta["episodes"] == 1 and limited.summary["speed_limit"] == 0.02


def _cli(args):
    return CliRunner().invoke(app, args)


def _assert_refused(result, root, *words):
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""
    for w in words:
        assert w in lines[0], lines[0]
    assert not (root / "datasets").exists() or _files(root / "datasets") == []  # no dataset, no temp file


def test_bad_inputs_are_refused_with_one_line(tmp_path, maze_episodes):
    reg_root = tmp_path / "reg"
    base = ["--registry", str(reg_root)]
    good = maze_episodes[0]

    wrong = write_episode(tmp_path / "wrong", 0, good)
    _assert_refused(_cli(["import-exorl", str(wrong.parent), "--domain", "walker", *base]), reg_root,
                    wrong.name, "walker", "maze")

    missing = write_episode(tmp_path / "missing", 0, good, drop=("physics",))
    _assert_refused(_cli(["import-exorl", str(missing.parent), "--domain", "maze", *base]), reg_root,
                    missing.name, "physics")

    truncated = write_episode(tmp_path / "truncated", 0, good)
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    _assert_refused(_cli(["import-exorl", str(truncated.parent), "--domain", "maze", *base]), reg_root,
                    truncated.name, "truncated")

    (tmp_path / "empty" / "buffer").mkdir(parents=True)
    _assert_refused(_cli(["import-exorl", str(tmp_path / "empty"), "--domain", "maze", *base]), reg_root, "empty")

    _assert_refused(_cli(["import-exorl", str(tmp_path / "nowhere"), "--domain", "maze", *base]), reg_root,
                    "no such folder")


def test_bad_file_after_good_ones_leaves_nothing(tmp_path, maze_episodes):
    """A corrupt episode after good ones aborts the whole import; the partial dataset is never visible."""
    folder = tmp_path / "buffer"
    write_episode(folder, 0, maze_episodes[0])
    bad = write_episode(folder, 1, maze_episodes[1])
    bad.write_bytes(bad.read_bytes()[:-200])
    reg = Registry(tmp_path / "reg")
    with pytest.raises(DataError, match=bad.name):
        import_exorl(folder, "maze", reg)
    assert _files(tmp_path / "reg") == []
    result = _cli(["import-exorl", str(folder), "--domain", "maze", "--registry", str(tmp_path / "reg")])
    assert result.exit_code == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith("error:") and bad.name in result.stderr
    assert _files(tmp_path / "reg") == []


def test_ragged_and_mislabelled_episodes(tmp_path, maze_episodes):
    reg = Registry(tmp_path / "reg")
    short = {k: v[:501] for k, v in maze_episodes[1].items()}
    folder = tmp_path / "ragged"
    write_episode(folder, 0, maze_episodes[0])
    write_episode(folder, 1, short)
    with pytest.raises(DataError, match="one length"):
        import_exorl(folder, "maze", reg)
    lying = tmp_path / "lying"
    lying.mkdir()
    np.savez_compressed(lying / "20220101T000000_0_999.npz", **maze_episodes[0])
    with pytest.raises(DataError, match="name says 999"):
        import_exorl(lying, "maze", reg)
    nan = dict(maze_episodes[0], physics=maze_episodes[0]["physics"].copy())
    nan["physics"][5, 0] = np.nan
    write_episode(tmp_path / "nan", 0, nan)
    with pytest.raises(DataError, match="non-finite"):
        import_exorl(tmp_path / "nan", "maze", reg)
    assert _files(tmp_path / "reg") == []


def test_walker_episode_imports_as_walker(tmp_path):
    """The issue's example, `--domain walker`, on one real 1000-step walker episode."""
    ep = rollout("walker", 0)
    folder = tmp_path / "buffer"
    write_episode(folder, 0, ep)
    assert find_episode_files(tmp_path)[0] == folder
    result = _cli(["import-exorl", str(folder), "--domain", "walker", "--registry", str(tmp_path / "reg"), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["episodes"] == 1 and out["transitions"] == 1000 and out["domain"] == "walker"
    assert set(out["summary"]["tasks"]) == {"walker_stand", "walker_walk", "walker_run", "walker_flip"}
    live = ep["reward"][1:, 0]  # the default collection task is walker_stand
    assert out["summary"]["tasks"]["walker_stand"]["reward_mean"] == pytest.approx(live.mean(), rel=1e-5)
