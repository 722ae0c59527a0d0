"""Updates/s of FB pretraining: ``FBAgent`` vs the plain eager baseline, same architecture and batch.

    python benchmarks/pretrain_throughput.py                      # paper + cpu presets, maze dims, 2 threads
    python benchmarks/pretrain_throughput.py --presets paper --seconds 5 --device cuda --bf16 --tf32
    python benchmarks/pretrain_throughput.py --bf16 --compile     # also time bf16 autocast / torch.compile
    python benchmarks/pretrain_throughput.py --crl --no-baseline  # CRL_FB's update beside FB's (paper: 40 h vs 18 h)
    python benchmarks/pretrain_throughput.py --conservative --no-baseline  # VC-FB's and MC-FB's beside FB's

Each configuration runs a short warm-up, then as many updates as fit in ``--seconds`` (at least 3), on
random transitions of the domain's dimensions already on the device. Prints one row per run and the
ratio ours / baseline per preset. Keep runs short: the machines are shared.

It also counts the floating-point operations of one update of each implementation (PyTorch's
``FlopCounterMode``: every matmul, forward and backward), prints the GFLOP/s each one sustains and the
GFLOP/s of a plain ``batch × width × width`` fp32 matmul (width: the F heads' first layer, 1024 at
paper size) timed in every round right after the updates, and the fp32 update's share of it round by round
(flagged below 70 %): the ratio an
implementation can reach is bounded by (baseline FLOPs / its FLOPs) × (matmul peak / baseline GFLOP/s).
``--profile`` adds the share of each update's time spent in matmul kernels (``torch.profiler``): with the
same kernels at the same speed, no implementation of the same FLOPs can beat the baseline by more than
(baseline FLOPs / its FLOPs) / (baseline's matmul share) — that is, even with every other op free. Both
shares are ratios within one process, so this bound is steadier on a shared machine than the timings.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parent))

from baseline_fb import BaselineFB  # noqa: E402

from fbconstrain.fb.agent import DeviceData, FBAgent  # noqa: E402
from fbconstrain.fb.model import FBModel  # noqa: E402
from fbconstrain.fb.spec import resolve_spec  # noqa: E402

DIMS = {"point_mass_maze": (4, 2), "walker": (24, 6), "quadruped": (78, 12)}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _time(step, device: torch.device, seconds: float) -> tuple[float, float]:
    """(updates per wall second, updates per CPU second of this process ÷ threads) over ≈ ``seconds``.

    The second figure is what the run would get on otherwise idle cores: it does not count time the
    process waited for a core that another user of the machine held.
    """
    _sync(device)
    n, t0, c0 = 0, time.perf_counter(), time.process_time()
    while True:
        step()
        n += 1
        if n >= 3:
            _sync(device)
            if time.perf_counter() - t0 >= seconds:
                break
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return n / wall, n / max(cpu / torch.get_num_threads(), 1e-9)


def _flops(step) -> int:
    """Floating-point operations of one call of ``step`` (all matmuls, forward and backward; elementwise work not counted)."""
    with FlopCounterMode(display=False) as counter:
        step()
    return int(counter.get_total_flops())


SUSTAINED_FLOOR = 0.70  # the fp32 update's share of a plain matmul that must not fall (issue 20, target 5)


def _matmul_gflops(rows: int, width: int, device: torch.device, seconds: float = 1.0) -> float:
    """GFLOP/s of a ``rows × width × width`` fp32 matmul: the ceiling for updates made of such layers."""
    a = torch.randn(rows, width, device=device)
    b = torch.randn(width, width, device=device)
    for _ in range(3):
        a @ b
    ups, _ = _time(lambda: a @ b, device, seconds)
    return ups * 2 * rows * width * width / 1e9


MATMUL_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")


def _matmul_share(step, updates: int = 3) -> float:
    """Fraction of the self CPU time of ``updates`` calls of ``step`` spent in matmul kernels."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    return sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS) / max(total, 1e-9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", default="paper,cpu", help="comma-separated presets (default paper,cpu)")
    ap.add_argument("--domain", default="point_mass_maze", choices=sorted(DIMS))
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    ap.add_argument("--seconds", type=float, default=6.0, help="timed seconds per implementation (default 6)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds (default 3)")
    ap.add_argument("--warmup", type=int, default=2, help="untimed updates per implementation (default 2)")
    ap.add_argument("--bf16", action="store_true", help="also time FBAgent with bf16 autocast")
    ap.add_argument("--tf32", action="store_true", help="also time FBAgent with TF32 matmuls (GPUs with tensor cores)")
    ap.add_argument("--compile", action="store_true", help="also time FBAgent with torch.compile")
    ap.add_argument("--crl", action="store_true", help="also time CRL_FB's update (--method crl-fb) beside FB's")
    ap.add_argument("--conservative", action="store_true",
                    help="also time conservative FB's updates (--conservative vc and mc) beside FB's")
    ap.add_argument("--no-baseline", action="store_true", help="skip the plain baseline")
    ap.add_argument("--no-flops", action="store_true", help="skip the FLOP count and the matmul peak")
    ap.add_argument("--profile", action="store_true", help="also measure the matmul share of the fp32 update")
    ap.add_argument("--json", action="store_true", help="print one JSON object at the end")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    obs_dim, act_dim = DIMS[args.domain]
    rows = 20_000
    g = torch.Generator().manual_seed(0)
    data = DeviceData(
        torch.randn(rows, obs_dim, generator=g), torch.rand(rows, act_dim, generator=g) * 2 - 1,
        torch.randn(rows, obs_dim, generator=g), torch.ones(rows), device,
    )
    results = []
    print(f"device {device} threads {args.threads} domain {args.domain} (obs {obs_dim}, act {act_dim})", flush=True)
    for preset in [p.strip() for p in args.presets.split(",") if p.strip()]:
        spec = resolve_spec(args.domain, preset=preset, overrides={"device": args.device})
        arch = spec.arch(obs_dim, act_dim)
        variants = [("fbc fp32", {"precision": "fp32"})]  # explicit: the cpu preset asks for ``auto``
        if args.bf16:
            variants.append(("fbc bf16", {"precision": "bf16"}))
        if args.tf32:
            variants.append(("fbc tf32", {"precision": "tf32"}))
        if args.compile:
            variants.append(("fbc compile", {"compile": True}))
        if args.crl:
            variants.append(("crl-fb fp32", {"method": "crl-fb"}))
        if args.conservative:
            variants += [("vc-fb fp32", {"conservative": "vc"}), ("mc-fb fp32", {"conservative": "mc"})]
        steps = {}
        for name, change in variants:
            s = spec.model_copy(update=change)
            torch.manual_seed(0)
            agent = FBAgent(FBModel.from_arch(s.arch(obs_dim, act_dim)), s, device)
            steps[name] = (lambda a: (lambda: a.step(data)))(agent)
        if not args.no_baseline:
            torch.manual_seed(0)
            base = BaselineFB(**arch, lr=spec.lr, gamma=spec.gamma, tau=spec.tau, device=args.device)

            def base_step(base=base, spec=spec) -> None:
                idx = torch.randint(0, rows, (spec.batch_size,), device=device)
                b = data.batch(idx)
                base.update(b.obs, b.action, b.next_obs, b.discount)

            steps["baseline"] = base_step
        flops = {} if args.no_flops else {name: _flops(fn) for name, fn in steps.items()}
        # Warm up every implementation, then interleave short timed rounds so that load from other
        # users of the machine hits all of them alike; report the median round.
        for fn in steps.values():
            for _ in range(args.warmup + (3 if args.compile else 0)):
                fn()
        rounds: dict[str, list[float]] = {name: [] for name in steps}
        cpu_rounds: dict[str, list[float]] = {name: [] for name in steps}
        width = int(arch["forward_hidden"][0])
        peaks: list[float] = []
        for _ in range(args.rounds):
            for name, fn in steps.items():
                wall, cpu = _time(fn, device, args.seconds / args.rounds)
                rounds[name].append(wall)
                cpu_rounds[name].append(cpu)
            if not args.no_flops:  # the plain matmul timed in every round, beside the updates
                peaks.append(_matmul_gflops(spec.batch_size, width, device, seconds=0.5))
        per = {name: statistics.median(v) for name, v in rounds.items()}
        peak = statistics.median(peaks) if peaks else None
        for name, ups in per.items():
            spread = ", ".join(f"{v:.2f}" for v in rounds[name])
            cpu_ups = statistics.median(cpu_rounds[name])
            extra = f", {cpu_ups:.2f} per CPU-s/thread" if device.type == "cpu" else ""
            print(f"{preset:6s} {name:12s} {ups:9.2f} updates/s median (rounds: {spread}{extra}; batch "
                  f"{spec.batch_size})", flush=True)
            row = {"preset": preset, "impl": name, "updates_per_s": ups, "rounds": rounds[name],
                   "updates_per_cpu_s": cpu_ups, "batch": spec.batch_size}
            if name in flops:
                row["gflop_per_update"] = flops[name] / 1e9
                row["gflops"] = ups * flops[name] / 1e9
                share = f", {row['gflops'] / peak:.0%} of the fp32 matmul peak" if peak else ""
                print(f"{preset:6s} {name:12s} {row['gflop_per_update']:9.2f} GFLOP/update, "
                      f"{row['gflops']:.0f} GFLOP/s{share}", flush=True)
            results.append(row)
        if "crl-fb fp32" in per:
            ratios = [a / b for a, b in zip(rounds["fbc fp32"], rounds["crl-fb fp32"])]
            print(f"{preset:6s} time per update crl-fb / fb = {per['fbc fp32'] / per['crl-fb fp32']:.2f}x "
                  f"(per round: {', '.join(f'{r:.2f}' for r in ratios)}; the paper: 40 h / 18 h = 2.22x)", flush=True)
        for name in ("vc-fb fp32", "mc-fb fp32"):
            if name in per:
                ratios = [a / b for a, b in zip(rounds["fbc fp32"], rounds[name])]
                print(f"{preset:6s} time per update {name.split()[0]} / fb = {per['fbc fp32'] / per[name]:.2f}x "
                      f"(per round: {', '.join(f'{r:.2f}' for r in ratios)})", flush=True)
        if peak:
            print(f"{preset:6s} matmul peak  {peak:9.0f} GFLOP/s ({spec.batch_size} x {width} x {width} fp32, median "
                  f"of {len(peaks)} rounds: {', '.join(f'{p:.0f}' for p in peaks)})", flush=True)
            if "fbc fp32" in flops:
                # Round by round (each round's updates against the matmul timed right after them): the shared
                # machine's speed moves between rounds, and a ratio within one round cancels most of that.
                shares = [u * flops["fbc fp32"] / 1e9 / p for u, p in zip(rounds["fbc fp32"], peaks)]
                sustained = statistics.median(shares)
                flag = "" if sustained >= SUSTAINED_FLOOR else f"  ** BELOW {SUSTAINED_FLOOR:.0%}: it fell **"
                print(f"{preset:6s} fbc fp32 sustains {sustained:.0%} of the plain matmul timed beside it (median "
                      f"of rounds {', '.join(f'{x:.0%}' for x in shares)}; paper size held 70–80 % when measured, "
                      f"docs/pretraining.md){flag}", flush=True)
                results.append({"preset": preset, "impl": "fbc fp32", "share_of_matmul_peak": sustained,
                                "share_rounds": shares})
        if "baseline" in per:
            for name, ups in per.items():
                if name != "baseline":
                    ratios = [a / b for a, b in zip(rounds[name], rounds["baseline"])]
                    cpu_ratio = statistics.median(cpu_rounds[name]) / statistics.median(cpu_rounds["baseline"])
                    extra = f"; by CPU time {cpu_ratio:.2f}x" if device.type == "cpu" else ""
                    print(f"{preset:6s} ratio {name} / baseline = {ups / per['baseline']:.2f}x "
                          f"(per round: {', '.join(f'{r:.2f}' for r in ratios)}{extra})", flush=True)
                    if peak and name in flops and "baseline" in flops and name == "fbc fp32":
                        fewer = flops["baseline"] / flops[name]
                        base_gflops = per["baseline"] * flops["baseline"] / 1e9
                        print(f"{preset:6s} {name}: {fewer:.2f}x fewer FLOPs than the baseline; at the matmul "
                              f"peak it would reach {fewer * peak / base_gflops:.2f}x", flush=True)
                    if args.profile and flops and name == "fbc fp32" and device.type == "cpu":
                        ours_mm, base_mm = _matmul_share(steps[name]), _matmul_share(steps["baseline"])
                        bound = flops["baseline"] / flops[name] / base_mm
                        print(f"{preset:6s} matmul kernels take {ours_mm:.0%} of {name}'s update time and "
                              f"{base_mm:.0%} of the baseline's; at equal kernel speed {name} can reach at "
                              f"most {bound:.2f}x (FLOP ratio / baseline share: every other op free)", flush=True)
                        results.append({"preset": preset, "impl": name, "matmul_share": ours_mm,
                                        "baseline_matmul_share": base_mm, "ratio_bound": bound})
    if args.json:
        print(json.dumps({"device": str(device), "threads": args.threads, "domain": args.domain, "results": results}))


if __name__ == "__main__":
    main()
