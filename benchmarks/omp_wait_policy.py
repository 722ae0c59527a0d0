"""FB pretraining updates/s under OpenMP's default (spinning) wait policy and ``OMP_WAIT_POLICY=PASSIVE``, alone
and beside one busy process — why ``fbc`` sets PASSIVE unless you set the variable yourself (docs/pretraining.md).

    python benchmarks/omp_wait_policy.py [--domain walker] [--threads 2] [--seconds 4] [--rounds 2]

Each cell runs ``benchmarks/pretrain_throughput.py --presets cpu`` (FBAgent only) in a fresh process, because
the wait policy is read once, when torch loads its OpenMP runtime. The four cells are interleaved per round;
the busy process is a pure-Python loop holding one core, as a collection worker or a second run would. Prints
each cell's median and the ratios PASSIVE / default measured side by side.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _busy() -> None:  # pragma: no cover - runs in a child process until terminated
    x = 0
    while True:
        x = (x + 1) % 1_000_003


def _ups(policy: str | None, args: argparse.Namespace) -> float:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if policy is not None:
        env["OMP_WAIT_POLICY"] = policy
    cmd = [sys.executable, str(HERE / "pretrain_throughput.py"), "--presets", "cpu", "--domain", args.domain,
           "--threads", str(args.threads), "--seconds", str(args.seconds), "--rounds", "1", "--no-baseline",
           "--no-flops", "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True).stdout.strip().splitlines()[-1]
    rows = json.loads(out)["results"]
    return float(next(r["updates_per_s"] for r in rows if r["impl"] == "fbc fp32"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--domain", default="walker")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    cells: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.rounds):
        for load in ("alone", "beside a busy process"):
            busy = mp.Process(target=_busy, daemon=True) if load != "alone" else None
            if busy is not None:
                busy.start()
            try:
                for policy in (None, "PASSIVE"):
                    cells.setdefault((load, policy or "default"), []).append(_ups(policy, args))
            finally:
                if busy is not None:
                    busy.terminate()
                    busy.join()
    for (load, policy), v in cells.items():
        print(f"{load:22s} {policy:8s} {statistics.median(v):8.2f} updates/s (rounds: {', '.join(f'{x:.2f}' for x in v)})")
    for load in ("alone", "beside a busy process"):
        ratio = statistics.median(cells[(load, "PASSIVE")]) / statistics.median(cells[(load, "default")])
        print(f"{load:22s} PASSIVE / default = {ratio:.2f}x")


if __name__ == "__main__":
    main()
