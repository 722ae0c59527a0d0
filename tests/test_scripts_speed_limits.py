"""scripts/choose_speed_limits.py on a real tiny walker model: the rule's choice matches the recorded speeds."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from fbconstrain.data.collect import CollectSpec, collect
from fbconstrain.fb.spec import resolve_spec
from fbconstrain.fb.train import pretrain
from fbconstrain.registry import Registry

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "choose_speed_limits.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=600,
                          env={"FBC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})


@pytest.fixture(scope="module")
def reg(tmp_path_factory) -> Path:
    """A tiny walker model (every walker task rewards somewhere in random data, as eq. 6 needs; the maze's
    small goals are rarely hit by a few random episodes)."""
    path = tmp_path_factory.mktemp("speed_limits")
    r = Registry(path)
    collect(r, CollectSpec(domain="walker", agent="random", episodes=2, seed=0, workers=1, hold=(1, 10)))
    pretrain(r, "walker", resolve_spec("walker", preset="tiny", overrides={"device": "cpu", "steps": 10}))
    return path


def test_script_applies_the_rule_to_every_task_of_the_domain(reg):
    res = _run("--domain", "walker", "--registry", str(reg), "--episodes", "1")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    tasks = out["tasks"]
    assert sorted(tasks) == ["walker_flip", "walker_run", "walker_stand", "walker_walk"]
    # the limit is the 2nd largest binding limit of the 4 tasks, rounded down to 2 significant figures
    second = sorted((t["binding_limit"] for t in tasks.values()), reverse=True)[1]
    assert 0 <= out["limit"] <= second and (second == 0 or out["limit"] >= 0.9 * second)
    binding = [name for name, t in tasks.items() if t["fb_cost"] > 100]
    assert out["limit"] == 0 or len(binding) >= 2
    assert all(t["still_cost"] >= 0 and t["fb_return"] >= 0 for t in tasks.values())


def test_bad_input_is_one_line_exit_2(tmp_path):
    res = _run("--domain", "mars", "--registry", str(tmp_path))
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0 and "error:" in res.stderr
    res = _run("--domain", "maze", "--registry", str(tmp_path), "--episodes", "0")
    assert res.returncode == 2 and "episodes" in res.stderr
