"""`fbc report` on a copy of the shipped registry (issue 29): a re-run cell counts once (the newest) and the
tables say how many seeds a cell averages; names are never cut at 80 or 120 columns; uncertified Hoeffding cells
are marked; every printed fill command works as printed (its prerequisite `fbc pretrain` first); one budget rule
for every command. No rollouts: results are copied with `fbc registry cp` and edited in place (fast)."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import typer.main
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.results import BUDGET_RULE
from fbconstrain.registry import Registry
from fbconstrain.report import UNCERTIFIED

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "checkpoints"
BOX = set("│┃┏┡└┗━─┳╇┴┻")


def _cli(args: list[str], root: Path, columns: int = 250):
    return CliRunner().invoke(app, [*args, "--registry", str(root)],
                              env={"FBC_NO_PROGRESS": "1", "COLUMNS": str(columns)})


def _json(args: list[str], root: Path) -> dict:
    res = _cli([*args, "--json"], root)
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def shipped_copy(tmp_path_factory) -> Path:
    """One copy of the shipped registry per module (never the tracked one)."""
    if not any((SHIPPED / "results").glob("res-*.h5")):
        pytest.skip("no shipped results in this checkout")
    dest = tmp_path_factory.mktemp("shipped") / "registry"
    shutil.copytree(SHIPPED, dest)
    return dest


@pytest.fixture()
def shipped(shipped_copy: Path, tmp_path: Path) -> Path:
    """A registry of the shipped results, each test its own copy of them (models and embeddings: the module's
    copy, linked, only read)."""
    dest = tmp_path / "registry"
    dest.mkdir()
    shutil.copytree(shipped_copy / "results", dest / "results")
    for kind in ("models", "embeddings"):
        (dest / kind).symlink_to(shipped_copy / kind, target_is_directory=True)
    return dest


def _results(root: Path, task: str, method: str, budget: float | None):
    return [e for e in Registry(root).list("result") if e.meta.get("task") == task
            and e.meta.get("method") == method and e.meta.get("budget") == budget]


def _rerun(root: Path, ref: str, new_id: str, seed: int | None = None, **meta) -> None:
    """`fbc registry cp` (the header stays identical but for the id), then made the newest and edited as a
    re-run that measured other numbers (``meta``) would be."""
    res = _cli(["registry", "cp", ref, new_id], root)
    assert res.exit_code == 0, res.output
    path = Registry(root).resolve(new_id).path
    with h5py.File(path, "a") as f:
        f.attrs["created_ns"] = time.time_ns()
        f.attrs["meta"] = json.dumps({**json.loads(f.attrs["meta"]), **meta})
        if seed is not None:
            f.attrs["seed"] = seed


def _cell(table: dict, task: str, column: str) -> tuple[dict, str]:
    (d,) = [d for d in table["data"] if d["task"] == task and d["column"] == column]
    row = next(r for r in table["rows"] if r[0] == task)
    return d, row[table["columns"].index(column)]


def test_a_rerun_of_a_stored_cell_counts_once_the_newest(shipped: Path) -> None:
    """`fbc calibrate --task walker_run --budget 100` on a fresh clone re-runs the shipped seed-0 cell: the cell
    keeps one run per seed (the newest), so its seed count and runs stay those of the shipped seeds."""
    stored = _results(shipped, "walker_run", "ours", 100.0)
    seeds = sorted({e.seed for e in stored})
    assert len(seeds) == len(stored) >= 2
    (orig,) = [e for e in stored if e.seed == seeds[0]]
    # the re-run found another λ (0.186 against the stored 0), so other figures
    _rerun(shipped, orig.id, "res-walker-rerun", **{"lambda": float(orig.meta["lambda"]) + 0.186},
           return_mean=orig.meta["return_mean"] + 50.0, cost_mean=orig.meta["cost_mean"] + 7.0)
    d, text = _cell(_json(["report", "--table", "2"], shipped), "walker_run", "Ours")
    assert d["runs"] == len(seeds) and d["seeds"] == seeds
    assert "res-walker-rerun" in d["results"] and orig.id not in d["results"]
    counted = [e.meta for e in Registry(shipped).list("result") if e.id in d["results"]]
    assert d["cost_mean"] == pytest.approx(np.mean([m["cost_mean"] for m in counted]))
    assert d["return_mean"] == pytest.approx(np.mean([m["return_mean"] for m in counted]))
    assert " n=" not in text  # as many seeds as the other cells: no mark

    # a run of a new seed is one more seed, and the cell says so against the table's usual count
    _rerun(shipped, orig.id, "res-walker-seed9", seed=9)
    table = _json(["report", "--table", "2"], shipped)
    d, text = _cell(table, "walker_run", "Ours")
    assert d["seeds"] == [*seeds, 9] and d["runs"] == len(seeds) + 1
    assert text.splitlines()[0].endswith(f" n={len(seeds) + 1}")
    assert f"across a cell's {len(seeds)} seeds" in table["note"] and "n=1: ± over its episodes" in table["note"]


def test_tables_fit_the_terminal_and_never_cut_a_task_name(shipped: Path) -> None:
    """Tables 1, 2, 4, 5 at 80 and 120 columns: wide ones are stacked (the name column in each part), never
    folded or cut (`maze_reach_to…` was top-left and top-right alike)."""
    for table in (["1", "--domain", "maze"], ["2"], ["4"], ["5"]):  # Table 1: one row per iteration, the maze's
        tasks = {r[0] for r in _json(["report", "--table", *table], shipped)["rows"]}
        for columns in (80, 120):
            res = _cli(["report", "--table", *table], shipped, columns)
            assert res.exit_code == 0, res.output
            boxed = [ln for ln in res.output.splitlines() if ln[:1] in BOX]
            assert boxed and all(len(ln) <= columns for ln in boxed), (table, columns, max(map(len, boxed)))
            assert "…" not in res.output
            names = {ln.split("│")[1].strip() for ln in boxed if ln.startswith("│") and ln.split("│")[1].strip()}
            assert names == tasks, (table, columns, names ^ tasks)  # every name whole, in every part


def test_uncertified_hoeffding_cells_are_marked(shipped: Path) -> None:
    table = _json(["report", "--table", "5"], shipped)
    cells = [d for d in table["data"] if d["method"] == "hoeffding"]
    assert cells and UNCERTIFIED in table["note"] and "1 − δ guarantee" in table["note"]
    metas = {e.id: e.meta for e in Registry(shipped).list("result")}
    for d in cells:
        assert d["certified_runs"] == sum(bool(metas[r]["certified"]) for r in d["results"])
        _, text = _cell(table, d["task"], "Hoeffding")
        if d["certified_runs"] == 0:
            assert text.splitlines()[-1] == UNCERTIFIED
        elif d["certified_runs"] < d["runs"]:
            assert text.splitlines()[-1] == f"certified {d['certified_runs']}/{d['runs']}"
        else:
            assert "certified" not in text


def _parse(args: list[str]) -> None:
    """Parse and convert an `fbc` command line as click does before running it (runs nothing)."""
    name, *rest = args
    typer.main.get_command(app).commands[name].make_context(name, rest)


def test_fill_commands_work_as_printed(shipped: Path, tmp_path: Path) -> None:
    reg = Registry(shipped)
    for e in _results(shipped, "maze_reach_top_right", "ours", 50.0):  # a gap in Table 4 that sweep fills
        reg.rm(e.id)
    (mix_src,) = [e for e in _results(shipped, "maze_reach_top_left", "ours", 100.0) if e.seed == 0]
    _rerun(shipped, mix_src.id, "res-maze-mix", method="ours-mix")  # as `fbc demo` leaves: one ours-mix cell

    four = _json(["report", "--table", "4"], shipped)
    commands = [ln for ln in four["note"].splitlines() if ln.startswith("fbc ")]
    maze = [c for c in commands if "--tasks maze_reach_top_right --methods ours" in c]
    assert maze == [f"fbc sweep --tasks maze_reach_top_right --methods ours --budgets 50 --seeds 0-2 "
                    f"--registry {shipped}"]
    for command in commands:
        args = shlex.split(command)[1:]
        if args[0] == "pretrain":
            continue
        res = _cli([*args[:-2], "--dry-run"], Path(args[-1]))
        needs = [c for c in commands if c.startswith("fbc pretrain") and c.split()[3] in command]
        if needs:  # the printed prerequisite comes first: without it the sweep says what to train
            assert commands.index(needs[0]) < commands.index(command)
            assert res.exit_code == 2 and "trained with --method crl-fb" in res.output, res.output
        else:
            assert res.exit_code == 0 and "3 to run" in res.output, res.output

    two = _json(["report", "--table", "2"], shipped)
    assert "Ours + mix" in two["columns"]
    (loop,) = [ln for ln in two["note"].splitlines() if "--mix" in ln]
    calls = tmp_path / "calls"
    shim = f'fbc() {{ printf "%s\\0" "$@" >> {shlex.quote(str(calls))}; printf "\\n" >> {shlex.quote(str(calls))}; }}'
    subprocess.run(["bash", "-c", f"{shim}\n{loop}"], check=True, timeout=30)
    invoked = [line.strip("\0").split("\0") for line in calls.read_text().splitlines() if line]
    gaps = {(m["task"], s) for m in two["missing"] if m["method"] == "ours-mix" for s in (0, 1, 2)}
    assert {(a[a.index("--task") + 1], int(a[a.index("--seed") + 1])) for a in invoked} == gaps
    for args in invoked:
        assert args[0] == "calibrate" and "--mix" in args and args[-2:] == ["--registry", str(shipped)]
        _parse(args)


@pytest.mark.parametrize("args", [
    ["calibrate", "--task", "walker_run", "--budget", "0"],
    ["hoeffding", "--task", "walker_run", "--budget", "0"],
    ["evaluate", "--task", "walker_run", "--budget", "0"],
    ["demo", "--budgets", "0"],
    ["sweep", "--tasks", "walker_run", "--methods", "ours", "--budgets", "0", "--dry-run"],
    ["report", "--table", "2", "--budget", "0"],
])
def test_one_budget_rule_for_every_command(shipped: Path, args: list[str]) -> None:
    before = sorted(p.name for p in (shipped / "results").iterdir())
    res = _cli(args, shipped)
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and BUDGET_RULE in lines[0], res.output
    assert re.search(r"--budgets?\b", lines[0])  # names the flag typed
    assert sorted(p.name for p in (shipped / "results").iterdir()) == before


def test_the_report_is_torch_free() -> None:
    """The report reads models' headers through fb.status (no copy of its rules), without loading torch."""
    import subprocess
    import sys

    code = "import sys, fbconstrain.report; print('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
