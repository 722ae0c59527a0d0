"""Shared test helpers for commands run through the CLI in-process (Typer's runner) on a test registry."""

import json
import shutil
from pathlib import Path

from typer.testing import CliRunner

from fbconstrain.cli.app import app


def cli(args: list[str], root: Path):
    """``fbc ARGS --registry ROOT`` in-process, progress off."""
    return CliRunner().invoke(app, args + ["--registry", str(root)], env={"FBC_NO_PROGRESS": "1"})


def ok_json(result) -> dict:
    """The one JSON object of a command that must have succeeded."""
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def registry_copy(tiny: Path, tmp_path_factory, name: str) -> Path:
    """A writable copy of the session's read-only tiny maze registry."""
    path = tmp_path_factory.mktemp(name) / "registry"
    shutil.copytree(tiny, path)
    return path
