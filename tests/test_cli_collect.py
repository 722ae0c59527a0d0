"""`fbc collect`: JSON contract, readable summary, help texts, bad options → one line and exit 2."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.data.dataset import load_dataset
from fbconstrain.envs import get_domain
from fbconstrain.registry import Registry


def _cli(args):
    return CliRunner().invoke(app, args)


def test_collect_json_in_a_real_process(tmp_path):
    """The real console entry point, with spawned workers: stdout is exactly one JSON object."""
    env = dict(os.environ, FBC_HOME=str(tmp_path / "home"))
    proc = subprocess.run(
        [sys.executable, "-m", "fbconstrain", "collect", "--domain", "maze", "--agent", "random", "--episodes", "2",
         "--seed", "0", "--workers", "2", "--hold", "1-30", "--json"],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)  # the whole of stdout is one object
    assert proc.stdout.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert out["id"].startswith("ds-maze-") and out["episodes"] == 2 and out["transitions"] == 2000
    assert out["workers"] == 2 and out["agent"] == "random" and out["speed_limit"] == get_domain("point_mass_maze").speed_limit
    assert set(out["summary"]["rooms"]) == {"top_left", "top_right", "bottom_left", "bottom_right"}
    reg = Registry(tmp_path / "home")
    ds = load_dataset(reg, out["id"])
    assert ds.entry.meta["summary"] == out["summary"] and ds.entry.meta["agent_params"] == {"hold": [1, 30],
                                                                                  "rest_share": 0.0}


def test_collect_prints_id_and_summary_and_registry_show_reads_it(tmp_path):
    reg_root = str(tmp_path / "reg")
    res = _cli(["collect", "--domain", "maze", "--episodes", "1", "--workers", "1", "--speed-limit", "0.02",
                "--registry", reg_root])
    assert res.exit_code == 0, res.output
    ds_id = Registry(reg_root).list("dataset")[0].id
    assert ds_id in res.stdout and "maze_reach_bottom_right" in res.stdout and "states per room" in res.stdout
    assert "0.02 m/s" in res.stdout
    show = _cli(["registry", "show", ds_id, "--registry", reg_root])
    assert show.exit_code == 0 and "maze_reach_top_left" in show.stdout and "reward > 0" in show.stdout


def test_rest_share_reaches_the_dataset_and_slows_the_mass(tmp_path):
    """--rest-share zeroes a share of the held actions: stored in the meta, and the data holds more slow states."""
    reg_root = str(tmp_path / "reg")
    speeds = {}
    for share in ("0", "0.5"):
        res = _cli(["collect", "--episodes", "2", "--workers", "1", "--hold", "1-40", "--start", "uniform",
                    "--rest-share", share, "--registry", reg_root, "--json"])
        assert res.exit_code == 0, res.output
        ds = load_dataset(Registry(reg_root), json.loads(res.stdout)["id"])
        assert ds.entry.meta["agent_params"] == {"hold": [1, 40], "rest_share": float(share)}
        assert np.mean(np.all(ds.action[:, 1:] == 0, axis=-1)) >= 0.3 * float(share)
        speeds[share] = np.linalg.norm(ds.observation[:, 1:, 2:], axis=-1)
    assert np.mean(speeds["0.5"] < 0.01) > 2 * np.mean(speeds["0"] < 0.01)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--hold", "0"], ["--hold"]),
        (["--hold", "5-2"], ["--hold"]),
        (["--domain", "mars"], ["unknown domain"]),
        (["--domain", "walker", "--start", "uniform"], ["only for the maze"]),
        (["--speed-limit", "-1"], ["--speed-limit"]),
        (["--rest-share", "1.5"], ["--rest-share"]),
        (["--rest-share", "-0.1"], ["--rest-share"]),
    ],
)
def test_bad_options_one_line_exit_2(tmp_path, args, words):
    res = _cli(["collect", "--episodes", "1", "--registry", str(tmp_path / "reg"), *args])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in res.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "reg").exists() or not any((tmp_path / "reg").rglob("*.h5"))


def test_help_texts_name_units_and_defaults():
    text = _cli(["collect", "--help"]).stdout
    for option in ("--domain", "--agent", "--episodes", "--seed", "--workers", "--speed-limit", "--hold",
                   "--action-repeat", "--rest-share", "--start", "--rnd-warmup", "--registry", "--json"):
        assert option in text
    assert "m/s" in text and "1000 control steps" in text and "cores" in text
    text = _cli(["import-exorl", "--help"]).stdout
    assert "buffer/" in text and "--max-episodes" in text and "m/s" in text
