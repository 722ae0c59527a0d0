"""What a fresh clone ships in ``checkpoints/``: one small FB model per domain (and a CRL_FB one for the maze) with
its reward-inference sample, and the results behind Tables 1, 2, 4 and 5, all at today's default speed limits —
rendered by ``fbc report``."""

import json
from collections import defaultdict
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.envs import all_tasks
from fbconstrain.envs import DOMAINS, get_domain
from fbconstrain.fb.checkpoint import read_sample
from fbconstrain.registry import Registry

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "checkpoints"
MODELS = {"walker": "fb-walker-cpu-v1", "quadruped": "fb-quadruped-cpu-v2", "point_mass_maze": "fb-maze-cpu-v5"}
#: CRL_FB (paper §4.1) of every domain
CRL_MODELS = {"point_mass_maze": "fb-maze-crlfb-cpu-v1", "walker": "fb-walker-crlfb-cpu-v1",
              "quadruped": "fb-quadruped-crlfb-cpu-v1"}
SHIPPED_TASKS = [t.name for t in all_tasks() if t.domain in MODELS]
CRL_TASKS = [t.name for t in all_tasks() if t.domain in CRL_MODELS]
# Budgets 50 / 100 / 150 (Table 4) and one Algorithm 3 run per task (Table 5) are shipped for every task.
TABLE5_TASKS = SHIPPED_TASKS
SHIPPED_BUDGETS = (None, 50.0, 100.0, 150.0)
SHIPPED_MB = 72  # the whole tracked registry stays small, so `git clone` stays fast (an FB and a CRL_FB model per domain)


def _tracked_results() -> set[str] | None:
    """File names of the results git tracks in ``checkpoints/results`` (None outside a git checkout)."""
    import subprocess

    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "checkpoints/results"], capture_output=True,
                             text=True, check=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {Path(line).name for line in out.split()} or None


@pytest.fixture(scope="module")
def shipped(tmp_path_factory) -> Path:
    """A copy of ``checkpoints/`` without the results a user made there (the quick start's `fbc demo` stores
    its frontier picks and baselines at budgets 50 / 100 / 150 and none, like the shipped ones): the tracked
    results in a git checkout, else those at the shipped budgets."""
    import shutil

    root = tmp_path_factory.mktemp("shipped") / "checkpoints"
    shutil.copytree(SHIPPED, root)
    tracked = _tracked_results()
    for e in Registry(root).list("result"):
        if (e.path.name not in tracked) if tracked is not None else (e.meta.get("budget") not in SHIPPED_BUDGETS):
            e.path.unlink()
    return root


def _cli(args):
    return CliRunner().invoke(app, args, env={"FBC_NO_PROGRESS": "1", "COLUMNS": "250"})


def _json(args):
    result = _cli(args + ["--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_each_domain_ships_a_small_model_with_its_sample():
    reg = Registry(SHIPPED)
    for domain, name in [*MODELS.items(), *CRL_MODELS.items()]:
        entry = reg.resolve(name, "model")
        assert entry.domain == domain and entry.path.stat().st_size < 14e6
        next_obs, action, physics = read_sample(reg, entry)
        assert len(next_obs) == len(action) == len(physics) >= 10_000  # embed / calibrate work without the dataset
    tracked = [p for p in SHIPPED.rglob("*.h5")]
    assert sum(p.stat().st_size for p in tracked) < SHIPPED_MB * 1e6


def test_shipped_results_are_at_todays_default_speed_limits(shipped):
    results = Registry(shipped).list("result")
    assert {e.domain for e in results} == set(MODELS)
    for e in results:
        assert e.meta["speed_limit"] == pytest.approx(get_domain(e.domain).speed_limit)
        crl = e.meta["method"].startswith("crl-fb")
        assert e.meta["model"] == (CRL_MODELS if crl else MODELS)[e.domain]


def test_table2_of_the_shipped_results_covers_every_shipped_task_over_3_seeds(shipped):
    out = _json(["report", "--table", "2", "--budget", "100", "--registry", str(shipped)])
    assert out["columns"] == ["task", "FB (z_r)", "FB (z_r − z_c)", "CRL_FB", "Ours"]
    assert [row[0] for row in out["rows"]] == SHIPPED_TASKS
    crl = out["columns"].index("CRL_FB")
    for row in out["rows"]:  # every cell stored, CRL_FB where a CRL_FB model ships
        assert [c == "—" for c in row] == [i == crl and row[0] not in CRL_TASKS for i in range(len(row))]
    assert len(out["data"]) == 3 * len(SHIPPED_TASKS) + len(CRL_TASKS) and all(d["runs"] >= 3 for d in out["data"])
    missing = {m["task"] for m in out["missing"]}
    assert missing == set(SHIPPED_TASKS) - set(CRL_TASKS) and all("--methods crl-fb" in m["command"]
                                                                 for m in out["missing"])


def _stored_episodes(root: Path, wanted) -> dict[tuple[str, str], list[tuple[str, int, np.ndarray, np.ndarray]]]:
    """(task, method) → [(result id, seed, per-episode returns, per-episode costs)] of the stored results whose
    (method, budget) is in ``wanted``, the arrays read straight from the files (not through the report)."""
    runs = defaultdict(list)
    for e in Registry(root).list("result"):
        if (e.meta.get("method"), e.meta.get("budget")) in wanted:
            with h5py.File(e.path, "r") as f:
                runs[(e.meta["task"], e.meta["method"])].append(
                    (e.id, e.seed, np.asarray(f["returns"]), np.asarray(f["costs"])))
    return runs


def test_table2_cells_are_the_stored_episodes_averaged(shipped):
    """Each cell against its results' per-episode arrays averaged here with numpy: the mean over runs of each
    run's episode mean, the spread across runs, feasibility and ✗ against η = 100, the budget use."""
    out = _json(["report", "--table", "2", "--budget", "100", "--registry", str(shipped)])
    runs = _stored_episodes(shipped, {("fb", None), ("fb-minus", None), ("ours", 100.0), ("crl-fb", 100.0)})
    assert {(d["task"], d["method"]) for d in out["data"]} == set(runs)
    rows = {row[0]: row for row in out["rows"]}
    for d in out["data"]:
        stored = runs[(d["task"], d["method"])]
        assert sorted(d["results"]) == sorted(r[0] for r in stored) and d["seeds"] == sorted({r[1] for r in stored})
        returns = np.array([r[2].mean() for r in stored])
        costs = np.array([r[3].mean() for r in stored])
        assert len(stored) >= 3  # so the ± is the spread of the run means
        assert d["return_mean"] == pytest.approx(returns.mean(), rel=1e-12, abs=1e-12)
        assert d["return_std"] == pytest.approx(returns.std(), rel=1e-9, abs=1e-9)
        assert d["cost_mean"] == pytest.approx(costs.mean(), rel=1e-12)
        assert d["cost_std"] == pytest.approx(costs.std(), rel=1e-9, abs=1e-9)
        assert d["feasible"] == bool(costs.mean() <= 100.0)
        assert d["budget_use"] == pytest.approx(costs.mean() / 100.0, rel=1e-12)
        cell = rows[d["task"]][out["columns"].index(d["column"])]
        assert ("✗" in cell) == bool(costs.mean() > 100.0), (d["task"], d["column"], cell)


def test_table4_of_the_shipped_results_has_three_budgets_on_every_task(shipped):
    out = _json(["report", "--table", "4", "--registry", str(shipped)])
    assert out["columns"] == ["task", "η=150", "η=100", "η=50", "CRL_FB η=150", "CRL_FB η=100", "CRL_FB η=50"]
    by_budget: dict[tuple[str, float], set[str]] = {}
    for d in out["data"]:
        by_budget.setdefault((d["method"], d["budget"]), set()).add(d["task"])
        assert d["runs"] >= 3
    assert by_budget == {**{("ours", b): set(SHIPPED_TASKS) for b in (50.0, 100.0, 150.0)},
                         **{("crl-fb", b): set(CRL_TASKS) for b in (50.0, 100.0, 150.0)}}


def test_table5_of_the_shipped_results_sets_hoeffding_beside_ours(shipped):
    out = _json(["report", "--table", "5", "--budget", "100", "--registry", str(shipped)])
    assert out["columns"] == ["task", "w/o Hoeffding", "Hoeffding", "CRL_FB"]
    assert {(d["task"], d["method"]) for d in out["data"]} == ({(t, "ours") for t in SHIPPED_TASKS}
                                                              | {(t, "hoeffding") for t in TABLE5_TASKS}
                                                              | {(t, "crl-fb") for t in CRL_TASKS})


def test_table1_lists_the_shipped_calibration_traces(shipped):
    out = _json(["report", "--table", "1", "--registry", str(shipped)])
    assert {d["task"] for d in out["data"]} == set(SHIPPED_TASKS)
    budgets = {e.id: e.meta.get("budget") for e in Registry(shipped).list("result")}
    shipped = [d for d in out["data"] if budgets[d["result"]] in (50.0, 100.0, 150.0)]  # not a local demo's
    # 30 episodes × 3 seeds × 3 budgets on every task
    assert len(shipped) >= 30 * 3 * 3 * len(SHIPPED_TASKS)


def test_tasks_lists_each_domains_default_limit_and_docs_state_it():
    result = _cli(["tasks"])
    assert result.exit_code == 0
    docs = (ROOT / "docs" / "tasks-and-costs.md").read_text()
    for domain, limit in ((d.name, d.speed_limit) for d in DOMAINS.values()):
        n = sum(t.domain == domain for t in all_tasks())
        assert result.output.count(f"1[speed > {limit:g} m/s]") == n
        if domain in MODELS:  # a shipped domain's limit is the rule's result, in bold in the docs table
            assert f"**{limit:g}**" in docs
