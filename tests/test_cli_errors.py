"""Issue 29, smaller things: Click's own usage errors are one line like every other error; each message names
the flag the user typed; near-miss names get "did you mean"; with ``--json`` an error also puts one JSON object
on stdout; ``fbc registry list`` reads at 80 columns and shows a model's training progress."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.registry import Registry

TASK = ["--task", "maze_reach_top_left"]


def _one_line(args: list[str], *words: str, registry=None) -> str:
    extra = ["--registry", str(registry)] if registry is not None else []
    result = CliRunner().invoke(app, [*args, *extra])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2, (args, result.output)
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.output)
    for w in words:
        assert w in lines[0], (args, lines[0])
    return lines[0]


@pytest.mark.parametrize("args, flag", [
    (["collect", "--episodes", "zero"], "'--episodes'"),
    (["collect", "--workers", "x"], "'--workers'"),
    (["calibrate", "--budget", "100"], "'--task'"),
    (["sweep", "--workers", "x"], "'--workers'"),
    (["nosuchcommand"], "nosuchcommand"),
])
def test_usage_errors_are_one_line(tmp_path, args, flag):
    """Click printed "Usage: … / Try … / Error: …" (3–4 lines) for these."""
    line = _one_line(args, flag, registry=tmp_path)
    assert "Usage:" not in line and "--help" in line


def test_usage_error_of_the_installed_command_is_one_line():
    """The same through ``fbc``'s entry point (``main()``), not only through the test runner."""
    run = subprocess.run([sys.executable, "-m", "fbconstrain", "collect", "--episodes", "zero"], capture_output=True,
                         text=True, env=dict(os.environ, FBC_NO_PROGRESS="1"), timeout=60)
    assert run.returncode == 2 and run.stdout == ""
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith("error: invalid value for '--episodes': ") and "Traceback" not in run.stderr
    assert line.endswith("(see python -m fbconstrain collect --help)")


def test_help_still_works():
    runner = CliRunner()
    for args in (["--help"], ["collect", "--help"], ["registry", "--help"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0 and "Usage:" in result.output, args
    bare = runner.invoke(app, ["registry"])  # a bare group shows its help, as before
    assert "Usage:" in bare.output and "list" in bare.output


def test_messages_name_the_flag_typed(tmp_path):
    """``calibrate --safe-z nan`` said ``--z``, a flag that does not exist."""
    line = _one_line(["calibrate", *TASK, "--budget", "100", "--safe-z", "nan"], "--safe-z", registry=tmp_path)
    assert "--z:" not in line and " --z " not in line


@pytest.mark.parametrize("args, suggestion", [
    (["calibrate", "--task", "walker_rnu", "--budget", "100"], "'walker_run'"),
    (["calibrate", "--task", "maze_reach_topleft", "--budget", "100"], "'maze_reach_top_left'"),
    (["calibrate", *TASK, "--budget", "100", "--method", "ourz"], "'ours'"),
    (["evaluate", *TASK, "--method", "ourz"], "'ours'"),
    (["sweep", "--tasks", "maze_reach_top_left", "--methods", "ourz", "--dry-run"], "'ours'"),
    (["collect", "--domain", "walkr"], "'walker'"),
])
def test_near_misses_get_did_you_mean(tmp_path, args, suggestion):
    _one_line(args, f"did you mean {suggestion}?", registry=tmp_path)


@pytest.mark.parametrize("args", [
    ["calibrate", "--task", "walker_rnu", "--budget", "100", "--json"],  # an engine error
    ["collect", "--episodes", "0", "--json"],  # a usage error
])
def test_json_errors_put_one_object_on_stdout(tmp_path, args):
    result = CliRunner().invoke(app, [*args, "--registry", str(tmp_path)])
    assert result.exit_code == 2
    assert len(result.stderr.strip().splitlines()) == 1 and result.stderr.startswith("error: ")
    obj = json.loads(result.stdout)  # exactly one JSON document
    assert obj["code"] == 2 and obj["error"] == result.stderr.strip().removeprefix("error: ")


def _model(reg: Registry, id: str, step: int, steps: int, finished: bool) -> None:
    with reg.create("model", domain="quadruped", id=id, spec={"method": "fb"},
                    meta={"step": step, "steps": steps, "finished": finished}) as w:
        w.file["x"] = [0.0]


def test_registry_list_reads_at_80_columns(tmp_path):
    """``COLUMNS=80 fbc registry list``: 2,929 wrapped lines, headers broken mid-word, before."""
    reg = Registry(tmp_path)
    done, part = "fb-quadruped-20261214-071500-3fa2", "fb-quadruped-20261219-000000-beef"
    _model(reg, done, 30000, 30000, True)
    _model(reg, part, 12000, 30000, False)
    results = []
    for task in ("maze_reach_top_left", "maze_reach_top_right", "maze_reach_bottom_right"):
        with reg.create("result", domain="point_mass_maze", seed=2, inputs=[done],
                        meta={"task": task, "method": "crl-fb-zero-shot", "budget": 150.0}) as w:
            w.file["returns"] = [0.0]
        results.append(w.id)
    run = subprocess.run([sys.executable, "-m", "fbconstrain", "registry", "list", "--registry", str(tmp_path)],
                         capture_output=True, text=True, timeout=60,
                         env=dict(os.environ, COLUMNS="80", FBC_NO_PROGRESS="1"))
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    assert len(lines) < 25
    text = run.stdout
    for word in ("created", "progress", "about"):  # headers whole
        assert word in text
    for rid in (done, part, *results):  # ids whole, on one line
        assert any(rid in line for line in lines), rid
    assert "12000/30000 unfinished" in text and "30000/30000" in text
    assert "30000/30000 unfinished" not in text
    for task in ("maze_reach_top_left", "maze_reach_top_right", "maze_reach_bottom_right"):  # never cut
        assert task in text
