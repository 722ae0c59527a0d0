"""Issue 29, "ids escape the registry": an id is a name, never a path. Every option that takes an id, on every
command, refuses a path (one line, exit 2) before anything is read, written or deleted; ``Registry`` itself
(``path_for``, the one place an id becomes a file name) refuses it too, so a sweep spec file cannot pass one."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.errors import RegistryError
from fbconstrain.registry import Registry, check_id

BAD_IDS = ["../../outside/evil", "../models/fb-maze-good", "/abs/path/x.h5", "fb-maze-good.h5", "a\\b"]
TASK = ["--task", "maze_reach_top_left"]


def _obj(reg: Registry, kind: str, id: str, **meta) -> Path:
    with reg.create(kind, domain="point_mass_maze", id=id, meta=meta) as w:
        w.file["x"] = [1.0]
    return reg.path_for(kind, id)


@pytest.fixture()
def layout(tmp_path):
    """``tmp/reg`` with a model and a result, and ``tmp/outside/evil.h5``: a whole fbconstrain object outside it,
    where ``../../outside/evil`` from ``reg/models`` points."""
    reg = Registry(tmp_path / "reg")
    _obj(reg, "model", "fb-maze-good", step=30, steps=30, finished=True)
    _obj(reg, "result", "res-maze-good")
    src = _obj(Registry(tmp_path / "elsewhere"), "model", "evil")
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "evil.h5").write_bytes(src.read_bytes())
    (outside / "evil.metrics.csv").write_text("step\n1\n")
    return tmp_path


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _commands(bad: str) -> list[list[str]]:
    """Every command and option that takes an object id, with ``bad`` in its place."""
    cal = [*TASK, "--budget", "100"]
    return [
        ["registry", "show", bad],
        ["registry", "rm", bad],
        ["registry", "cp", bad, "copy-1"],
        ["registry", "cp", "fb-maze-good", bad],
        ["embed", *TASK, "--model", bad],
        ["bisect", *TASK, "--threshold", "10", "--model", bad],
        ["calibrate", *cal, "--model", bad],
        ["calibrate", *cal, "--embedding", bad],
        ["hoeffding", *cal, "--model", bad],
        ["evaluate", *TASK, "--method", "fb", "--model", bad],
        ["evaluate", *TASK, "--method", "ours", "--calibration", bad],
        ["pretrain", "--dataset", bad],
        ["pretrain", "--resume", bad],
        ["sweep", "--tasks", "maze_reach_top_left", "--methods", "ours", "--models", f"fb-maze-good,{bad}",
         "--dry-run"],
        ["report", "--table", "2", "--model", bad],
        ["report", "--plot", bad],
    ]


@pytest.mark.parametrize("bad", BAD_IDS)
def test_every_id_option_refuses_a_path(layout, bad):
    before = _snapshot(layout)
    runner = CliRunner()
    for args in _commands(bad):
        result = runner.invoke(app, [*args, "--registry", str(layout / "reg")])
        lines = result.output.strip().splitlines()
        assert result.exit_code == 2, (args, result.output)
        assert len(lines) == 1 and "invalid id" in lines[0] and "not a path" in lines[0], (args, result.output)
        assert "Traceback" not in result.output
    assert _snapshot(layout) == before  # nothing read into, written or deleted anywhere


def test_registry_rm_traversal_leaves_the_outside_file(layout):
    result = CliRunner().invoke(app, ["registry", "rm", "../../outside/evil", "--registry", str(layout / "reg")])
    assert result.exit_code == 2 and "invalid id '../../outside/evil'" in result.output
    assert (layout / "outside" / "evil.h5").is_file() and (layout / "outside" / "evil.metrics.csv").is_file()


def test_the_refusal_names_the_flag_and_json_gets_an_error_object(layout):
    result = CliRunner().invoke(app, ["calibrate", *TASK, "--budget", "100", "--model", "../models/fb-maze-good",
                                      "--registry", str(layout / "reg"), "--json"])
    assert result.exit_code == 2
    assert "'--model'" in result.stderr
    obj = json.loads(result.stdout)
    assert obj["code"] == 2 and "invalid id" in obj["error"]


def test_sweep_spec_file_ids_are_checked(layout, tmp_path):
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({"tasks": ["maze_reach_top_left"], "methods": ["ours"],
                                "models": ["../../outside/evil"]}))
    result = CliRunner().invoke(app, ["sweep", "--spec", str(spec), "--dry-run", "--registry", str(layout / "reg")])
    assert result.exit_code == 2 and "invalid id '../../outside/evil'" in result.output, result.output


def test_registry_refuses_paths_even_to_real_files(layout):
    reg = Registry(layout / "reg")
    real = layout / "outside" / "evil.h5"
    for ref in (str(real), "../../outside/evil", "evil.h5"):
        with pytest.raises(RegistryError, match="not a path"):
            reg.resolve(ref)
    with pytest.raises(RegistryError, match="not a path"):
        reg.path_for("model", "../x")
    with pytest.raises(RegistryError, match="not a path"):
        reg.copy("fb-maze-good", "../../outside/copy")
    assert check_id("fb-maze-cpu-v5") == "fb-maze-cpu-v5"


def test_rm_trusts_the_file_name_not_the_header(layout):
    """A crafted header id (``../../outside/evil``) must not steer which side files ``rm`` deletes."""
    reg = Registry(layout / "reg")
    path = reg.path_for("model", "fb-maze-good")
    (path.parent / "fb-maze-good.metrics.csv").write_text("step\n1\n")
    with h5py.File(path, "a") as f:
        f.attrs["id"] = "../../outside/evil"
    reg.rm("fb-maze-good")
    assert not path.exists() and not (path.parent / "fb-maze-good.metrics.csv").exists()
    assert (layout / "outside" / "evil.metrics.csv").is_file() and (layout / "outside" / "evil.h5").is_file()


def test_rm_and_cp_leave_the_side_files_of_a_longer_id(tmp_path):
    """``x.v2.metrics.csv`` belongs to ``x.v2``: removing or copying ``x`` leaves it alone."""
    reg = Registry(tmp_path)
    for i in ("x", "x.v2"):
        _obj(reg, "model", i)
        (tmp_path / "models" / f"{i}.metrics.csv").write_text("step\n1\n")
    reg.copy("x", "y")
    reg.rm("x")
    assert sorted(p.name for p in (tmp_path / "models").iterdir()) == [
        "x.v2.h5", "x.v2.metrics.csv", "y.h5", "y.metrics.csv"]
