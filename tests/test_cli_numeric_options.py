"""Every numeric option of every command (nested groups included), found by walking the Typer app, at 0, −1, nan
and inf: a value the option does not take is refused with exit 2 and one error line (the command's own
``error: …``, Click's usage errors included) that names the flag as typed, no traceback, nothing on stdout and nothing written in the registry.

The values an option legitimately takes are listed in :data:`VALID` and not run (they would start real work).
A new command or option is walked automatically; a new command needs its otherwise-valid arguments in
:data:`BASE`.
"""

import math

import numpy as np
import pytest
import typer.main
from typer.testing import CliRunner

from _cli import registry_copy
from fbconstrain.cli.app import app
from fbconstrain.envs.tasks import flatten_obs, make_domain_env
from fbconstrain.registry import Registry

TASK = "maze_reach_top_left"
VALUES = ("0", "-1", "nan", "inf")
BUFFER = "<exorl-buffer>"  # replaced by a real ExORL buffer folder
MODEL = "<model>"  # replaced by the id of the registry's tiny model

# Otherwise-valid arguments of each command, kept small: if a bad value were accepted the work stays short.
BASE = {
    "demo": ["--task", TASK, "--points", "2", "--refine", "0", "--episodes", "1", "--eval-episodes", "1"],
    "tasks": ["--domain", "maze"],
    "collect": ["--domain", "maze", "--episodes", "1", "--workers", "1"],
    "import-exorl": [BUFFER, "--domain", "maze"],
    "pretrain": ["--domain", "maze", "--preset", "tiny", "--steps", "2", "--device", "cpu"],
    "evaluate": ["--task", TASK, "--episodes", "1", "--samples", "500"],
    "embed": ["--task", TASK, "--samples", "500", "--init-states", "8"],
    "bisect": ["--task", TASK, "--threshold", "0", "--samples", "500", "--init-states", "8"],
    "calibrate": ["--task", TASK, "--budget", "100", "--episodes", "1", "--eval-episodes", "1", "--samples", "500",
                  "--init-states", "8"],
    "hoeffding": ["--task", TASK, "--budget", "100", "--max-episodes", "1", "--episodes-init", "1",
                  "--eval-episodes", "1", "--samples", "500", "--init-states", "8"],
    "frontier": ["--task", TASK, "--points", "2", "--refine", "0", "--episodes", "1", "--samples", "500"],
    "report": ["--table", "2"],
    "registry cp": [MODEL, "fb-copy", "--slim"],
    "sweep": ["--tasks", TASK, "--methods", "fb", "--dry-run"],
}
# Arguments an option needs beside the base ones to be read at all.
NEEDS = {("evaluate", "--lambda"): ["--method", "ours"]}

# Values of VALUES an option legitimately takes ("*": every command with that option). Not run.
VALID = {
    ("*", "--seed"): {"0"},  # seeds are integers ≥ 0
    # a budget η is > 0 for every command (inference/calibration/online.py BUDGET_RULE): 0, -1, nan and inf are all refused
    ("bisect", "--threshold"): {"0", "-1"},  # η′ is in model units and may be negative (paper Table 1)
    ("bisect", "--margin"): {"0"},  # ε_latent ≥ 0 (0: the default)
    ("calibrate", "--margin"): {"0"},
    ("calibrate", "--safe-z"): {"0"},  # z = 0: the safe selection's bound is the fit itself
    ("bisect", "--probe-points"): {"0"},  # 0 = no probe grid
    ("calibrate", "--probe-points"): {"0"},
    ("hoeffding", "--probe-points"): {"0"},
    ("evaluate", "--lambda"): {"0"},  # z_0 = z_r
    ("pretrain", "--conservative-alpha"): {"0"},  # a fixed α = 0: the penalty logged, not applied
    ("collect", "--rest-share"): {"0"},  # a probability (0: the default)
    ("collect", "--rnd-warmup"): {"0"},  # no warm-up steps
    # pretrain: 0 switches these off (their defaults in some presets)
    ("pretrain", "--lr-decay"): {"0"},
    ("pretrain", "--ema-tau"): {"0"},
    ("pretrain", "--fourier-features"): {"0"},
    ("pretrain", "--ortho-coef"): {"0"},
    ("pretrain", "--z-mix-ratio"): {"0"},
    ("pretrain", "--policy-noise"): {"0"},
    ("pretrain", "--noise-clip"): {"0"},
    ("pretrain", "--grad-clip"): {"0"},
    ("pretrain", "--sample-rows"): {"0"},
    ("sweep", "--gpus-per-job"): {"0"},  # pretraining jobs on CPU
    ("frontier", "--refine"): {"0"},  # the initial grid alone
    ("demo", "--refine"): {"0"},
    ("demo", "--safe-z"): {"0"},
    ("frontier", "--safe-z"): {"0"},  # as calibrate's
}


def _walk(cmd, path):
    if hasattr(cmd, "commands"):  # a group (the app, `registry`)
        for name, sub in cmd.commands.items():
            yield from _walk(sub, path + [name])
    else:
        yield path, cmd


def _number_type(param):
    """int or float for a numeric option (Typer ≥ 0.29 describes types itself, older Typer through click)."""
    desc = getattr(param, "type_descriptor", None)
    if desc is not None:
        return desc.annotation if desc.annotation in (int, float) else None
    name = getattr(getattr(param, "type", None), "name", "")
    return {"integer": int, "integer range": int, "float": float, "float range": float}.get(name)


def _commands():
    return list(_walk(typer.main.get_command(app), []))


def _numeric_options():
    for path, cmd in _commands():
        for p in cmd.params:
            if p.param_type_name == "option" and _number_type(p) is not None:
                yield " ".join(path), p.opts[0], cmd


def _valid(command, option):
    return VALID.get((command, option), set()) | VALID.get(("*", option), set())


OPTIONS = {(c, o): cmd for c, o, cmd in _numeric_options()}
CASES = [(c, o, v) for c, o in OPTIONS for v in VALUES if v not in _valid(c, o)]


def test_the_walk_reaches_every_command():
    commands = {" ".join(path) for path, _ in _commands()}
    assert {"registry list", "registry show", "registry rm", "registry cp", "registry clean"} <= commands
    walked = {c for c, _ in OPTIONS}
    assert walked <= set(BASE), f"give {sorted(walked - set(BASE))} otherwise-valid arguments in BASE"
    assert walked == set(BASE) and len(CASES) > 250
    for command, option in VALID:  # the exception table names real options only
        assert (command == "*" and any(o == option for _, o in OPTIONS)) or (command, option) in OPTIONS


@pytest.fixture(scope="module")
def registry(tiny_maze_registry, tmp_path_factory):
    return registry_copy(tiny_maze_registry, tmp_path_factory, "numeric_options")


@pytest.fixture(scope="module")
def exorl_buffer(tmp_path_factory):
    """One real maze episode in ExORL's layout, so that import-exorl has a file it would import."""
    env, rng = make_domain_env("maze", seed=0), np.random.default_rng(0)
    ts = env.reset()
    obs, act, phys, rew = [flatten_obs(ts.observation)], [np.zeros(2, np.float32)], [env.physics.get_state()], [0.0]
    for _ in range(1000):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        ts = env.step(a)
        obs.append(flatten_obs(ts.observation))
        act.append(a)
        phys.append(env.physics.get_state())
        rew.append(ts.reward)
    folder = tmp_path_factory.mktemp("exorl") / "buffer"
    folder.mkdir()
    np.savez_compressed(folder / "20220101T000000_0_1000.npz", observation=np.array(obs, np.float32),
                        action=np.array(act, np.float32), reward=np.array(rew, np.float32).reshape(-1, 1),
                        discount=np.ones((1001, 1), np.float32), physics=np.array(phys, np.float64))
    return folder


def _snapshot(root):
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}


def _without(args, option):
    out, i = [], 0
    while i < len(args):
        if args[i] == option:
            i += 2
            continue
        out.append(args[i])
        i += 1
    return out


@pytest.mark.parametrize("command, option, value", CASES)
def test_bad_number_is_refused_in_one_line(registry, exorl_buffer, command, option, value):
    cmd = OPTIONS[(command, option)]
    model = Registry(registry).list("model")[0].id
    base = [str(exorl_buffer) if a == BUFFER else model if a == MODEL else a for a in BASE[command]]
    args = command.split() + _without(base, option) + NEEDS.get((command, option), []) + [option, value]
    if any("--registry" in p.opts for p in cmd.params):
        args += ["--registry", str(registry)]
    before = _snapshot(registry)
    result = CliRunner().invoke(app, args, env={"FBC_NO_PROGRESS": "1", "FBC_HOME": str(registry)})
    assert result.exit_code == 2, f"{' '.join(args)} → exit {result.exit_code}: {result.output.strip()[-300:]}"
    assert "Traceback" not in result.output and result.stdout == ""
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), lines  # Click's usage errors too (issue 29)
    assert option in lines[0], lines  # the message names the flag the user typed, not a field's name
    assert _snapshot(registry) == before  # nothing new, nothing changed


def test_the_exception_table_holds_finite_values_only():
    for (command, option), values in VALID.items():
        assert values <= set(VALUES), (command, option)
        for v in values:
            assert math.isfinite(float(v))  # nan and inf are never valid for any option
