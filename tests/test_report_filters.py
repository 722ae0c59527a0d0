"""Report cells never average results measured under different speed limits or cost embeddings."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.errors import FbcError
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.registry import Registry
from fbconstrain.report import build
from fbconstrain.results import save_result

TASK = "maze_reach_top_left"


def _store(reg: Registry, method: str, cost: float, limit: float, shift: str, seed: int = 0) -> str:
    stats = EpisodeStats(np.full(4, 10.0 * cost), np.full(4, cost), limit, [0, 1, 2, 3])
    return save_result(reg, domain="point_mass_maze", task=TASK, method=method, model="fb-maze-x", stats=stats,
                       seed=seed, spec={}, inputs=[], budget=100.0,
                       extra={"speed_limit": limit, "cost_shift": shift, "lambda": 0.5})


@pytest.fixture()
def reg(tmp_path) -> Registry:
    r = Registry(tmp_path)
    _store(r, "ours", 40.0, 0.05, "max")
    _store(r, "ours", 80.0, 0.014, "max", seed=1)
    _store(r, "ours", 60.0, 0.014, "mean", seed=2)
    _store(r, "fb", 120.0, 0.014, "max", seed=3)
    return r


def _ours_cost(table) -> float:
    return next(d["cost_mean"] for d in table.data if d["method"] == "ours")


def test_a_cell_that_mixes_speed_limits_or_shifts_is_refused(reg) -> None:
    with pytest.raises(FbcError, match="speed limits 0.014, 0.05"):
        build(reg, 2)
    with pytest.raises(FbcError, match="cost shifts max, mean"):
        build(reg, 2, speed_limit=0.014)


def test_filters_pick_one_setting(reg) -> None:
    assert _ours_cost(build(reg, 2, speed_limit=0.05)) == 40.0
    assert _ours_cost(build(reg, 2, speed_limit=0.014, cost_shift="mean")) == 60.0
    t = build(reg, 2, speed_limit=0.014, cost_shift="max")
    assert _ours_cost(t) == 80.0
    assert next(d["cost_mean"] for d in t.data if d["method"] == "fb") == 120.0  # baselines ignore the shift


def test_cli_flags_and_bad_values(reg) -> None:
    run = lambda *a: CliRunner().invoke(app, ["report", "--table", "2", "--registry", str(reg.root), *a],  # noqa: E731
                                        env={"FBC_NO_PROGRESS": "1"})
    mixed = run()
    assert mixed.exit_code == 2 and "--speed-limit" in mixed.stderr and mixed.stderr.count("\n") == 1
    assert run("--speed-limit", "0.014", "--cost-shift", "mean", "--json").exit_code == 0
    for bad in (["--speed-limit", "-1"], ["--speed-limit", "inf"], ["--cost-shift", "median"]):
        res = run(*bad)
        assert res.exit_code == 2 and res.stderr.count("\n") == 1
