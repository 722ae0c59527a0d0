"""The throughput benchmark runs on the tiny preset and its FLOP count backs the docs' claim (fewer FLOPs than the baseline)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_pretrain_throughput_counts_fewer_flops_than_the_plain_baseline():
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "pretrain_throughput.py"), "--presets", "tiny", "--threads", "1",
         "--seconds", "0.3", "--rounds", "1", "--warmup", "1", "--profile", "--json"],
        capture_output=True, text=True, timeout=300, check=True,
    ).stdout
    results = json.loads(out.strip().splitlines()[-1])["results"]
    rows = {r["impl"]: r for r in results if "updates_per_s" in r}
    bound = next(r for r in results if "ratio_bound" in r)
    ours, base = rows["fbc fp32"], rows["baseline"]
    assert ours["updates_per_s"] > 0 and base["updates_per_s"] > 0
    # Same architecture and batch: the baseline's second actor pass and F weight gradients cost extra FLOPs.
    assert 0 < ours["gflop_per_update"] < base["gflop_per_update"]
    assert 0 < bound["matmul_share"] <= 1 and 0 < bound["baseline_matmul_share"] <= 1
    assert bound["ratio_bound"] > 1  # fewer FLOPs: some headroom exists, however small
