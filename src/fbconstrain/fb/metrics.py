"""A training run's metric rows: their columns and the CSV/JSONL files written next to its checkpoint."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

from fbconstrain.fb.agent import METRIC_NAMES
from fbconstrain.registry import Registry


def metric_columns(metric_names: tuple[str, ...]) -> list[str]:
    """The CSV/JSONL/checkpoint metric columns of a run whose agent logs ``metric_names``."""
    return ["step", *metric_names, "seconds", "updates_per_s"]


#: Metric columns of an FB run (a CRL_FB run appends its own metrics: ``metric_columns(agent.metric_names)``).
COLUMNS = metric_columns(METRIC_NAMES)


def metrics_paths(registry: Registry, model_id: str) -> tuple[Path, Path]:
    """The CSV and JSONL metric files written next to checkpoint ``model_id``."""
    folder = registry.folder("model")
    return folder / f"{model_id}.metrics.csv", folder / f"{model_id}.metrics.jsonl"


def write_side_files(registry: Registry, model_id: str, rows: list[list[float]], columns: list[str]) -> None:
    """Rewrite the CSV/JSONL metric files atomically (temporary file + rename)."""
    csv_path, jsonl_path = metrics_paths(registry, model_id)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = csv_path.with_name(f".{csv_path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([int(r[0]), *(f"{v:.7g}" for v in r[1:])])
    os.replace(tmp, csv_path)
    tmp = jsonl_path.with_name(f".{jsonl_path.name}.tmp")
    with open(tmp, "w") as fh:
        for r in rows:
            rec = {c: (int(v) if c == "step" else (v if math.isfinite(v) else None)) for c, v in zip(columns, r)}
            fh.write(json.dumps(rec) + "\n")
    os.replace(tmp, jsonl_path)


def row_dict(row: list[float], columns: list[str]) -> dict[str, float]:
    """One metric row by column name, the step as an int."""
    return {c: (int(v) if c == "step" else float(v)) for c, v in zip(columns, row)}
