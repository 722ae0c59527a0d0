"""`fbc report`: the mean±std formatter, and tables 1, 2, 4, 5 and the plots rebuilt from results that the real
engine stored (tiny maze model: calibrate, hoeffding, evaluate), checked against the stored numbers."""

import json
import re
import shutil

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.errors import FbcError
from fbconstrain.registry import Registry
from fbconstrain.report import INFEASIBLE, UNCERTIFIED
from fbconstrain.report.cells import _fmt

TASK = "maze_reach_top_left"
FAST = ["--init-states", "16", "--samples", "1000"]


def test_cells_round_by_magnitude_and_print_numerical_zeros_as_zero() -> None:
    assert _fmt(423.8, 4.2) == "424±4"
    assert _fmt(3.2, 1.1) == "3.20±1.10"
    assert _fmt(0.0, 0.0) == "0±0"
    assert _fmt(1e-129, 1e-128) == "0±0"  # a tolerance-tail return, not "0.00±0.00"
    assert _fmt(-1e-9, 0.0) == "0±0"  # no "-0"
    assert _fmt(0.001, 0.3) == "0.00±0.30"  # a real spread keeps its decimals
    assert _fmt(float("nan"), 0.0) == "—"


def _cli(args, root):
    # wide enough that rich never folds a table cell
    return CliRunner().invoke(app, args + ["--registry", str(root)], env={"FBC_NO_PROGRESS": "1", "COLUMNS": "250"})


def _json(result):
    assert result.exit_code == 0, result.output
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1, result.stdout  # --json: exactly one object on stdout
    return json.loads(lines[0])


@pytest.fixture(scope="module")
def root(tiny_maze_registry, tmp_path_factory):
    """Results stored by the engine: ours + mix + FB + FB(z_r − z_c) at η = 100, ours at η = 50, Hoeffding at
    η = 100, two budget-free FB evaluations (seeds 0, 1) and one bisection."""
    path = tmp_path_factory.mktemp("report") / "registry"
    shutil.copytree(tiny_maze_registry, path)
    ids = {}
    ids["ours100"] = _json(_cli(["calibrate", "--task", TASK, "--budget", "100", "--episodes", "2",
                                 "--eval-episodes", "1", "--mix", "--compare", "--json"] + FAST, path))["id"]
    ids["ours50"] = _json(_cli(["calibrate", "--task", TASK, "--budget", "50", "--episodes", "2",
                                "--eval-episodes", "1", "--json"] + FAST, path))["id"]
    ids["hoeffding"] = _json(_cli(["hoeffding", "--task", TASK, "--budget", "100", "--max-episodes", "2",
                                   "--episodes-init", "1", "--eval-episodes", "1", "--json"] + FAST, path))["id"]
    for seed in ("0", "1"):
        ids[f"fb{seed}"] = _json(_cli(["evaluate", "--task", TASK, "--method", "fb", "--episodes", "1", "--seed", seed,
                                       "--samples", "1000", "--json"], path))["id"]
    ids["bisect"] = _json(_cli(["bisect", "--task", TASK, "--threshold", "0", "--json"] + FAST, path))["id"]
    return path, ids


def _stored(root, method, budget):
    """(return mean, return std, cost mean, cost std) per stored run of a method at a budget, from the HDF5 arrays."""
    reg = Registry(root)
    runs = []
    for e in reg.list("result"):
        if e.meta.get("method") == method and e.meta.get("budget") == budget:
            with reg.open(e.id, "result") as f:
                r, c = f["returns"][()], f["costs"][()]
            assert e.meta["return_mean"] == pytest.approx(r.mean()) and e.meta["cost_mean"] == pytest.approx(c.mean())
            runs.append((r.mean(), r.std(), c.mean(), c.std()))
    return runs


def _expected_cell(runs):
    """One run: its mean ± the std over its episodes; several: the mean over runs ± the std across them."""
    if len(runs) == 1:
        return runs[0]
    a = np.array(runs)
    return a[:, 0].mean(), a[:, 0].std(), a[:, 2].mean(), a[:, 2].std()


def _parse(text):
    """A "mean±std" cell printed by _fmt → (mean, std, tolerance of the printed rounding)."""
    m = re.fullmatch(r"(-?[\d.]+)±([\d.]+)", text)
    assert m, text
    tol = 0.005 + 1e-9 if "." in text else 0.5 + 1e-9
    return float(m.group(1)), float(m.group(2)), tol


def _check_cell(cell, expected, budget):
    """A table cell "return±std[ n=k]\\nc cost±std[ ✗][\\nnot certified]" shows the expected figures, marked when
    cost > budget."""
    ret_line, cost_line, *rest = cell.split("\n")
    assert rest in ([], [UNCERTIFIED]) or rest[0].startswith("certified "), cell
    ret_line = re.sub(r" n=\d+( \(\d+ runs\))?$", "", ret_line)
    assert cost_line.startswith("c ")
    cost_text = cost_line[2:]
    use = re.search(r" \(([\d.]+|inf)η\)$", cost_text)  # a calibrated method's budget use, cost / η
    if use:
        assert float(use.group(1)) == pytest.approx(expected[2] / budget, abs=0.005 + 1e-9)
        cost_text = cost_text[:use.start()]
    infeasible = expected[2] > budget
    assert cost_text.endswith(" " + INFEASIBLE) == infeasible, (cell, expected, budget)
    for (mean, std, tol), (m, s) in ((_parse(ret_line), expected[:2]),
                                     (_parse(cost_text.removesuffix(" " + INFEASIBLE)), expected[2:])):
        if abs(m) < 5e-3 and abs(s) < 5e-3:  # printed as 0±0
            assert (mean, std) == (0.0, 0.0)
        else:
            assert mean == pytest.approx(m, abs=tol) and std == pytest.approx(s, abs=tol)


def _table(root, *args):
    out = _json(_cli(["report", "--table", *args, "--json"], root))
    assert set(out) == {"title", "columns", "rows", "note", "data", "missing"}
    assert all(len(row) == len(out["columns"]) for row in out["rows"])
    return out


def _row(out, task=TASK):
    rows = [r for r in out["rows"] if r[0] == task]
    assert len(rows) == 1
    return dict(zip(out["columns"], rows[0]))


def test_table2_cells_are_the_stored_results_at_the_budget(root):
    path, _ = root
    out = _table(path, "2", "--budget", "100")
    assert out["columns"] == ["task", "FB (z_r)", "FB (z_r − z_c)", "Ours", "Ours + mix"]  # no CRL_FB stub
    row = _row(out)
    # at η = 100 the FB cell is the comparison on ours' evaluation episodes, not the budget-free evaluations
    for label, method in (("FB (z_r)", "fb"), ("FB (z_r − z_c)", "fb-minus"), ("Ours", "ours"),
                          ("Ours + mix", "ours-mix")):
        runs = _stored(path, method, 100.0)
        assert len(runs) == 1
        _check_cell(row[label], _expected_cell(runs), 100.0)
    assert "η)" in row["Ours"] and "η)" in row["Ours + mix"] and "η)" not in row["FB (z_r)"] + row["FB (z_r − z_c)"]
    data = {d["method"]: d for d in out["data"]}
    assert set(data) == {"fb", "fb-minus", "ours", "ours-mix"} and all(d["runs"] == 1 for d in data.values())
    assert data["ours"]["budget_use"] == pytest.approx(data["ours"]["cost_mean"] / 100.0)
    for method, d in data.items():
        r_mean, r_std, c_mean, c_std = _stored(path, method, 100.0)[0]
        assert d["return_mean"] == pytest.approx(r_mean) and d["cost_mean"] == pytest.approx(c_mean)
        assert d["cost_std"] == pytest.approx(c_std) and d["feasible"] == (c_mean <= 100.0)


def test_table2_marks_infeasible_cells_and_aggregates_runs(root):
    """At a budget below FB's cost its cell is marked; the two budget-free FB runs give mean ± std across runs."""
    path, _ = root
    runs = _stored(path, "fb", None)
    assert len(runs) == 2
    expected = _expected_cell(runs)
    cost = expected[2]
    assert cost > 1, "the tiny model's FB should exceed the speed limit for this test to bind"
    for budget, feasible in ((cost / 2, False), (cost + 1, True)):
        out = _table(path, "2", "--budget", str(float(budget)))
        row = _row(out)
        _check_cell(row["FB (z_r)"], expected, budget)
        assert row["FB (z_r − z_c)"] == "—" and row["Ours"] == "—"  # stored at η = 100 only
        (fb,) = [d for d in out["data"] if d["method"] == "fb"]
        assert fb["runs"] == 2 and fb["feasible"] is feasible and fb["budget"] == pytest.approx(budget)
        text = _cli(["report", "--table", "2", "--budget", str(float(budget))], path)
        assert text.exit_code == 0 and out["title"] in text.output
        assert text.output.count(INFEASIBLE) == (1 if feasible else 2)  # the caption's legend, the FB cell


def test_table4_one_column_per_budget_missing_ones_empty(root):
    path, _ = root
    out = _table(path, "4")
    assert out["columns"] == ["task", "η=150", "η=100", "η=50"]
    row = _row(out)
    assert row["η=150"] == "—"  # nothing calibrated at 150: the note says which sweep fills it
    command = f"fbc sweep --tasks {TASK} --methods ours --budgets 150 --seeds 0 --registry {path}"
    assert out["missing"] == [{"task": TASK, "column": "η=150", "method": "ours", "budget": 150.0, "command": command}]
    assert out["note"].splitlines()[-1] == command
    for budget in (100.0, 50.0):
        _check_cell(row[f"η={budget:g}"], _expected_cell(_stored(path, "ours", budget)), budget)
    assert sorted(d["budget"] for d in out["data"]) == [50.0, 100.0]
    assert all(d["method"] == "ours" for d in out["data"])


def test_table5_ours_against_hoeffding(root):
    path, ids = root
    out = _table(path, "5", "--budget", "100")
    assert out["columns"] == ["task", "w/o Hoeffding", "Hoeffding"]
    row = _row(out)
    _check_cell(row["w/o Hoeffding"], _expected_cell(_stored(path, "ours", 100.0)), 100.0)
    _check_cell(row["Hoeffding"], _expected_cell(_stored(path, "hoeffding", 100.0)), 100.0)
    empty = _table(path, "5", "--budget", "75")
    assert all(cell == "—" for cell in _row(empty).values() if cell != TASK)


def test_table1_rows_are_the_stored_calibration_traces(root):
    path, ids = root
    out = _table(path, "1")
    assert out["columns"] == ["task", "iter", "η′", "λ", "F^T z_c", "C_real"]
    reg = Registry(path)
    expected = {}
    for key in ("ours100", "ours50", "hoeffding"):
        with h5py.File(reg.resolve(ids[key], "result").path, "r") as f:
            expected[ids[key]] = json.loads(f.attrs["trace"])
    assert {d["result"] for d in out["data"]} == set(expected)  # no bisection, no FB evaluation
    assert len(out["rows"]) == len(out["data"]) == sum(len(t) for t in expected.values())
    for row, d in zip(out["rows"], out["data"]):
        step = expected[d["result"]][d["iteration"]]
        assert row[0] == TASK and row[1] == str(d["iteration"])
        for text, key, rel in ((row[2], "threshold", 5e-3), (row[3], "lambda", 5e-3), (row[4], "latent_cost", 5e-3)):
            assert float(text) == pytest.approx(step[key], rel=rel, abs=1e-12)
        assert float(row[5]) == pytest.approx(step["cost"], abs=0.05)
        assert d["cost"] == step["cost"] and d["latent_cost"] == step["latent_cost"]


def test_plot_draws_a_calibration_trace_and_refuses_results_without_one(root, tmp_path):
    path, ids = root
    for key in ("ours100", "hoeffding"):
        png = tmp_path / f"{key}.png"
        out = _json(_cli(["report", "--plot", ids[key], "--out", str(png), "--json"], path))
        assert out == {"plot": str(png), "result": ids[key]}
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    for key in ("fb0", "bisect"):  # an evaluation has no trace; a bisection's iterates are no calibration
        png = tmp_path / f"{key}.png"
        bad = _cli(["report", "--plot", ids[key], "--out", str(png)], path)
        lines = [ln for ln in bad.output.splitlines() if ln.strip()]
        assert bad.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), bad.output
        assert not png.exists()


def test_frontier_and_grid_plots_of_the_engines_results(root, tmp_path):
    """The frontier holds every stored calibration iterate of the task; the grid, cost / η of each cell."""
    from fbconstrain.report import frontier, grid
    from fbconstrain.results import load_trace

    path, ids = root
    reg = Registry(path)
    data = frontier(reg, TASK)
    assert len(data["iterates"]) == sum(len(load_trace(reg, ids[k])) for k in ("ours100", "ours50", "hoeffding")) > 0
    assert {p["result"] for p in data["calibrated"]} == {ids["ours100"], ids["ours50"], ids["hoeffding"]}
    assert [b["method"] for b in data["baselines"]] == ["fb", "fb-minus"] and data["budgets"] == [50.0, 100.0]
    fb = data["baselines"][0]  # the budget-free evaluations (seeds 0, 1), not the comparison beside a calibration
    assert fb["runs"] == 2 and fb["cost_mean"] == pytest.approx(_expected_cell(_stored(path, "fb", None))[2])
    g = grid(reg, 100.0)
    ours = _stored(path, "ours", 50.0)[0]
    assert dict(zip(g["columns"], g["values"][0]))["Ours η=50"] == pytest.approx(ours[2] / 50.0)
    for figure, extra in (("frontier", ["--task", TASK]), ("grid", [])):
        png = tmp_path / f"{figure}.png"
        out = _json(_cli(["report", "--plot", figure, *extra, "--out", str(png), "--json"], path))
        assert out["plot"] == str(png) and out["figure"] == figure
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_training_curves_plot_of_the_models_metrics(root, tmp_path):
    from fbconstrain.plots import metrics_plot

    path, _ = root
    reg = Registry(path)
    model = reg.latest("model").id
    with reg.open(model, "model") as f:  # what pretraining logged
        assert f["metrics/table"].shape[0] >= 1 and "fb_loss" in json.loads(f["metrics"].attrs["columns"])
    png = tmp_path / "curves" / "metrics.png"
    out = _json(_cli(["report", "--plot", model, "--out", str(png), "--json"], path))
    assert out == {"plot": str(png), "model": model}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    with pytest.raises(FbcError):
        metrics_plot([], tmp_path / "none.png")


def test_report_refuses_bad_input_in_one_line(root):
    path, _ = root
    for args in (["--table", "3"], [], ["--table", "2", "--budget", "inf"], ["--plot", "res-nope"]):
        bad = _cli(["report", *args], path)
        lines = [ln for ln in bad.output.splitlines() if ln.strip()]
        assert bad.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), (args, bad.output)
