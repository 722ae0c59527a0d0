"""Imports point down the layers of docs/design.md A: cli → inference → evaluation → fb → data → envs → base.

An AST walk over every module of ``src/fbconstrain`` (lazy imports inside functions included): a module may
import its own layer or any layer below it, never one above.
"""

from __future__ import annotations

import ast
from pathlib import Path

import fbconstrain

SRC = Path(fbconstrain.__file__).parent

#: Layer of each top-level module or package, highest first (the index is the rank).
LAYERS: list[set[str]] = [
    {"__main__", "cli"},
    {"sweep"},
    {"inference"},
    {"evaluate", "results", "report", "plots", "speed_limits"},
    {"fb"},
    {"data"},
    {"envs"},
    {"__init__", "registry", "errors", "options", "device", "progress", "seeds", "oracle", "records"},  # __init__: version, MUJOCO_GL
]


def rank(top: str) -> int:
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"module {top!r} is in no layer: add it to LAYERS and to docs/design.md A")


def imported_modules(path: Path) -> set[str]:
    """Top-level fbconstrain modules a file imports (``from fbconstrain.fb.x import y`` → ``fb``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
            if node.module == "fbconstrain":  # ``from fbconstrain import x``: x is a module, or a name of __init__
                names = [f"fbconstrain.{a.name}" if (SRC / a.name).is_dir() or (SRC / f"{a.name}.py").is_file()
                         else "fbconstrain.__init__" for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "fbconstrain" and len(parts) > 1:
                found.add(parts[1])
    return found


def test_every_import_points_down() -> None:
    upward = []
    files = sorted(SRC.rglob("*.py"))
    assert len(files) > 30
    for path in files:
        rel = path.relative_to(SRC)
        top = rel.parts[0].removesuffix(".py")
        for target in imported_modules(path):
            if rank(target) < rank(top):
                upward.append(f"{rel} imports fbconstrain.{target}")
    assert not upward, "imports that point up a layer:\n" + "\n".join(upward)


def test_the_walk_sees_lazy_imports(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("def g():\n    from fbconstrain.inference.session import Session\n    import fbconstrain.cli.app\n")
    assert imported_modules(f) == {"inference", "cli"}


#: The two wings of ``inference/`` and the core modules below them (docs/design.md, Packages and modules).
WINGS = ("search", "calibration")
CORE_BELOW_WINGS = ("spec", "model", "embed", "samples")


def inference_imports(path: Path) -> set[str]:
    """``inference`` submodules or subpackages a file imports (``fbconstrain.inference.search.bisect`` → search)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
            [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else [])
        for name in names:
            parts = name.split(".")
            if parts[:2] == ["fbconstrain", "inference"] and len(parts) > 2:
                found.add(parts[2])
    return found


def test_the_two_inference_wings_never_import_each_other_and_the_core_imports_neither() -> None:
    inference = SRC / "inference"
    assert all((inference / w / "__init__.py").is_file() for w in WINGS)
    crossing = []
    for wing in WINGS:
        other = next(w for w in WINGS if w != wing)
        for path in sorted((inference / wing).rglob("*.py")):
            if other in inference_imports(path):
                crossing.append(f"{path.relative_to(SRC)} imports the {other} wing")
    for name in CORE_BELOW_WINGS:
        wings = inference_imports(inference / f"{name}.py") & set(WINGS)
        if wings:
            crossing.append(f"inference/{name}.py imports {sorted(wings)}")
    assert not crossing, "\n".join(crossing)
    assert len(list((inference / "search").glob("*.py"))) >= 5 and len(list((inference / "calibration").glob("*.py"))) >= 6
