"""Issue 29, interrupted work, on the real code paths: SIGINT/SIGTERM during `fbc pretrain` (a subprocess) write a
whole checkpoint at the step reached and the resumed run continues from it bit for bit; re-running the same
`fbc pretrain` continues an interrupted run; a `fbc sweep` driver killed with SIGKILL leaves no worker alive and
a re-run skips exactly the stored cells."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.fb.agent import FBAgent
from fbconstrain.fb.checkpoint import is_finished, load_checkpoint
from fbconstrain.fb.interrupts import Interrupted
from fbconstrain.fb.metrics import metrics_paths
from fbconstrain.fb.runs import unfinished_run
from fbconstrain.fb.spec import resolve_spec
from fbconstrain.fb.train import pretrain, resume
from fbconstrain.registry import Registry

from _maze_data import maze_rollouts
from _checkpoints import assert_same_training_state

TASK = "maze_reach_top_left"
ENV = {**os.environ, "FBC_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}


def _cli(args, root):
    return CliRunner().invoke(app, [*args, "--registry", str(root)], env={"FBC_NO_PROGRESS": "1"})


_STARTED: list[subprocess.Popen] = []


def _default_signals() -> None:
    """In the child: SIGINT and SIGTERM at their defaults, as in a terminal's job (a suite started in the
    background hands its children SIGINT ignored, which fbc rightly keeps ignored)."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)


def _fbc(*args: str, output: int = subprocess.PIPE, group: bool = False) -> subprocess.Popen:
    """``fbc ARGS`` in a subprocess (``group``: in a process group of its own, as a terminal's foreground job)."""
    proc = subprocess.Popen([sys.executable, "-m", "fbconstrain", *args], env=ENV, stdout=output, stderr=output,
                            text=True, start_new_session=group, preexec_fn=_default_signals)
    _STARTED.append(proc)
    return proc


@pytest.fixture(autouse=True)
def _no_stray_process():
    """A failed test must not leave its fbc child training (it would hold a core for the rest of the suite)."""
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)


def _wait_for(condition, timeout: float = 60.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def tiny(**changes):
    return resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", **changes})


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("interrupts")
    maze_rollouts(Registry(root), episodes=2, length=200)
    return root


@pytest.fixture()
def root(data_root, tmp_path):
    path = tmp_path / "registry"
    shutil.copytree(data_root, path)
    return path


# ------------------------------------------------------------------------------- SIGINT / SIGTERM during pretrain
def test_sigint_during_pretrain_checkpoints_the_step_reached_and_resume_continues_there(root):
    proc = _fbc("pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "100000", "--log-every", "20",
                "--save-every", "100000", "--device", "cpu", "--registry", str(root))
    reg = Registry(root)
    model = _wait_for(lambda: next(iter(reg.list("model")), None), what="the step-0 checkpoint")
    csv_path, _ = metrics_paths(reg, model.id)
    _wait_for(lambda: csv_path.is_file() and len(csv_path.read_text().splitlines()) > 1, what="a metrics row")
    same = tiny(steps=100000)  # the command's spec up to fields --resume may change
    assert unfinished_run(reg, "maze", same, model.inputs[0]) is None  # a live process's run is not taken over
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert unfinished_run(reg, "maze", same, model.inputs[0]).id == model.id
    assert err.strip().count("\n") == 0 and "Traceback" not in err
    entry = reg.resolve(model.id, "model")
    step = entry.meta["step"]
    assert step >= 20 and not entry.meta["finished"] and not is_finished(entry)
    assert f"interrupted by SIGINT at step {step} of 100000" in err
    assert f"resume with: fbc pretrain --resume {model.id}" in err
    assert reg.stale_temporaries() == []
    assert load_checkpoint(reg, model.id).metrics_rows[-1][0] <= step

    more = _cli(["pretrain", "--resume", model.id, "--steps", str(step + 5), "--json"], root)
    assert more.exit_code == 0, more.output
    out = json.loads(more.stdout)
    assert (out["id"], out["start_step"], out["steps"]) == (model.id, step, step + 5)


def test_a_signal_mid_interval_checkpoints_that_step_and_the_resumed_run_is_bit_for_bit(root, monkeypatch):
    reg = Registry(root)
    spec = tiny(steps=30, log_every=4, save_every=10, seed=3)
    full = pretrain(reg, "maze", spec)

    original, calls = FBAgent.step, []

    def step_then_sigterm(self, data):
        out = original(self, data)
        calls.append(1)
        if len(calls) == 11:  # a signal during update 11: between logged rows (8, 12) and checkpoints (10, 20)
            os.kill(os.getpid(), signal.SIGTERM)
        return out

    monkeypatch.setattr(FBAgent, "step", step_then_sigterm)
    with pytest.raises(Interrupted) as stop:
        pretrain(reg, "maze", spec, model_id="fb-maze-sigterm")
    monkeypatch.setattr(FBAgent, "step", original)
    assert (stop.value.step, stop.value.signum, stop.value.exit_code) == (11, signal.SIGTERM, 143)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # handlers restored
    ck = load_checkpoint(reg, "fb-maze-sigterm")
    assert ck.step == 11 and [r[0] for r in ck.metrics_rows] == [4, 8]
    assert ck.pending_metrics.shape[0] == 3  # steps 9-11, logged in row 12 by the resumed run

    resumed = resume(reg, "fb-maze-sigterm")
    assert (resumed.start_step, resumed.steps) == (11, 30)
    a, b = load_checkpoint(reg, full.id), load_checkpoint(reg, "fb-maze-sigterm")
    assert_same_training_state(a, b)
    timing = [a.metrics_columns.index(c) for c in ("seconds", "updates_per_s")]
    strip = lambda rows: [[v for i, v in enumerate(r) if i not in timing] for r in rows]  # noqa: E731
    assert strip(a.metrics_rows) == strip(b.metrics_rows)  # every logged value, row 12 included


# ------------------------------------------------------------------------------- re-running pretrain resumes
def test_rerunning_pretrain_continues_the_interrupted_run_of_the_same_spec(root):
    reg = Registry(root)
    args = ["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "40", "--log-every", "5",
            "--save-every", "10", "--seed", "4", "--device", "cpu", "--json"]

    def stop(done, total, info):
        if done >= 15:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pretrain(reg, "maze", tiny(steps=40, log_every=5, save_every=10, seed=4), progress=stop)
    (interrupted,) = reg.list("model")
    assert interrupted.meta["step"] == 10

    res = _cli(args, root)
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert (out["id"], out["start_step"], out["steps"]) == (interrupted.id, 10, 40)
    assert f"resuming unfinished model {interrupted.id} (step 10 of 40, same dataset and spec)" in res.stderr
    assert len(reg.list("model")) == 1

    again = json.loads(_cli(args, root).stdout)  # finished now: the same command trains a new model
    other = json.loads(_cli([*args[:-4], "5", *args[-3:]], root).stdout)  # another seed: a new model
    assert again["start_step"] == 0 and other["start_step"] == 0
    assert len({interrupted.id, again["id"], other["id"]}) == 3


# ------------------------------------------------------------------------------- kill -9 of a sweep driver
def _proc_table() -> dict[int, tuple[int, str]]:
    """pid → (parent pid, state) of every process, from /proc."""
    table = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        state, ppid = text[text.rindex(")") + 2:].split()[:2]
        table[int(stat.parent.name)] = (int(ppid), state)
    return table


def _descendants(pid: int) -> set[int]:
    table, found, frontier = _proc_table(), set(), {pid}
    while frontier:
        frontier = {p for p, (pp, _) in table.items() if pp in frontier} - found
        found |= frontier
    return found


def _alive(pids: set[int]) -> set[int]:
    table = _proc_table()
    return {p for p in pids if p in table and table[p][1] != "Z"}


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_a_sweep_driver_killed_with_sigkill_leaves_no_worker_and_a_rerun_skips_the_stored_cells(
        tiny_maze_registry, tmp_path):
    root = tmp_path / "registry"
    shutil.copytree(tiny_maze_registry, root)
    grid = ["sweep", "--tasks", TASK, "--methods", "fb", "--seeds", "0-11", "--workers", "2", "--episodes", "2",
            "--eval-episodes", "1", "--init-states", "16"]
    proc = _fbc(*grid, "--registry", str(root), output=subprocess.DEVNULL)  # workers would hold a pipe open
    results, workers = root / "results", set()
    try:
        _wait_for(lambda: results.is_dir() and any(not p.name.startswith(".") for p in results.glob("*.h5")),
                  timeout=120, what="a first stored cell")
        workers = _wait_for(lambda: _descendants(proc.pid), what="the pool's workers")
        proc.kill()
        proc.wait(timeout=30)
        _wait_for(lambda: not _alive(workers), timeout=10, what="the workers to die with their driver")
    finally:  # whatever failed, leave no process of this test behind
        proc.kill()
        for pid in _alive(workers):
            os.kill(pid, signal.SIGKILL)

    stored = Registry(root).list("result")  # whole results only (a killed writer's temporary file is not one)
    assert 1 <= len(stored) < 12
    res = _cli([*grid, "--dry-run", "--json"], root)
    assert res.exit_code == 0, res.output
    plan = json.loads(res.stdout)
    assert (plan["skipped"], plan["to_run"]) == (len(stored), 12 - len(stored))
    assert {p["existing"] for p in plan["plan"] if p["action"] == "skip"} == {e.id for e in stored}


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_ctrl_c_of_a_pretraining_sweep_checkpoints_its_job_at_the_step_reached_and_ends_every_worker(root):
    reg = Registry(root)
    grid = ["sweep", "--stage", "pretrain", "--domains", "maze", "--preset", "tiny", "--steps", "100000",
            "--seeds", "3", "--workers", "1"]
    proc = _fbc(*grid, "--registry", str(root), group=True)
    workers: set[int] = set()
    try:
        model = _wait_for(lambda: next(iter(reg.list("model")), None), timeout=120, what="the job's checkpoint")
        csv_path, _ = metrics_paths(reg, model.id)
        _wait_for(lambda: csv_path.is_file() and len(csv_path.read_text().splitlines()) > 1, what="a metrics row")
        workers = _descendants(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the whole foreground group
        _, err = proc.communicate(timeout=60)
        _wait_for(lambda: not _alive(workers), timeout=10, what="the workers to end")
    finally:
        proc.kill()
        for pid in _alive(workers):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().count("\n") == 0
    entry = reg.resolve(model.id, "model")
    assert entry.meta["step"] >= 50 and not entry.meta["finished"] and reg.stale_temporaries() == []
    assert load_checkpoint(reg, model.id).metrics_rows[-1][0] <= entry.meta["step"]
    res = _cli([*grid, "--dry-run", "--json"], root)
    assert [(p["action"], p["existing"]) for p in json.loads(res.stdout)["plan"]] == [("resume", model.id)]
