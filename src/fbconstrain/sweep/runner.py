"""``fbc sweep``'s engine: plan the grid, refuse what cannot run before anything is written, embed once per
(task, model) in the driver, then run the remaining cells on the chosen backend and collect their outcomes."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Optional

from fbconstrain.data.collect import available_cores
from fbconstrain.progress import ProgressFn
from fbconstrain.registry import Registry
from fbconstrain.sweep.backends import check_address, require_ray, run_local, run_ray
from fbconstrain.sweep.cells import CellFn, error_line, run_cell
from fbconstrain.results import pretraining_method
from fbconstrain.sweep.grid import Cell, SweepSpec
from fbconstrain.sweep.plan import SKIP, PlannedCell, plan


@dataclass
class SweepReport:
    """The planned grid and, unless it was a dry run, each run cell's outcome (in completion order)."""

    spec: SweepSpec
    planned: list[PlannedCell]
    outcomes: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    dry_run: bool = False

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [o for o in self.outcomes if not o.get("ok")]

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.spec.stage, "backend": self.spec.backend, "dry_run": self.dry_run,
                "cells": len(self.planned), "skipped": sum(p.action == SKIP for p in self.planned),
                "to_run": sum(p.action != SKIP for p in self.planned), "ran": len(self.outcomes),
                "failed": len(self.failed), "wall_s": round(self.wall_s, 3),
                "plan": [{"cell": p.cell.label, "action": p.action, "existing": p.existing, "model": p.cell.model}
                         for p in self.planned],
                "outcomes": self.outcomes}


def _embed_once(registry: Registry, cells: list[Cell], spec: SweepSpec) -> dict[Cell, str]:
    """Open each (task, model) session in the driver, so a missing embedding is computed and stored once rather
    than by racing workers; a cell whose session cannot open fails with that line (the others go on)."""
    from fbconstrain.inference.session import Session
    from fbconstrain.inference.spec import SessionSpec

    failures: dict[Cell, str] = {}
    opened: dict[tuple, Optional[str]] = {}
    for cell in cells:
        key = (cell.task, cell.model, pretraining_method(cell.method))
        if key not in opened:
            try:
                Session(registry, str(cell.task), SessionSpec(model=cell.model, cost=spec.cost),
                        init_states=spec.init_states, pretraining=key[2])
                opened[key] = None
            except Exception as exc:  # noqa: BLE001 - reported per cell, like a worker's failure
                opened[key] = error_line(exc)
        if opened[key] is not None:
            failures[cell] = str(opened[key])
    return failures


def run_sweep(registry: Registry, spec: SweepSpec, *, dry_run: bool = False, progress: Optional[ProgressFn] = None,
              fn: CellFn = run_cell) -> SweepReport:
    """Plan (raises on a grid that cannot run: unknown task, missing model or dataset, unreachable Ray), then run
    every cell not yet stored; failures are collected, never raised."""
    planned = plan(registry, spec)
    if spec.backend == "ray":
        require_ray()  # refused before anything is written
        if spec.address is not None:
            check_address(spec.address)
    report = SweepReport(spec, planned, dry_run=dry_run)
    if dry_run:
        return report
    t0 = time.perf_counter()
    cells = [p.cell for p in planned if p.action != SKIP]
    total = len(cells)

    def done(cell: Cell, out: dict[str, Any]) -> None:
        report.outcomes.append(out)
        if progress:
            progress(len(report.outcomes), total, {"failed": len(report.failed), "last": out["label"]})

    if progress:
        progress(0, total, {"failed": 0})
    failures = _embed_once(registry, cells, spec) if spec.stage == "evaluate" else {}
    for cell, line in failures.items():
        done(cell, {"label": cell.label, "ok": False, "seconds": 0.0, "error": line})
    runnable = [c for c in cells if c not in failures]
    root = str(registry.root)
    if runnable and spec.backend == "ray":
        run_ray(root, runnable, spec, done, fn)
    elif runnable:
        run_local(root, runnable, spec, spec.workers or available_cores(), done, fn)
    report.wall_s = time.perf_counter() - t0
    return report
