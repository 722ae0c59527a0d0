"""``--precision auto``: bf16 where bf16 matmuls run fast (AMX tiles on a CPU, bf16 on a CUDA GPU), else fp32;
the checkpoint stores the resolved precision."""

from __future__ import annotations

import torch

from fbconstrain.device import fast_bf16, resolve_precision


def test_auto_follows_the_amx_probe(monkeypatch):
    cpu = torch.device("cpu")
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True, raising=False)
    assert fast_bf16(cpu) and resolve_precision("auto", cpu) == "bf16"
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    assert not fast_bf16(cpu) and resolve_precision("auto", cpu) == "fp32"
    monkeypatch.delattr(torch.cpu, "_is_amx_tile_supported", raising=False)  # an older torch: no probe, fp32
    assert resolve_precision("auto", cpu) == "fp32"
    for name in ("fp32", "tf32", "bf16"):
        assert resolve_precision(name, cpu) == name


def test_a_run_stores_the_resolved_precision(tiny_maze_registry, tmp_path, monkeypatch):
    import shutil

    from fbconstrain.fb.spec import resolve_spec
    from fbconstrain.fb.train import pretrain
    from fbconstrain.registry import Registry

    root = tmp_path / "reg"
    shutil.copytree(tiny_maze_registry, root)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    spec = resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", "steps": 2, "precision": "auto"})
    result = pretrain(Registry(root), "maze", spec)
    entry = Registry(root).resolve(result.id, "model")
    assert result.spec.precision == "fp32" and entry.spec["precision"] == "fp32"


def test_a_sweep_plans_cpu_preset_runs_with_the_resolved_precision(monkeypatch):
    """The `cpu` preset asks for ``auto``; the sweep compares stored runs against the resolved value (which is
    what a run stores), so a finished run is recognised and skipped."""
    from fbconstrain.sweep.grid import Cell, SweepSpec
    from fbconstrain.sweep.plan import pretrain_spec

    spec = SweepSpec(stage="pretrain", domains=["maze"], seeds=[0], preset="cpu")
    cell = Cell(stage="pretrain", method="fb", seed=0, domain="point_mass_maze")
    for amx, expected in ((True, "bf16"), (False, "fp32")):
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda amx=amx: amx, raising=False)
        monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
        assert pretrain_spec(spec, cell).precision == expected
