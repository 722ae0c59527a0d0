"""scripts/measure_tables.py and scripts/q_gap.py on the tiny maze model: what they store and print is the engine's."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from fbconstrain.registry import Registry
from fbconstrain.report import build

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
TASK = "maze_reach_top_left"


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPTS / script), *args], capture_output=True, text=True,
                          timeout=600, env={"FBC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})


def test_measure_tables_stores_every_method_per_seed_and_budget(tiny_maze_registry, tmp_path):
    root = tmp_path / "registry"
    shutil.copytree(tiny_maze_registry, root)
    res = _run("measure_tables.py", "--registry", str(root), "--tasks", TASK, "--seeds", "2", "--budgets", "100",
               "50", "--episodes", "2", "--eval-episodes", "1", "--init-states", "16", "--no-mix")
    assert res.returncode == 0, res.stderr
    assert res.stdout.count(f"{TASK} seed ") == 4  # 2 seeds × 2 budgets, one line per calibration
    metas = [e.meta for e in Registry(root).list("result")]
    runs = sorted((m["method"], m.get("budget")) for m in metas)
    assert runs == sorted([("fb", None), ("fb-minus", None)] * 2 + [("ours", 100.0), ("ours", 50.0)] * 2)
    table = build(Registry(root), 2, budget=100)
    assert [d["runs"] for d in table.data] == [2, 2, 2]  # FB, FB(z_r − z_c), ours: one run per seed
    again = _run("measure_tables.py", "--registry", str(root), "--tasks", TASK, "--seeds", "1", "--budgets", "150",
                 "--episodes", "2", "--eval-episodes", "1", "--init-states", "16", "--no-mix", "--no-baselines")
    assert again.returncode == 0, again.stderr
    assert len(Registry(root).list("result")) == len(metas) + 1  # only the calibration at 150


def test_q_gap_prints_finite_q_values_of_the_model(tiny_maze_registry):
    model = Registry(tiny_maze_registry).latest("model").id
    res = _run("q_gap.py", "--registry", str(tiny_maze_registry), "--model", model, "--batches", "2",
               "--batch-size", "64")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["model"] == model and out["one_over_1_minus_gamma"] == np.float64(1 / (1 - out["gamma"]))
    assert all(np.isfinite(out[k]) for k in ("q_data", "q_pi", "q_rand", "m_data"))
    bad = _run("q_gap.py", "--registry", str(tiny_maze_registry), "--model", "no-such-model")
    assert bad.returncode == 2 and bad.stderr.startswith("error:") and "Traceback" not in bad.stderr


def test_measure_tables_refuses_bad_input_before_any_work(tmp_path):
    root = tmp_path / "registry"
    for args in (["--tasks", "nope"], ["--budgets", "-5"], ["--episodes", "0"], ["--domains", "mars"]):
        res = _run("measure_tables.py", "--registry", str(root), *args)
        assert res.returncode == 2 and res.stderr.startswith("error:"), (args, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert not root.exists()  # nothing written
