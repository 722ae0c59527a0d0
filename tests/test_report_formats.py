"""`fbc report --format md|csv|latex|json`, the `fbc sweep` hints of missing cells, and the frontier and grid
plots, on real HDF5 results written by ``save_result`` into a temporary registry (no rollouts: fast)."""

from __future__ import annotations

import csv
import io
import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.errors import FbcError
from fbconstrain.evaluate import EpisodeStats
from fbconstrain.registry import Registry
from fbconstrain.report import build, frontier, grid, sweep_commands
from fbconstrain.results import save_result

LEFT, RIGHT, WALK = "maze_reach_top_left", "maze_reach_top_right", "walker_run"
PNG = b"\x89PNG\r\n\x1a\n"


def _store(reg: Registry, task: str, method: str, cost: float, seed: int, budget: float | None = None,
           lam: float | None = None, trace: list | None = None) -> str:
    """One result: four episodes of cost ``cost`` ± 1 and return 10·cost."""
    costs = cost + np.array([-1.0, 1.0, -1.0, 1.0])
    stats = EpisodeStats(10.0 * costs, costs, 0.014, [0, 1, 2, 3])
    domain = "walker" if task.startswith("walker") else "point_mass_maze"
    extra = {"speed_limit": 0.014, "cost_shift": "none", **({"lambda": lam} if lam is not None else {})}
    return save_result(reg, domain=domain, task=task, method=method, model=f"fb-{domain}-x", stats=stats, seed=seed,
                       spec={}, inputs=[], budget=budget, extra=extra, trace=trace)


def _trace(lams: list[float]) -> list[dict]:
    """A calibration trace as calibrate stores it: one dict per iteration."""
    return [{"iteration": i, "threshold": 100.0 - 10 * i, "lambda": lam, "latent_cost": -5.0 * i,
             "cost": 120.0 - 30 * lam, "return": 900.0 - 100 * lam, "episodes": 1, "phase": "search"}
            for i, lam in enumerate(lams)]


@pytest.fixture(scope="module")
def reg(tmp_path_factory) -> Registry:
    """Maze top-left: every method; walker_run: fb and ours (no fb-minus, no ours at 50); top-right: ours only."""
    r = Registry(tmp_path_factory.mktemp("formats"))
    for seed in range(3):
        _store(r, LEFT, "fb", 120.0 + seed, seed)
        _store(r, LEFT, "fb-minus", 60.0 + seed, seed)
        _store(r, LEFT, "ours", 90.0 + seed, seed, 100.0, lam=0.1 * (seed + 1), trace=_trace([0.0, 0.5, 0.2]))
        _store(r, LEFT, "ours", 45.0 + seed, seed, 50.0, lam=1.0 + seed, trace=_trace([0.0, 2.0, 1.5]))
        _store(r, WALK, "fb", 80.0 + seed, seed)
        _store(r, WALK, "ours", 70.0 + seed, seed, 100.0, lam=0.3)
        _store(r, RIGHT, "ours", 110.0 + seed, seed, 100.0, lam=0.05)
    _store(r, LEFT, "hoeffding", 70.0, 0, 100.0, lam=0.4, trace=_trace([0.0, 0.4]))
    _store(r, LEFT, "ours-lambda", 100.0, 0, None, lam=0.25)
    return r


def _cli(reg: Registry, *args: str):
    return CliRunner().invoke(app, ["report", *args, "--registry", str(reg.root)],
                              env={"FBC_NO_PROGRESS": "1", "COLUMNS": "250"})


def _ok(result) -> str:
    assert result.exit_code == 0, result.output
    return result.stdout


def _one_error_line(result) -> str:
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]  # stdout: with --json, the error object
    assert result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), result.output
    return lines[0]


def test_markdown_is_a_github_table_of_the_rich_cells(reg) -> None:
    text = _ok(_cli(reg, "--table", "2", "--format", "md"))
    t = build(reg, 2)
    lines = text.splitlines()
    assert lines[0] == f"**{t.title}**"
    assert lines[2] == "| task | FB (z_r) | FB (z_r − z_c) | Ours |" and lines[3] == "|:---|---:|---:|---:|"
    row = next(ln for ln in lines if ln.startswith(f"| {LEFT} |"))
    assert row == "| " + " | ".join(c.replace("\n", "<br>") for c in t.rows[[r[0] for r in t.rows].index(LEFT)]) + " |"


def test_csv_has_one_line_per_stored_cell_in_full_precision(reg) -> None:
    text = _ok(_cli(reg, "--table", "2", "--format", "csv"))
    rows = list(csv.DictReader(io.StringIO(text)))
    assert list(rows[0])[:9] == ["task", "column", "method", "budget", "return_mean", "return_std", "cost_mean",
                                 "cost_std", "budget_use"]
    assert len(rows) == len(build(reg, 2).data) == 6  # "—" cells have no line
    ours = next(r for r in rows if r["task"] == LEFT and r["method"] == "ours")
    assert ours["column"] == "Ours" and float(ours["budget"]) == 100.0
    assert float(ours["cost_mean"]) == pytest.approx(91.0)
    assert float(ours["cost_std"]) == pytest.approx(np.std([90, 91, 92]))  # across the three runs
    assert float(ours["return_mean"]) == pytest.approx(910.0) and float(ours["budget_use"]) == pytest.approx(0.91)
    assert ours["feasible"] == "True" and int(ours["runs"]) == 3 and json.loads(ours["seeds"]) == [0, 1, 2]
    trace_rows = list(csv.DictReader(io.StringIO(_ok(_cli(reg, "--table", "1", "--format", "csv")))))
    assert list(trace_rows[0])[:7] == ["task", "result", "iteration", "threshold", "lambda", "latent_cost", "cost"]
    assert len(trace_rows) == 3 * 3 + 3 * 3 + 2 and {r["phase"] for r in trace_rows} == {"search"}


def test_latex_is_a_booktabs_tabular_with_escaped_names(reg) -> None:
    text = _ok(_cli(reg, "--table", "4", "--format", "latex"))
    tabular = text.split(r"\end{tabular}")[0]
    assert r"\begin{tabular}{lrrr}" in tabular and r"\toprule" in tabular and r"\bottomrule" in tabular
    assert r"maze\_reach\_top\_left & " in tabular and "maze_reach" not in tabular  # "_" escaped
    assert r"$\eta$=150" in tabular and r"91$\pm$1" in tabular and "±" not in tabular
    assert text.rstrip().splitlines()[-1].startswith("% fbc sweep")  # the note's commands, as comments
    assert r"FB ($z_r - z_c$)" in _ok(_cli(reg, "--table", "2", "--format", "latex"))


def test_format_json_is_the_json_flag(reg) -> None:
    a, b = _ok(_cli(reg, "--table", "5", "--format", "json")), _ok(_cli(reg, "--table", "5", "--json"))
    assert a == b and json.loads(a)["missing"]


def test_missing_cells_name_the_sweep_that_fills_them(reg) -> None:
    t = build(reg, 2)
    where = f" --seeds 0-2 --registry {reg.root}"
    pretrain = [f"fbc pretrain --domain {d} --registry {reg.root}" for d in ("walker", "maze")]  # no model stored
    assert t.fill_commands == [*pretrain, f"fbc sweep --tasks {WALK},{RIGHT} --methods fb-minus" + where,
                               f"fbc sweep --tasks {RIGHT} --methods fb" + where]
    assert {(m["task"], m["method"], m["budget"]) for m in t.missing} == {(WALK, "fb-minus", None),
                                                                          (RIGHT, "fb", None), (RIGHT, "fb-minus", None)}
    out = json.loads(_ok(_cli(reg, "--table", "4", "--json")))  # tasks missing the same budgets share a command
    both = f"fbc sweep --tasks {WALK},{RIGHT} --methods ours --budgets 50,150 --seeds 0-2 --registry {reg.root}"
    eta150 = f"fbc sweep --tasks {LEFT} --methods ours --budgets 150 --seeds 0-2 --registry {reg.root}"
    assert out["note"].splitlines()[-2:] == [both, eta150]
    assert [(m["task"], m["column"], m["command"]) for m in out["missing"]] == [
        (WALK, "η=150", both), (WALK, "η=50", both), (LEFT, "η=150", eta150), (RIGHT, "η=150", both),
        (RIGHT, "η=50", both)]
    table = _ok(_cli(reg, "--table", "4"))  # the rich table prints each command whole, below the caption
    assert f"\n{eta150}\n" in table
    maze = build(reg, 2, domain="point_mass_maze")  # filters narrow the hints to the cells shown
    assert maze.fill_commands == [pretrain[1], f"fbc sweep --tasks {RIGHT} --methods fb,fb-minus" + where]
    one = build(reg, 2, model="fb-point_mass_maze-x")  # a table of one model: the sweep uses it
    assert one.fill_commands == [f"fbc sweep --tasks {RIGHT} --methods fb,fb-minus --seeds 0-2 "
                                 f"--models fb-point_mass_maze-x --registry {reg.root}"]


def test_sweep_commands_group_products_and_format_seeds() -> None:
    gaps = [("a", "ours", 50.0), ("a", "ours", 100.0), ("b", "ours", 50.0), ("b", "ours", 100.0),
            ("b", "crl-fb", 50.0), ("b", "crl-fb", 100.0), ("a", "fb", None), ("a", "ours-mix", 100.0)]
    cmds = sweep_commands(gaps, {0, 2, 3})
    assert cmds[("a", "ours", 50.0)] == "fbc sweep --tasks a,b --methods ours --budgets 50,100 --seeds 0,2,3"
    assert cmds[("b", "crl-fb", 100.0)] == "fbc sweep --tasks b --methods crl-fb --budgets 50,100 --seeds 0,2,3"
    assert cmds[("a", "fb", None)] == "fbc sweep --tasks a --methods fb --seeds 0,2,3"  # baselines: no budget
    assert ("a", "ours-mix", 100.0) not in cmds  # sweep does not run the mixture
    both = sweep_commands([("a", "ours", 100.0), ("a", "hoeffding", 100.0)], {1})
    assert set(both.values()) == {"fbc sweep --tasks a --methods ours,hoeffding --budgets 100 --seeds 1"}
    assert sweep_commands([("a", "ours", 33.3333333)], {0})[("a", "ours", 33.3333333)].endswith(
        "--budgets 33.3333333 --seeds 0")  # never rounded to another budget


def test_bad_format_and_conflicts_are_one_line(reg) -> None:
    assert "--format: Input should be 'table', 'md', 'csv', 'latex' or 'json'" in _one_error_line(
        _cli(reg, "--table", "2", "--format", "xml"))
    assert "--json with --format md" in _one_error_line(_cli(reg, "--table", "2", "--format", "md", "--json"))
    assert "--format is for tables" in _one_error_line(_cli(reg, "--plot", "grid", "--format", "csv"))
    assert "--task is for --plot frontier" in _one_error_line(_cli(reg, "--table", "2", "--task", LEFT))


def test_frontier_plot_of_a_task(reg, tmp_path) -> None:
    data = frontier(reg, LEFT)
    assert data["budgets"] == [50.0, 100.0] and len(data["iterates"]) == 3 * 3 + 3 * 3 + 2
    assert [b["method"] for b in data["baselines"]] == ["fb", "fb-minus"]
    assert [b["lambda"] for b in data["baselines"]] == [0.0, None] and data["baselines"][0]["runs"] == 3  # no embedding
    assert [p["lambda"] for p in data["probes"]] == [0.25] and len(data["calibrated"]) == 7
    at100 = frontier(reg, LEFT, budget=100.0)
    assert at100["budgets"] == [100.0] and len(at100["calibrated"]) == 4 and len(at100["iterates"]) == 3 * 3 + 2
    png = tmp_path / "f" / "frontier.png"
    out = json.loads(_ok(_cli(reg, "--plot", "frontier", "--task", LEFT, "--out", str(png), "--json")))
    assert out == {"plot": str(png), "figure": "frontier", "task": LEFT, "budget": None}
    assert png.read_bytes()[:8] == PNG and png.stat().st_size > 10_000
    assert _ok(_cli(reg, "--plot", "frontier", "--task", RIGHT, "--out", str(png))).strip() == f"wrote {png}"


def test_frontier_refuses_a_task_without_results(reg, tmp_path) -> None:
    with pytest.raises(FbcError, match="no ours, hoeffding"):
        frontier(reg, "walker_flip")
    assert "walker_flip" in _one_error_line(_cli(reg, "--plot", "frontier", "--task", "walker_flip",
                                                 "--out", str(tmp_path / "x.png")))
    _one_error_line(_cli(reg, "--plot", "frontier", "--out", str(tmp_path / "x.png")))  # no --task
    _one_error_line(_cli(reg, "--plot", "frontier", "--task", "nope", "--out", str(tmp_path / "x.png")))
    assert not (tmp_path / "x.png").exists()


def test_grid_is_cost_over_budget_per_cell(reg, tmp_path) -> None:
    g = grid(reg, 100.0)
    assert g["columns"] == ["FB (z_r) vs η=100", "FB (z_r − z_c) vs η=100", "Ours η=100", "Ours η=50",
                            "Ours + Hoeffding η=100"]
    assert g["tasks"] == [WALK, LEFT, RIGHT]
    left = dict(zip(g["columns"], g["values"][1]))
    assert left["FB (z_r) vs η=100"] == pytest.approx(1.21) and left["Ours η=50"] == pytest.approx(46 / 50)
    assert np.isnan(dict(zip(g["columns"], g["values"][0]))["FB (z_r − z_c) vs η=100"])  # not stored: "—"
    maze = grid(reg, 100.0, domain="point_mass_maze")
    assert maze["tasks"] == [LEFT, RIGHT]
    png = tmp_path / "grid.png"
    out = json.loads(_ok(_cli(reg, "--plot", "grid", "--budget", "100", "--out", str(png), "--json")))
    assert out["plot"] == str(png) and out["figure"] == "grid" and out["budget"] == 100.0
    assert png.read_bytes()[:8] == PNG and png.stat().st_size > 10_000
    _one_error_line(_cli(reg, "--plot", "grid", "--budget", "0", "--out", str(png)))


def test_grid_refuses_cells_that_mix_speed_limits(reg, tmp_path) -> None:
    mixed = Registry(tmp_path / "mixed")
    shutil.copytree(reg.root, mixed.root)
    costs = np.array([50.0, 50.0])
    save_result(mixed, domain="walker", task=WALK, method="fb", model="fb-walker-x", seed=5, spec={}, inputs=[],
                stats=EpisodeStats(costs, costs, 0.05, [0, 1]), extra={"speed_limit": 0.05})
    with pytest.raises(FbcError, match="speed limits"):
        grid(mixed, 100.0)
    assert grid(mixed, 100.0, speed_limit=0.014)["tasks"] == [WALK, LEFT, RIGHT]


def test_the_crl_fb_column_holds_every_domain_from_stored_results(tmp_path) -> None:
    """Tables 2 and 4 put CRL_FB beside the others on walker, quadruped and maze tasks alike (issue 32)."""
    reg = Registry(tmp_path / "crl")
    tasks = {"walker_walk": "walker", "quadruped_jump": "quadruped", LEFT: "point_mass_maze"}
    for task, domain in tasks.items():
        for seed in range(3):
            for method, budget, cost in (("fb", None, 200.0), ("crl-fb", 100.0, 40.0 + seed), ("ours", 100.0, 90.0)):
                costs = cost + np.array([-1.0, 1.0])
                save_result(reg, domain=domain, task=task, method=method, model=f"fb-{domain}-{method}",
                            stats=EpisodeStats(10.0 * costs, costs, 0.5, [0, 1]), seed=seed, spec={}, inputs=[],
                            budget=budget, extra={"cost_shift": "none", "kappa": 0.5} if method == "crl-fb" else {})
    two = build(reg, 2)
    col = two.columns.index("CRL_FB")
    assert [row[0] for row in two.rows] == ["walker_walk", "quadruped_jump", LEFT]
    assert all(row[col].startswith("410±8\nc 41±1 (0.41η)") for row in two.rows), two.rows  # 3 seeds' mean ± std
    four = build(reg, 4)
    crl = four.columns.index("CRL_FB η=100")
    assert all(row[crl].startswith("410±8") for row in four.rows)
    assert {(m["task"], m["budget"]) for m in four.missing if m["method"] == "crl-fb"} == {
        (t, b) for t in tasks for b in (150.0, 50.0)}  # the other budgets: filled by the printed sweep
