"""Issue 29, "full disk, read-only registry, unwritable outputs": what can be checked is checked before the work
starts (registry writable, output path writable, seed in range); a write that fails anyway (a full disk, here
``ulimit -f`` in a subprocess, as the issue ran it) ends the command with one line naming the path and the cause,
exit 2, no traceback, no crash and no temporary file left behind."""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.data.collect import CollectSpec
from fbconstrain.errors import SpecError
from fbconstrain.registry import TMP_PREFIX, Registry

TASK = "maze_reach_top_left"


def _fbc(args: list[str], fsize: int | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m fbconstrain ARGS`` (what ``fbc`` runs), with the file-size limit of ``ulimit -f`` if given."""

    def limit() -> None:
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    env = dict(os.environ, FBC_NO_PROGRESS="1", PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run([sys.executable, "-m", "fbconstrain", *args], capture_output=True, text=True, env=env,
                          preexec_fn=limit, timeout=timeout)


def _one_clean_line(run: subprocess.CompletedProcess, *words: str) -> str:
    lines = [ln for ln in run.stderr.strip().splitlines() if ln.strip()]
    assert run.returncode == 2, (run.returncode, run.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), run.stderr[-2000:]
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _leftovers(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.startswith((TMP_PREFIX, ".fbc-probe-"))]


@pytest.fixture()
def reg(tiny_maze_registry, tmp_path) -> Path:
    root = tmp_path / "reg"
    shutil.copytree(tiny_maze_registry, root)
    return root


def test_collect_on_a_full_disk(tmp_path):
    """``ulimit -f 40; fbc collect --episodes 3``: tracebacks, a segfault and a temporary file before."""
    root = tmp_path / "reg"
    run = _fbc(["collect", "--domain", "maze", "--episodes", "3", "--workers", "1", "--registry", str(root)],
               fsize=40 * 1024)
    line = _one_clean_line(run, "cannot write", str(root / "datasets"), "File too large")
    assert "nothing was stored" in line
    assert _leftovers(root) == [] and Registry(root).list("dataset") == []


def test_embed_on_a_full_disk(reg):
    """``ulimit -f 20; fbc embed …``: a traceback and a segfault before."""
    before = len(Registry(reg).list("embedding"))
    run = _fbc(["embed", "--task", TASK, "--samples", "200", "--init-states", "8", "--registry",
                str(reg)], fsize=2 * 1024)
    _one_clean_line(run, "cannot write", str(reg / "embeddings"), "File too large")
    assert _leftovers(reg) == [] and len(Registry(reg).list("embedding")) == before


def test_calibrate_on_a_full_disk(reg):
    """``ulimit -f 4; fbc calibrate …``: "unexpected RuntimeError", exit 1 before. The embedding is stored first
    (no limit), so the write that fails is the result's."""
    common = ["--task", TASK, "--samples", "200", "--init-states", "8", "--registry", str(reg)]
    assert CliRunner().invoke(app, ["embed", *common]).exit_code == 0
    run = _fbc(["calibrate", *common, "--budget", "100", "--episodes", "1", "--eval-episodes", "1"], fsize=2 * 1024)
    _one_clean_line(run, "cannot write", str(reg / "results"), "File too large")
    assert _leftovers(reg) == [] and Registry(reg).list("result") == []


def _read_only_runner() -> list[str] | None:
    """A command prefix that runs a command with ``{root}`` read-only: a read-only bind mount in a private
    user+mount namespace (works as root, where chmod does not stop writes), else None."""
    import tempfile

    if shutil.which("unshare") is None:
        return None
    with tempfile.TemporaryDirectory() as d:
        probe = subprocess.run(["unshare", "-rm", "sh", "-c", f"mount --bind -o ro {d} {d} && ! touch {d}/x"],
                               capture_output=True)
    return None if probe.returncode else ["unshare", "-rm", "sh", "-c"]


def test_read_only_registry_is_refused_before_the_work(reg, tmp_path):
    """``chattr +i`` registry: calibrate ran the whole calibration, then "unexpected PermissionError", exit 1."""
    prefix = _read_only_runner()
    args = ["calibrate", "--task", TASK, "--budget", "100", "--registry", str(reg)]
    if prefix is not None:
        inner = f"mount --bind -o ro {reg} {reg} && exec {sys.executable} -m fbconstrain " + " ".join(args)
        run = subprocess.run([*prefix, inner], capture_output=True, text=True, timeout=120,
                             env=dict(os.environ, FBC_NO_PROGRESS="1", PYTHONDONTWRITEBYTECODE="1"))
    elif os.geteuid() != 0:
        for p in [reg, *reg.rglob("*")]:
            p.chmod(p.stat().st_mode & ~0o222)
        try:
            run = _fbc(args)
        finally:
            for p in [reg, *reg.rglob("*")]:
                p.chmod(p.stat().st_mode | 0o200)
    else:
        pytest.skip("root without user namespaces: no way here to make a folder read-only")
    line = _one_clean_line(run, "registry folder", str(reg))
    assert "Read-only file system" in line or "Permission denied" in line, line


@pytest.mark.parametrize("command", [
    ["calibrate", "--task", TASK, "--budget", "100"],
    ["sweep", "--tasks", TASK, "--methods", "ours", "--episodes", "1"],
    ["pretrain", "--domain", "maze", "--preset", "tiny"],
])
def test_registry_that_cannot_store_is_refused_before_the_work(reg, command):
    """The same rule where ``results`` (or ``models``) is a file: any registry the command cannot write into."""
    for kind in ("results", "models"):
        if kind == "models" and command[0] != "pretrain":
            continue
        target = reg / kind
        shutil.rmtree(target, ignore_errors=True)
        target.write_text("not a folder")
    result = CliRunner().invoke(app, [*command, "--registry", str(reg)])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "is a file, not a folder" in lines[0], result.output
    assert Registry(reg).stale_temporaries() == []


def test_seed_beyond_what_is_stored_is_refused_up_front(reg):
    """``--seed 2**70`` ran, then "unexpected TypeError … dtype('O')", exit 1."""
    big = str(2**70)
    for args in (["calibrate", "--task", TASK, "--budget", "100", "--seed", big],
                 ["collect", "--episodes", "1", "--seed", big],
                 ["sweep", "--tasks", TASK, "--methods", "ours", "--seeds", f"0,{big}", "--dry-run"]):
        result = CliRunner().invoke(app, [*args, "--registry", str(reg)])
        lines = result.output.strip().splitlines()
        assert result.exit_code == 2 and len(lines) == 1 and "--seed" in lines[0], (args, result.output)
        assert "4294967295" in lines[0]
    with pytest.raises(ValueError):
        CollectSpec(domain="maze", episodes=1, seed=2**32)
    with pytest.raises(SpecError, match="seed"):
        with Registry(reg).create("result", domain="point_mass_maze", seed=2**70):
            pass
    assert Registry(reg).stale_temporaries() == []


def test_report_out_paths(reg, tmp_path):
    """``--out /proc/1/x.png``: "unexpected FileNotFoundError"; ``--out DIR`` wrote ``DIR.png`` and said ``DIR``."""
    pytest.importorskip("matplotlib")
    model = Registry(reg).list("model")[0].id
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for bad in ([Path("/proc/1/x.png")] if Path("/proc/1").is_dir() else []) + [blocker / "x.png"]:
        result = CliRunner().invoke(app, ["report", "--plot", model, "--out", str(bad), "--registry", str(reg)])
        assert result.exit_code == 2, result.output
        assert result.output.strip().splitlines() == [result.output.strip()]
        assert f"cannot write {bad}" in result.output and "unexpected" not in result.output
    folder = tmp_path / "figs"
    folder.mkdir()
    result = CliRunner().invoke(app, ["report", "--plot", model, "--out", str(folder), "--registry", str(reg)])
    assert result.exit_code == 0, result.output
    written = folder / "calibration.png"
    assert written.is_file() and not Path(f"{folder}.png").exists()
    assert f"wrote {written}" in result.output
    assert [p.name for p in folder.iterdir()] == ["calibration.png"]  # no temporary file left
    result = CliRunner().invoke(app, ["report", "--plot", model, "--out", str(tmp_path / "curves"), "--registry",
                                      str(reg)])
    assert result.exit_code == 0 and f"wrote {tmp_path / 'curves.png'}" in result.output
