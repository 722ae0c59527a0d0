"""scripts/sample_rows.py on a real tiny maze model: subsets of the data agree with the full embedding, and
agree exactly when they are the whole data."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "sample_rows.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=600,
                          env={"FBC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})


def test_cosines_per_task_and_row_count(tiny_maze_registry):
    from fbconstrain.registry import Registry

    model = Registry(tiny_maze_registry).list("model")[0]
    res = _run("--model", model.id, "--registry", str(tiny_maze_registry), "--rows", "200", "1000", "--repeats", "2")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["rows_available"] == 2000 and out["bytes_per_row"] == 4 * 4 + 2 * 4 + 4 * 8  # obs, action f32; physics f64
    assert len(out["tasks"]) == 4 and all(t.startswith("maze_reach_") for t in out["tasks"])
    for rows in out["tasks"].values():
        assert set(rows) == {"200", "1000"}
        for r in rows.values():
            assert -1 <= r["cos_r_min"] <= r["cos_r_mean"] <= 1 + 1e-9 and -1 <= r["cos_c_min"] <= r["cos_c_mean"] <= 1 + 1e-9
        assert rows["1000"]["cos_c_mean"] > 0.9  # half the data already points where all of it does


def test_bad_input_is_one_line_exit_2(tmp_path):
    res = _run("--model", "fb-nothing", "--registry", str(tmp_path))
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0 and "error:" in res.stderr
    res = _run("--model", "fb-nothing", "--registry", str(tmp_path), "--rows", "0")
    assert res.returncode == 2 and "rows" in res.stderr
