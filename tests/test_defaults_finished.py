"""Issue 29, interrupted work: an unfinished (interrupted, step-0) model is never a default model — `fbc calibrate`,
`fbc embed`, `fbc sweep --dry-run` and `fbc demo` pick the newest *finished* one, use an unfinished one only when
it is named, and with only unfinished ones say so and how to resume them (one line, exit 2, nothing written)."""

import json
import shutil

import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.fb.checkpoint import is_finished
from fbconstrain.fb.spec import resolve_spec
from fbconstrain.fb.train import pretrain
from fbconstrain.inference.session import resolve_model
from fbconstrain.registry import Registry

TASK = "maze_reach_top_left"
SMALL = ["--episodes", "2", "--eval-episodes", "1", "--init-states", "16"]


def _cli(args, root):
    return CliRunner().invoke(app, [*args, "--registry", str(root)], env={"FBC_NO_PROGRESS": "1"})


def _files(root) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def _interrupted_run(reg: Registry, seed: int = 7) -> str:
    """A newer maze model stopped at its first progress report: its step-0 checkpoint, `finished` false."""
    spec = resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", "steps": 30, "seed": seed})

    def stop(done, total, info):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pretrain(reg, "maze", spec, progress=stop)
    newest = reg.latest("model")
    assert newest.meta["step"] == 0 and not is_finished(newest)
    return newest.id


@pytest.fixture()
def reg_path(tiny_maze_registry, tmp_path):
    root = tmp_path / "registry"
    shutil.copytree(tiny_maze_registry, root)
    return root


def test_defaults_skip_a_newer_unfinished_model_which_is_used_only_when_named(reg_path):
    reg = Registry(reg_path)
    finished = reg.latest("model").id  # the fixture's 30-step run
    unfinished = _interrupted_run(reg)
    assert resolve_model(reg, TASK, None).id == finished

    res = _cli(["sweep", "--tasks", TASK, "--methods", "fb", "--seeds", "0", "--dry-run", "--json", *SMALL], reg_path)
    assert res.exit_code == 0, res.output
    assert [p["model"] for p in json.loads(res.stdout)["plan"]] == [finished]

    cal = _cli(["calibrate", "--task", TASK, "--budget", "100", "--json", *SMALL], reg_path)
    assert cal.exit_code == 0, cal.output
    assert json.loads(cal.stdout)["model"] == finished

    named = _cli(["embed", "--task", TASK, "--model", unfinished, "--samples", "2000", "--init-states", "16",
                  "--json"], reg_path)
    assert named.exit_code == 0, named.output
    assert json.loads(named.stdout)["model"] == unfinished


@pytest.mark.parametrize("command, flag", [
    (["calibrate", "--task", TASK, "--budget", "100", *SMALL], "--model"),
    (["demo", "--task", TASK, "--points", "2", "--refine", "0", "--episodes", "1", "--eval-episodes", "1"],
     "--model"),
    (["sweep", "--tasks", TASK, "--methods", "fb", "--seeds", "0", "--dry-run", *SMALL], "--models"),
])
def test_with_only_unfinished_models_the_default_says_how_to_resume(reg_path, command, flag):
    reg = Registry(reg_path)
    reg.rm(reg.latest("model").id)  # the finished one
    unfinished = _interrupted_run(reg)
    before = _files(reg_path)
    res = _cli(command, reg_path)
    assert res.exit_code == 2, res.output
    line = " ".join(res.stderr.split())
    assert res.stderr.strip().count("\n") == 0 and "Traceback" not in res.output
    assert "no finished maze model" in line and "only unfinished" in line
    assert f"{unfinished} (step 0 of 30)" in line and f"fbc pretrain --resume {unfinished}" in line
    assert f"{flag} ID" in line
    assert _files(reg_path) == before
