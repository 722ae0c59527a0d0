"""scripts/q_gap.py on the tiny maze model: what it prints is the engine's. (The grids scripts/measure_tables.py
ran are ``fbc sweep``'s now: tests/test_sweep.py.)"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from fbconstrain.registry import Registry

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPTS / script), *args], capture_output=True, text=True,
                          timeout=600, env={"FBC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})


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
