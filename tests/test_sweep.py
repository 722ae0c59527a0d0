"""``fbc sweep``: the grid's expansion and validation, skip-existing, failures collected, the local pool and Ray
backends on the tiny maze model, pretraining jobs resumed, and bad input refused before anything is written."""

import json
import shutil
import time

import pytest
from pydantic import ValidationError
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.errors import FbcError
from fbconstrain.registry import Registry
from fbconstrain.sweep.backends import check_address
from fbconstrain.sweep.grid import Cell, SweepSpec, expand, expand_tasks, load_spec_file, parse_seeds
from fbconstrain.sweep.plan import RESUME, RUN, SKIP, plan

runner = CliRunner()
LEFT, RIGHT = "maze_reach_top_left", "maze_reach_top_right"
SMALL = ["--episodes", "2", "--eval-episodes", "1", "--init-states", "16"]


@pytest.fixture()
def reg_path(tiny_maze_registry, tmp_path):
    root = tmp_path / "registry"
    shutil.copytree(tiny_maze_registry, root)
    return root


def sweep(*args: str):
    res = runner.invoke(app, ["sweep", *args])
    return res, (json.loads(res.stdout) if "--json" in args and res.stdout.strip() else None)


def files(root) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


# ------------------------------------------------------------------------------------------ the grid
def test_seed_ranges_and_task_globs():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("3, 0-1,1") == [3, 0, 1]
    assert expand_tasks(["walker_*"]) == ["walker_stand", "walker_walk", "walker_run", "walker_flip"]
    assert expand_tasks(["maze_reach_top_left", "maze_*"])[0] == "maze_reach_top_left"
    with pytest.raises(FbcError, match="no task matches"):
        expand_tasks(["walkr_*"])
    with pytest.raises(FbcError):
        parse_seeds("0-x")


def test_baselines_take_no_budget_and_seeds_run_outermost():
    spec = SweepSpec(tasks=[LEFT, RIGHT], methods=["fb", "ours", "crl-fb"], budgets=[50, 100], seeds=[0, 1])
    cells = expand(spec)
    assert len(cells) == 2 * 2 * (1 + 2 + 2)  # seeds × tasks × (fb + ours × 2 budgets + crl-fb × 2 budgets)
    assert [c.seed for c in cells] == [0] * 10 + [1] * 10
    assert Cell("evaluate", "fb", 0, task=LEFT) in cells and all(c.budget is None for c in cells if c.method == "fb")
    assert {c.budget for c in cells if c.method == "ours"} == {50.0, 100.0}
    assert len(expand(SweepSpec(domains=["maze"], methods=["fb"]))) == 4  # every task of the domain
    assert [c.domain for c in expand(SweepSpec(stage="pretrain", domains=["walker", "maze"], seeds=[0]))] == [
        "walker", "point_mass_maze"]


@pytest.mark.parametrize("fields, message", [
    ({}, "the grid is empty"),
    ({"tasks": [LEFT], "seeds": []}, "the grid is empty"),
    ({"tasks": [LEFT], "methods": ["sac"]}, "unknown method 'sac'"),
    ({"tasks": [LEFT], "budgets": [0]}, "budgets must be > 0"),
    ({"tasks": [LEFT], "budgets": [-5, 100]}, "budgets must be > 0"),
    ({"stage": "pretrain", "domains": ["maze"], "methods": ["ours"]}, "unknown method 'ours' for stage pretrain"),
    ({"tasks": [LEFT], "colour": "red"}, "Extra inputs"),
])
def test_the_spec_refuses_what_cannot_be_a_grid(fields, message):
    with pytest.raises(ValidationError, match=message):
        SweepSpec(**fields)


def test_a_toml_spec_file_is_read_flat_or_under_sweep(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\ntasks = ["maze_*"]\nmethods = ["fb", "ours"]\nbudgets = [50, 100]\nseeds = "0-2"\n')
    spec = SweepSpec(**load_spec_file(f))
    assert spec.seeds == [0, 1, 2] and len(expand(spec)) == 3 * 4 * 3
    bad = tmp_path / "b.toml"
    bad.write_text("tasks = [")
    with pytest.raises(FbcError, match="cannot parse spec file"):
        load_spec_file(bad)


def test_the_cli_reads_a_spec_file_flags_override_it_and_dry_run_writes_nothing(reg_path, tmp_path):
    f = tmp_path / "sweep.toml"
    f.write_text(f'[sweep]\ntasks = ["{LEFT}"]\nmethods = ["fb", "ours"]\nbudgets = [50, 100]\nseeds = "0-2"\n')
    before = files(reg_path)
    res, out = sweep("--spec", str(f), "--seeds", "4", "--registry", str(reg_path), "--dry-run", "--json")
    assert res.exit_code == 0, res.output
    assert [p["cell"] for p in out["plan"]] == [f"{LEFT} fb seed 4", f"{LEFT} ours η=50 seed 4",
                                                f"{LEFT} ours η=100 seed 4"]
    assert out["to_run"] == 3 and out["ran"] == 0 and files(reg_path) == before
    f.write_text("[sweep]\ntasks = ['maze_*']\nepisodes = 0\n")
    bad = runner.invoke(app, ["sweep", "--spec", str(f), "--registry", str(reg_path)])
    assert bad.exit_code == 2 and "--episodes" in bad.output and files(reg_path) == before


# ------------------------------------------------------------------------------------------ running
def test_a_killed_sweep_resumes_exactly_the_missing_cell(reg_path):
    args = ["--registry", str(reg_path), "--tasks", LEFT, "--methods", "fb,ours", "--budgets", "100",
            "--seeds", "0-1", "--workers", "2", *SMALL, "--json"]
    res, out = sweep(*args)
    assert res.exit_code == 0, res.output
    assert (out["cells"], out["ran"], out["failed"]) == (4, 4, 0)
    reg = Registry(reg_path)
    results = reg.list("result")
    assert sorted((e.meta["method"], e.meta["budget"], e.seed) for e in results) == [
        ("fb", None, 0), ("fb", None, 1), ("ours", 100.0, 0), ("ours", 100.0, 1)]
    assert {e.meta["sweep"] for e in results} == {f"{LEFT} fb seed 0", f"{LEFT} fb seed 1",
                                                 f"{LEFT} ours η=100 seed 0", f"{LEFT} ours η=100 seed 1"}
    gone = next(e for e in results if e.meta["method"] == "ours" and e.seed == 1)
    reg.rm(gone.id)
    res, again = sweep(*args)
    assert res.exit_code == 0, res.output
    assert (again["skipped"], again["ran"]) == (3, 1)
    assert [o["label"] for o in again["outcomes"]] == [f"{LEFT} ours η=100 seed 1"]
    res, dry = sweep(*args, "--dry-run")
    assert dry["to_run"] == 0 and {p["action"] for p in dry["plan"]} == {SKIP}


def test_a_failing_cell_is_listed_while_the_others_finish(reg_path):
    # the tiny dataset never reaches the top-right room: its z_r is 0, so that task's cells cannot run
    res = runner.invoke(app, ["sweep", "--registry", str(reg_path), "--tasks", f"{LEFT},{RIGHT}", "--methods", "fb",
                              "--seeds", "0", "--workers", "2", *SMALL])
    assert res.exit_code == 1
    assert f"failed: {RIGHT} fb seed 0: z_r = 0 for {RIGHT}" in " ".join(res.output.split())
    assert "Traceback" not in res.output
    stored = Registry(reg_path).list("result")
    assert [(e.meta["task"], e.meta["method"]) for e in stored] == [(LEFT, "fb")]


def test_the_ray_backend_runs_cells_as_ray_tasks(reg_path):
    pytest.importorskip("ray")
    res, out = sweep("--registry", str(reg_path), "--tasks", LEFT, "--methods", "fb,fb-minus", "--seeds", "0",
                     "--backend", "ray", "--workers", "2", *SMALL, "--json")
    assert res.exit_code == 0, res.output
    assert out["backend"] == "ray" and (out["ran"], out["failed"]) == (2, 0)
    stored = Registry(reg_path).list("result")
    assert sorted(e.meta["method"] for e in stored) == ["fb", "fb-minus"]
    assert {o["id"] for o in out["outcomes"]} == {e.id for e in stored}


def test_pretraining_jobs_skip_finished_resume_shorter_and_start_new(reg_path):
    reg = Registry(reg_path)
    existing = reg.latest("model").id  # the fixture's tiny run: seed 0, 30 steps
    base = ["--stage", "pretrain", "--domains", "maze", "--preset", "tiny", "--registry", str(reg_path)]
    spec = SweepSpec(stage="pretrain", domains=["maze"], seeds=[0, 1], preset="tiny", pretrain={"steps": 30,
                                                                                              "device": "cpu"})
    assert [(p.action, p.existing) for p in plan(reg, spec)] == [(SKIP, existing), (RUN, None)]
    res, out = sweep(*base, "--seeds", "0", "--steps", "36", "--workers", "1", "--json")
    assert res.exit_code == 0, res.output
    assert out["plan"][0]["action"] == RESUME and out["outcomes"][0]["id"] == existing
    assert (out["outcomes"][0]["start_step"], out["outcomes"][0]["steps"]) == (30, 36)
    assert reg.resolve(existing).meta["step"] == 36


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("args, message", [
    (["--methods", "fb"], "the grid is empty"),
    (["--tasks", "maze_reach_nowhere"], "unknown task"),
    (["--tasks", LEFT, "--methods", "fb,sac"], "unknown method 'sac'"),
    (["--tasks", LEFT, "--budgets", "0"], "budgets must be > 0"),
    (["--tasks", LEFT, "--budgets", "-50"], "budgets must be > 0"),
    (["--tasks", LEFT, "--methods", "crl-fb"], "trained with --method crl-fb"),
    (["--tasks", "walker_run"], "no walker model"),
    (["--tasks", LEFT, "--backend", "ray", "--address", "127.0.0.1:1"], "cannot reach a Ray cluster"),
    (["--tasks", LEFT, "--backend", "ray", "--address", "nowhere"], "--address must be auto or HOST:PORT"),
    (["--stage", "pretrain", "--domains", "walker"], "no walker dataset"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(reg_path, args, message):
    before = files(reg_path)
    t0 = time.perf_counter()
    res = runner.invoke(app, ["sweep", "--registry", str(reg_path), *args])
    assert res.exit_code == 2, res.output
    assert message in res.output and res.output.startswith("error:") and len(res.output.strip().splitlines()) == 1
    assert time.perf_counter() - t0 < 10 and files(reg_path) == before


def test_an_address_nothing_listens_on_is_refused_at_once():
    t0 = time.perf_counter()
    with pytest.raises(FbcError, match="Connection refused"):
        check_address("127.0.0.1:1")
    assert time.perf_counter() - t0 < 5


def test_a_result_of_another_precision_is_not_the_cell(reg_path):
    """A result made before fp64 deployment (no ``precision`` recorded: fp32 on some CPU's kernels) does not stand
    for a cell of today's default: the sweep runs that cell again (docs/results.md, "Same seed, same numbers")."""
    import h5py

    args = ["--registry", str(reg_path), "--tasks", LEFT, "--methods", "fb", "--seeds", "0", *SMALL, "--json"]
    res, out = sweep(*args)
    assert res.exit_code == 0 and out["ran"] == 1, res.output
    entry = Registry(reg_path).list("result")[0]
    assert entry.meta["precision"] == "fp64"
    _, dry = sweep(*args, "--dry-run")
    assert dry["to_run"] == 0
    with h5py.File(entry.path, "a") as f:  # as the results of the previous releases were stored
        f.attrs["meta"] = json.dumps({k: v for k, v in entry.meta.items() if k != "precision"}, sort_keys=True)
    _, dry = sweep(*args, "--dry-run")
    assert dry["to_run"] == 1 and [p["action"] for p in dry["plan"]] == [RUN]
