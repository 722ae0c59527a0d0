"""docs/cli.md is generated from the Typer app (scripts/gen_cli_docs.py): it cannot drift from `--help`."""

import os
import subprocess
import sys
from pathlib import Path

import typer.main

from fbconstrain.cli.app import app

ROOT = Path(__file__).resolve().parents[1]


def test_cli_reference_is_up_to_date():
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "gen_cli_docs.py"), "--check"], capture_output=True,
                         text=True, env=dict(os.environ, OMP_NUM_THREADS="1"), timeout=120)
    assert run.returncode == 0, f"{run.stderr.strip()} (exit {run.returncode})"
    assert run.stdout == ""  # --check writes nothing


def test_cli_reference_lists_every_command_and_option():
    text = (ROOT / "docs" / "cli.md").read_text()
    root = typer.main.get_command(app)

    def walk(cmd, path):
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                yield from walk(sub, path + [name])
        else:
            yield path, cmd

    sections = text.split("\n## `")
    for path, cmd in walk(root, ["fbc"]):
        (section,) = [s for s in sections if s.startswith(" ".join(path) + "`")]
        for p in cmd.params:
            if p.param_type_name == "option" and not p.hidden:
                assert f"| `{', '.join(p.opts)}` |" in section, (path, p.opts)
