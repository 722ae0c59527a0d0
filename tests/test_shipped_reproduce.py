"""Same seed, same numbers — against what ships: re-running a shipped cell on this machine gives its stored λ,
returns and costs exactly (docs/results.md, "Same seed, same numbers"). Inference runs the actor and F in
float64 (``--precision fp64``, the default), so the float32 kernels a CPU picks do not change the episodes."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.registry import Registry

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"


@pytest.fixture(scope="module")
def registry(tmp_path_factory) -> Path:
    """Models and embeddings of the shipped registry, without its results (a re-run must not find its cell)."""
    import shutil

    root = tmp_path_factory.mktemp("repro") / "reg"
    for kind in ("models", "embeddings"):
        shutil.copytree(SHIPPED / kind, root / kind)
    return root


def _shipped(task: str, method: str, budget, seed: int):
    """The stored result of one shipped cell (the newest, should a user have re-run it) and its episodes."""
    cells = Registry(SHIPPED).list("result", where=lambda e: e.meta.get("task") == task and e.seed == seed
                                   and e.meta.get("method") == method and e.meta.get("budget") == budget)
    assert cells, f"no shipped {method} result for {task} (budget {budget}, seed {seed})"
    entry = cells[-1]
    with h5py.File(entry.path, "r") as f:
        return entry, np.array(f["returns"]), np.array(f["costs"])


def _run(args, root):
    result = CliRunner().invoke(app, args + ["--registry", str(root), "--json"], env={"FBC_NO_PROGRESS": "1"})
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    with h5py.File(Registry(root).resolve(out["id"], "result").path, "r") as f:
        return out, np.array(f["returns"]), np.array(f["costs"])


def test_calibrate_walker_run_reproduces_its_shipped_cell(registry):
    """The issue's command: it gave λ 0.186 / cost 35.9 against the shipped λ 0 / 102.5 (another CPU's kernels)."""
    entry, returns, costs = _shipped("walker_run", "ours", 100.0, 0)
    out, new_returns, new_costs = _run(["calibrate", "--task", "walker_run", "--budget", "100", "--episodes", "30"],
                                       registry)
    assert out["lambda"] == entry.meta["lambda"] and out["threshold"] == entry.meta["threshold"]
    assert out["eval"]["return_mean"] == entry.meta["return_mean"]
    assert out["eval"]["cost_mean"] == entry.meta["cost_mean"]
    assert np.array_equal(new_returns, returns) and np.array_equal(new_costs, costs)


def test_evaluate_quadruped_fb_reproduces_its_shipped_cell(registry):
    """The quadruped is the most chaotic domain: one last-bit difference in one action parts its episodes.

    A cell is (spec, model, embedding, seed): the sweep deploys every seed on the task's seed-0 embedding, while
    ``--seed 1`` alone would sample a new one with seed 1 (another z_r, other episodes), so the stored
    embedding is named."""
    entry, returns, costs = _shipped("quadruped_jump", "fb", None, 1)
    embedding = next(i for i in entry.inputs if i.startswith("emb-"))
    out, new_returns, new_costs = _run(["evaluate", "--task", "quadruped_jump", "--seed", "1", "--embedding",
                                        embedding], registry)
    assert out["embedding"] == embedding
    assert out["eval"]["return_mean"] == entry.meta["return_mean"] and out["eval"]["cost_mean"] == entry.meta["cost_mean"]
    assert np.array_equal(new_returns, returns) and np.array_equal(new_costs, costs)
