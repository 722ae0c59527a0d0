"""Any cost at deployment through the CLI on a tiny maze model: --cost on embed, calibrate, evaluate, frontier,
sweep, report and tasks; a user's callable end to end (the docs' example); bad costs → one line, exit 2,
nothing written."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from _cli import cli as _cli, ok_json as _json, registry_copy
from fbconstrain.registry import Registry

TASK = "maze_reach_top_left"
FAST = ["--init-states", "32", "--samples", "2000"]
HAZARD = "disc:-0.2,0.2,0.05"

# The example of docs/tasks-and-costs.md ("A cost of your own"), as a user would save it.
USER_MODULE = '''
import numpy as np

def near_wall(features, margin=0.05):
    """1 while the point mass is within `margin` m of the arena's outer wall (at ±0.3 m)."""
    xy = features["position"]
    return (np.abs(xy).max(axis=1) > 0.3 - margin).astype(float)

near_wall.reads = ("position",)

def flaky(features):
    return np.full(len(features["action"]), np.nan)

def boom(features):
    raise ValueError("no such sensor")

def wide(features):
    return np.zeros((len(features["action"]), 3))

def big(features):
    return np.full(len(features["action"]), 1.5)
'''


@pytest.fixture(scope="module")
def root(tiny_maze_registry, tmp_path_factory):
    return registry_copy(tiny_maze_registry, tmp_path_factory, "costs")


@pytest.fixture
def user_dir(tmp_path, monkeypatch):
    (tmp_path / "maze_costs.py").write_text(USER_MODULE)
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop("maze_costs", None)


def _objects(root):
    return {e.id for e in Registry(root).list()}


def test_a_builtin_cost_runs_embed_calibrate_evaluate_and_report(root):
    emb = _json(_cli(["embed", "--task", TASK, "--cost", HAZARD, "--json", *FAST], root))
    assert emb["cost"] == "disc:-0.2,0.2,0.05" and emb["speed_limit"] is None and emb["norm_c"] > 0
    default = _json(_cli(["embed", "--task", TASK, "--json", *FAST], root))
    assert default["cost"] == "velocity:0.014" and default["id"] != emb["id"]
    cal = _json(_cli(["calibrate", "--task", TASK, "--budget", "200", "--cost", HAZARD, "--episodes", "3",
                      "--eval-episodes", "2", "--json", *FAST], root))
    assert cal["cost"] == HAZARD and cal["embedding"] == emb["id"]  # the stored embedding of that cost is reused
    ev = _json(_cli(["evaluate", "--task", TASK, "--method", "fb", "--cost", HAZARD, "--episodes", "2", "--json",
                     *FAST[:0]], root))
    meta = Registry(root).resolve(ev["id"], "result").meta
    assert meta["cost"] == HAZARD and meta["speed_limit"] is None
    with Registry(root).open(ev["id"], "result") as f:
        assert np.all((f["costs"][()] >= 0) & (f["costs"][()] <= 1000))
    table = _json(_cli(["report", "--table", "2", "--cost", "disc:-0.20,0.2,0.050", "--json"], root))
    assert table["rows"] and all(m["command"] is None or "--cost disc:-0.2,0.2,0.05" in m["command"]
                                 for m in table.get("missing", []))
    # a cell mixing two costs is refused, one line naming --cost
    _json(_cli(["evaluate", "--task", TASK, "--method", "fb", "--episodes", "2", "--json"], root))
    mixed = _cli(["report", "--table", "2"], root)
    assert mixed.exit_code == 2 and "--cost" in mixed.output and len(mixed.output.strip().splitlines()) == 1


def test_a_user_cost_runs_end_to_end(root, user_dir):
    spec = "maze_costs:near_wall:0.04"
    out = _json(_cli(["calibrate", "--task", TASK, "--budget", "100", "--cost", spec, "--episodes", "3",
                      "--eval-episodes", "2", "--json", *FAST], root))
    assert out["cost"] == spec
    emb = Registry(root).resolve(out["embedding"], "embedding").meta
    assert emb["cost"] == spec and emb["cost_identity"].startswith(spec + "#")
    again = _json(_cli(["embed", "--task", TASK, "--cost", spec, "--json", *FAST], root))
    assert again["cost"] == spec
    (user_dir / "maze_costs.py").write_text(USER_MODULE.replace("0.3 - margin", "0.29 - margin"))
    sys.modules.pop("maze_costs", None)
    changed = _json(_cli(["calibrate", "--task", TASK, "--budget", "100", "--cost", spec, "--episodes", "2",
                          "--eval-episodes", "1", "--json", *FAST], root))
    assert changed["embedding"] != out["embedding"]  # the cost's code changed: its old embedding is not reused


@pytest.mark.parametrize("args,words", [
    (["--cost", "height:1"], "cost height is defined for walker, quadruped, not maze"),
    (["--cost", "disc:0,0"], "cost disc takes 3 parameters"),
    (["--cost", "maze_costs:flaky"], "cost maze_costs:flaky returned a non-finite value"),
    (["--cost", "maze_costs:boom"], "cost maze_costs:boom raised ValueError: no such sensor"),
    (["--cost", "maze_costs:wide"], "cost maze_costs:wide returned shape (8, 3)"),
    (["--cost", "maze_costs:big"], "cost maze_costs:big returned values in [1.5, 1.5]"),
    (["--cost", "maze_costs:absent"], "has no callable 'absent'"),
    (["--cost", "nomodule_xyz:f"], "no importable module 'nomodule_xyz'"),
    (["--cost", "velocity:1", "--speed-limit", "1"], "not both"),
])
def test_bad_costs_are_one_line_exit_2_and_write_nothing(root, user_dir, args, words):
    before = _objects(root)
    for command in (["embed", "--task", TASK], ["calibrate", "--task", TASK, "--budget", "50"],
                    ["evaluate", "--task", TASK, "--method", "fb"]):
        result = _cli(command + args, root)
        lines = result.output.strip().splitlines()
        assert result.exit_code == 2 and len(lines) == 1 and words in lines[0], (command, result.output)
    assert _objects(root) == before


def _tasks(args):
    from typer.testing import CliRunner

    from fbconstrain.cli.app import app

    return CliRunner().invoke(app, ["tasks", *args])


def test_tasks_lists_costs_and_poses_one():
    lib = _json(_tasks(["--costs", "--json"]))
    assert [c["cost"] for c in lib["costs"]] == ["velocity", "height", "tilt", "effort", "region", "disc"]
    assert "position" in lib["features"]["maze"] and "upright" in lib["features"]["walker"]
    shown = _json(_tasks(["--cost", "tilt:30", "--json"]))
    assert {r["domain"] for r in shown["tasks"]} == {"walker", "quadruped"}
    assert shown["tasks"][0]["cost"] == "tilt:30" and "maze" in shown["skipped"]
    refused = _tasks(["--cost", "tilt:30", "--domain", "maze"])
    assert refused.exit_code == 2 and "not maze" in refused.output


def test_sweep_takes_a_cost_and_skips_its_stored_cells(root):
    args = ["sweep", "--tasks", TASK, "--methods", "fb", "--seeds", "1", "--eval-episodes", "2", "--workers", "1"]
    first = _json(_cli(args + ["--cost", HAZARD, "--json"], root))
    assert first["ran"] == 1 and first["failed"] == 0
    made = Registry(root).latest("result", where=lambda e: e.meta.get("method") == "fb" and e.seed == 1)
    emb = Registry(root).resolve(next(i for i in made.inputs if i.startswith("emb-")), "embedding")
    assert made.meta["cost"] == HAZARD and emb.meta["cost"] == HAZARD  # the driver embedded the sweep's cost
    stored = Registry(root).resolve(first["plan"][0]["model"], "model")  # the cell ran on the domain's model
    assert stored.domain == "point_mass_maze"
    again = _json(_cli(args + ["--cost", "disc:-0.2,0.20,0.05", "--dry-run", "--json"], root))
    assert [c["action"] for c in again["plan"]] == ["skip"]  # the same cost, written otherwise
    other = _json(_cli(args + ["--dry-run", "--json"], root))
    assert [c["action"] for c in other["plan"]] == ["run"]  # the velocity cell is another cell
