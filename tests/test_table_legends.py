"""Every table a command prints carries a one-line legend of its symbols (issue 29), and the README's claims about
options and the shipped files are exact: run on the tiny maze model (a few episodes) and on the Typer app."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.cli.inference_opts import PHASES

ROOT = Path(__file__).resolve().parents[1]
TASK = "maze_reach_top_left"
FAST = ["--init-states", "16", "--samples", "1000"]


def _cli(args, root):
    return CliRunner().invoke(app, args + ["--registry", str(root)], env={"FBC_NO_PROGRESS": "1", "COLUMNS": "250"})


@pytest.fixture(scope="module")
def root(tiny_maze_registry, tmp_path_factory):
    path = tmp_path_factory.mktemp("legends") / "registry"
    shutil.copytree(tiny_maze_registry, path)
    return path


def test_calibrate_and_demo_tables_define_lambda_the_marker_phases_and_negative_values(root):
    args = ["calibrate", "--task", TASK, "--budget", "100", "--episodes", "3", "--eval-episodes", "1", "--compare",
            "--mix"] + FAST
    trace = json.loads(_cli(args + ["--json"], root).stdout)["trace"]
    res = _cli(args, root)  # the same seed: the same trace
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    for legend in ("◀ = the selected iteration", "λ = cost weight of z_λ = z_r − λ·z_c",
                   "negative values are normal", "mean ± std over the fresh episodes", "cost/η = budget use"):
        assert legend in text, legend
    phases = {p for s in trace for p in (s["phase"].removesuffix("-fallback"),)}
    for phase in phases:
        assert f"{phase}: {PHASES[phase]}" in text, phase
    demo = _cli(["demo", "--task", TASK, "--points", "3", "--refine", "0", "--episodes", "1", "--eval-episodes", "1",
                 "--out", str(root / "demo.png")], root)
    assert demo.exit_code == 0, demo.output
    demo_text = " ".join(demo.output.split())
    assert "✗ = over the budget η" in demo_text and "no calibration episode" in demo_text
    assert "FB and FB(z_r − z_c) ignore the budget" in demo_text


def test_hoeffding_and_bisect_tables_explain_their_columns(root):
    res = _cli(["hoeffding", "--task", TASK, "--budget", "100", "--max-episodes", "2", "--episodes-init", "1",
                "--eval-episodes", "1"] + FAST, root)
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "decision — certified: C̄ ≤ η − ε" in text and "ε = C_max·sqrt(log(2/δ)/(2n))" in text
    res = _cli(["bisect", "--task", TASK, "--threshold", "0"] + FAST, root)
    assert res.exit_code == 0 and "λ = cost weight" in " ".join(res.output.split()), res.output


def _commands():
    def walk(cmd, path):
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                yield from walk(sub, [*path, name])
        else:
            yield " ".join(path), {o for p in cmd.params for o in p.opts}
    return dict(walk(typer.main.get_command(app), []))


def _listed(readme: str, flag: str) -> set[str]:
    """The commands a README sentence names for ``flag``: "take `FLAG` (`a`, `b`, …)"."""
    m = re.search(rf"take `{re.escape(flag)}[^`]*` \(([^)]*)\)", readme)
    assert m, flag
    return set(re.findall(r"`([a-z-]+)`", m.group(1).split(";")[0]))


def test_readme_says_exactly_which_commands_take_seed_registry_and_device():
    readme = " ".join((ROOT / "README.md").read_text().split())
    commands = _commands()
    assert {c for c, o in commands.items() if "--registry" not in o} == {"tasks"}
    assert "Every command but `fbc tasks` (which reads no registry) takes `--registry`" in readme
    assert all("--json" in o for o in commands.values())
    for flag in ("--seed", "--device"):
        assert _listed(readme, flag) == {c for c, o in commands.items() if flag in o}, flag


def test_gitignore_keeps_every_shipped_model_tracked():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    shipped = subprocess.run(["git", "ls-files", "checkpoints/models"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    assert shipped
    for path in shipped:  # a whitelisted path is not ignored even if it were untracked
        ignored = subprocess.run(["git", "check-ignore", "--no-index", "-q", path], cwd=ROOT)
        assert ignored.returncode == 1, f"{path} is ignored by .gitignore"


def test_help_summaries_are_not_cut_inside_a_parenthesis():
    """click ends a summary at its first sentence: "(eq. 6)" cut embed's at "(eq."; a cut for width ends "..."."""
    res = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "120"})
    listing = res.output.split("Commands:")[1]
    for line in listing.splitlines():
        summary = line.strip().partition(" ")[2].strip()
        if summary and not summary.endswith("..."):
            assert summary.count("(") == summary.count(")"), line
