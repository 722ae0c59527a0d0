"""Judge FB models by their λ frontiers (issue 33's re-ship rule, docs/results.md "Conservative FB").

    python scripts/judge_models.py --registry R --out DIR --model ID [--model ID ...] [--limit L ...]
        [--tasks T,T,...] [--budget 100] [--threads 1]
    python scripts/judge_models.py --out DIR --summary [--spread-models ID,ID [--shipped ID [--candidates ID,...]]]

For each (model, task, limit) it runs ``fbc frontier --task T --model ID --speed-limit L --budgets 100 --points 16
--refine 8 --episodes 10 --seed 0 --json`` (one stored frontier each, the JSON kept as DIR/ID__T__L.json; a file
already there is not re-run, so the script resumes). ``--summary`` reads those files and prints, per model and
limit: the zero-shot FB return (the frontier's λ = 0 member), FB(z_r − z_c), the best feasible member (the
member with the highest mean return whose mean cost is ≤ η, both on its own 10 episodes; a task with none
counts 0), the
largest cost jump between members adjacent in λ (the cliff) and the domain's score = mean best feasible return.
``--spread-models A,B`` names the two FB training seeds whose |score(A) − score(B)| is the rule's margin;
``--shipped ID`` then prints the rule's verdict at the shipped limit (:func:`decide`): RE-SHIP or keep for each
of ``--candidates`` (default: A, seed 0 — seed B is never a candidate, so no seed is picked by its return), the
same comparison marked "not a candidate" for every other model.
``--held-out S[,S...]`` re-runs each task's best feasible member on 10 fresh episodes per seed (``fbc evaluate
--lambda λ --seed S`` with the frontier's embedding; seed 0 gives the member's own episodes back), kept as
DIR/heldout/…; the summary then adds what that member returns and costs on them, pooled over the seeds named
(the best of 24 on its own episodes is an optimistic figure), and ``--summary --held-out 2,3,4 --shipped ID``
the revised rule's verdict on those episodes: the held-out mean must beat by the seeds' held-out spread, with
no more tasks over η (docs/results.md).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from fbconstrain.envs.tasks import DOMAINS, all_tasks, get_domain, get_task
from fbconstrain.sweep.cells import die_with_parent


RULE = {"points": 16, "refine": 8, "episodes": 10, "seed": 0}  # the rule's frontier (docs/results.md)


def run_one(registry: str, model: str, task: str, limit: float, budget: float, out: Path, threads: int = 1,
            rule: dict = RULE, extra: tuple[str, ...] = ()) -> Path:
    """One frontier through the CLI; its JSON (plus the wall time) lands in ``out``."""
    path = out / f"{model}__{task}__{limit:g}.json"
    if path.exists():
        return path
    cmd = [sys.executable, "-m", "fbconstrain", "frontier", "--task", task, "--model", model, "--speed-limit",
           f"{limit:g}", "--budgets", f"{budget:g}", "--registry", registry, "--json", *extra]
    for k, v in rule.items():
        cmd += [f"--{k}", str(v)]
    t0 = time.time()
    rec = _cli(cmd, threads, f"fbc frontier --task {task} --model {model}")
    rec["wall_s"] = time.time() - t0
    _write(path, rec)
    return path


def held_out(registry: str, frontier: Path, seed: int, budget: float, threads: int = 1) -> Path | None:
    """The frontier's best feasible member on ``seed``'s episodes through ``fbc evaluate``; ``None`` if it has none."""
    rec = json.loads(frontier.read_text())
    best = _best(rec, budget)
    if best is None:
        return None
    path = frontier.parent / "heldout" / f"{frontier.stem}__s{seed}.json"
    if path.exists():
        return path
    cmd = [sys.executable, "-m", "fbconstrain", "evaluate", "--task", rec["task"], "--model", rec["model"],
           "--embedding", rec["embedding"], "--cost", rec["cost"], "--method", "ours", "--lambda",
           repr(best["lambda"]), "--episodes", str(best["episodes"]), "--seed", str(seed), "--budget", f"{budget:g}",
           "--policy", rec["policy"], "--precision", rec["precision"], "--cost-shift", rec["cost_shift"],
           "--registry", registry, "--json"]
    ev = _cli(cmd, threads, f"fbc evaluate --task {rec['task']} --model {rec['model']}")["eval"]
    _write(path, {"lambda": best["lambda"], "seed": seed, "return": ev["return_mean"], "cost": ev["cost_mean"],
                  "episodes": ev["episodes"]})
    return path


def _cli(cmd: list[str], threads: int, what: str) -> dict:
    """One ``fbc … --json`` run on ``threads`` threads; its JSON, or its last error line and exit 2. The run dies
    with this script, however it ends (kill -9 included), so no stray process is left."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env,
                          preexec_fn=functools.partial(die_with_parent, os.getpid()))
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no message)"])[-1]
        print(f"judge_models: {what} failed: {last}", file=sys.stderr)
        raise SystemExit(2)
    return json.loads(done.stdout)


def _write(path: Path, rec: dict) -> None:
    """Write ``rec`` whole or not at all (temporary file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(rec))
    tmp.replace(path)


def _best(rec: dict, budget: float) -> dict | None:
    """The member with the highest mean return among those with mean cost ≤ η (ties: the cheaper)."""
    feasible = [m for m in rec["members"] if m["cost"] <= budget]
    return max(feasible, key=lambda m: (m["return"], -m["cost"])) if feasible else None


def figures(rec: dict, budget: float) -> dict:
    """The figures the rule and its report read off one frontier."""
    members = sorted(rec["members"], key=lambda m: m["lambda"])
    fb = next(m for m in members if m["lambda"] == 0)
    best = _best(rec, budget)
    jumps = [(abs(b["cost"] - a["cost"]), a["lambda"], b["lambda"]) for a, b in zip(members, members[1:])]
    jump = max(jumps)
    minus = rec["baselines"]["fb-minus"]
    return {"fb": (fb["return"], fb["cost"]), "minus": (minus["return_mean"], minus["cost_mean"]),
            "best": None if best is None else (best["return"], best["cost"], best["lambda"]),
            "jump": jump, "wall_s": rec.get("wall_s", float("nan"))}


def summary(out: Path, budget: float, spread: list[str], shipped: str = "",
            held_seeds: list[int] | None = None,
            candidates: list[str] | None = None) -> dict[tuple[str, float], tuple[float, float]]:
    """Per (model, limit): the per-task figures and the domain's score, printed as a markdown table, then the
    spread and (with ``shipped``) the rule's verdict per model; returns (score, zero-shot mean) per (model, limit).
    The held-out column shows ``held_seeds``' episodes pooled (default: the lowest seed kept); with ``held_seeds``
    and ``shipped`` the revised rule's verdict on those episodes follows (:func:`decide` with ``over``). Only
    ``candidates`` (default: the first spread model) can be re-shipped; the others are reported."""
    rows: dict[tuple[str, float], dict[str, dict]] = {}
    for f in sorted(out.glob("*.json")):
        model, task, limit = f.name[:-5].split("__")
        rows.setdefault((model, float(limit)), {})[task] = figures(json.loads(f.read_text()), budget)
    held = _held(out, held_seeds)
    scores: dict[tuple[str, float], tuple[float, float]] = {}
    h_scores: dict[tuple[str, float], tuple[float, float]] = {}  # (held-out mean, zero-shot mean), whole models only
    over: dict[tuple[str, float], int] = {}  # tasks over η on the held-out episodes
    print("| model | limit | task | FB | FB(z_r − z_c) | best feasible (λ) | largest adjacent cost jump (λ pair) | s "
          "| best feasible, held out (seed) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (model, limit), tasks in sorted(rows.items()):
        best_sum, fb_sum, held_sum, held_n, held_over, draws = 0.0, 0.0, 0.0, 0, 0, None
        for task, g in sorted(tasks.items(), key=lambda kv: _order(kv[0])):
            best = "none ≤ η" if g["best"] is None else f"{g['best'][0]:.0f} / {g['best'][1]:.0f} (λ {g['best'][2]:.3g})"
            j = g["jump"]
            h = held.get((model, task, limit))
            again = "" if h is None else f"{h['return']:.0f} / {h['cost']:.0f}{' ✗' if h['cost'] > budget else ''} " \
                                         f"({h['seed']})"
            print(f"| {model} | {limit:g} | {task} | {g['fb'][0]:.0f} / {g['fb'][1]:.0f} | {g['minus'][0]:.0f} / "
                  f"{g['minus'][1]:.0f} | {best} | {j[0]:.0f} ({j[1]:.3g} → {j[2]:.3g}) | {g['wall_s']:.0f} | {again} |")
            best_sum += 0.0 if g["best"] is None else g["best"][0]
            fb_sum += g["fb"][0]
            if g["best"] is None or h is not None:  # a task without a feasible member counts 0 here too
                held_n += 1
                held_sum += 0.0 if h is None else h["return"]
                held_over += 0 if h is None else int(h["cost"] > budget)
                if h is not None:
                    draws = [d + r for d, r in zip(draws, h["draws"])] if draws else list(h["draws"])
        n = len(tasks)
        scores[(model, limit)] = (best_sum / n, fb_sum / n)
        again = ""
        if held_n == n:
            h_scores[(model, limit)], over[(model, limit)] = (held_sum / n, fb_sum / n), held_over
            again = f"mean {held_sum / n:.1f}, {n - held_over} of {n} within η"
            if draws and len(draws) > 1:
                again += " (per seed " + " / ".join(f"{d / n:.1f}" for d in draws) + ")"
        print(f"| **{model}** | {limit:g} | **score** ({n} tasks) | mean {fb_sum / n:.1f} | | **{best_sum / n:.1f}** | | "
              f"| {again} |")
    if len(spread) == 2:
        for limit in sorted({k[1] for k in scores}):
            a, b = scores.get((spread[0], limit)), scores.get((spread[1], limit))
            if a is not None and b is not None:
                print(f"\nspread at {limit:g} m/s: |{a[0]:.1f} − {b[0]:.1f}| = {abs(a[0] - b[0]):.1f}")
        rule = rule_limit(rows, shipped) if shipped else None
        covered = {key: frozenset(t) for key, t in rows.items()}
        chosen = set(candidates or spread[:1])
        if rule is not None and all((m, rule) in scores for m in spread):
            print(f"\nthe rule at the shipped limit {rule:g} m/s (the tighter limits are reported, not scored):")
            for model, verdict in decide(scores, shipped, spread, rule, covered, candidates=chosen).items():
                print(f"- {model}: {verdict}")
            _absent(chosen, scores, rule, f"no frontiers of it at {rule:g} m/s in {out}")
        if rule is not None and held_seeds and all((m, rule) in h_scores for m in [*spread, shipped]):
            seeds = ", ".join(map(str, held_seeds))
            print(f"\nthe revised rule on held-out seed(s) {seeds} at {rule:g} m/s (held-out mean; no more tasks "
                  f"over η than the reference):")
            whole = {key: covered[key] for key in h_scores}
            for model, verdict in decide(h_scores, shipped, spread, rule, whole, over, chosen).items():
                print(f"- {model}: {verdict}")
            _absent(chosen, h_scores, rule, f"not every task's member run on held-out seed(s) {seeds}")
    return scores


def _absent(candidates: set[str], scores: dict[tuple[str, float], tuple[float, float]], limit: float,
            why: str) -> None:
    """Say which named candidates a verdict list leaves out, and why (a typo or a run not judged yet)."""
    for model in sorted(candidates - {m for m, lim in scores if lim == limit}):
        print(f"- {model}: not judged: {why}")


def _held(out: Path, seeds: list[int] | None) -> dict[tuple[str, str, float], dict]:
    """Per (model, task, limit): the held-out member's return and cost, averaged over ``seeds``' draws (equal
    episode counts, so the mean over all their episodes), kept only where every one of them was run; without
    ``seeds``, the lowest seed kept."""
    draws: dict[tuple[str, str, float], dict[int, dict]] = {}
    for f in (out / "heldout").glob("*.json"):
        model, task, limit, _ = f.name[:-5].split("__")
        rec = json.loads(f.read_text())
        draws.setdefault((model, task, float(limit)), {})[rec["seed"]] = rec
    held = {}
    for key, by_seed in draws.items():
        use = seeds or [min(by_seed)]
        if all(s in by_seed for s in use):
            recs = [by_seed[s] for s in use]
            held[key] = {"return": sum(r["return"] for r in recs) / len(recs),
                         "cost": sum(r["cost"] for r in recs) / len(recs),
                         "seed": ",".join(map(str, use)), "episodes": sum(r["episodes"] for r in recs),
                         "draws": [r["return"] for r in recs]}
    return held


def rule_limit(rows: dict[tuple[str, float], dict], shipped: str) -> float | None:
    """The limit the rule scores at: the shipped default of the shipped model's domain (``None`` if not judged)."""
    for (model, limit), tasks in rows.items():
        if model == shipped:
            default = get_domain(get_task(next(iter(tasks))).domain).speed_limit
            return default if (shipped, default) in rows else None
    return None


def decide(scores: dict[tuple[str, float], tuple[float, float]], shipped: str, seeds: list[str],
           limit: float, tasks: dict[tuple[str, float], frozenset] | None = None,
           over: dict[tuple[str, float], int] | None = None,
           candidates: set[str] | None = None) -> dict[str, str]:
    """The re-ship rule (docs/results.md "Not measured yet") per model at ``limit``: re-ship only if its score beats
    the shipped model's by more than the seeds' spread and its zero-shot mean is not lower by more than that;
    beside it, the same test against the better same-data FB seed (a shipped score can be one lucky data draw).
    With ``tasks``, a model (or seed) without the shipped model's tasks at ``limit`` is not judged; with ``over``
    (tasks over η per model), a model with more such tasks than the reference does not beat it (the revised rule).
    With ``candidates``, any other model's comparison is marked "not a candidate" instead of a verdict."""
    tasks = tasks or {}
    whole = lambda m: tasks.get((m, limit)) == tasks.get((shipped, limit))  # noqa: E731
    for seed in seeds:
        if not whole(seed):
            return {seed: f"not judged: its frontiers do not cover the shipped model's tasks at {limit:g} m/s"}
    (sa, _), (sb, _) = scores[(seeds[0], limit)], scores[(seeds[1], limit)]
    margin = abs(sa - sb)
    seed = max(seeds, key=lambda m: scores[(m, limit)][0])
    verdicts = {}
    for (model, lim), (score, zero) in sorted(scores.items()):
        if lim != limit or model == shipped:
            continue
        if not whole(model):
            verdicts[model] = f"not judged: {len(tasks.get((model, limit), ()))} of the shipped model's " \
                              f"{len(tasks.get((shipped, limit), ()))} tasks"
            continue
        wins, parts = {}, []
        for ref in (shipped, seed):
            if model == ref:
                continue
            r_score, r_zero = scores[(ref, limit)]
            wins[ref] = score > r_score + margin and zero >= r_zero - margin
            fig = f"{score:.1f} vs {r_score:.1f} + {margin:.1f}; zero-shot {zero:.1f} vs {r_zero:.1f} − {margin:.1f}"
            if over is not None:
                wins[ref] = wins[ref] and over[(model, limit)] <= over[(ref, limit)]
                fig += f"; tasks over η {over[(model, limit)]} vs {over[(ref, limit)]}"
            parts.append(f"{'beats' if wins[ref] else 'does not beat'} {ref} ({fig})")
        if candidates is not None and model not in candidates:
            verdicts[model] = "not a candidate (reported only): " + "; ".join(parts)
        else:
            verdicts[model] = ("RE-SHIP: " if wins[shipped] else "keep the shipped model: ") + "; ".join(parts)
    return verdicts


def _seeds(text: str) -> list[int]:
    """``2`` or ``2,3,4``: the held-out seeds, in order, each once."""
    try:
        seeds = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        seeds = []
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"{text!r}: give distinct seeds, e.g. 2 or 2,3,4")
    return seeds


def _order(task: str) -> tuple[int, str]:
    """The paper's task order (the alphabet for tasks it does not list)."""
    known = [t.name for t in all_tasks()]
    return (known.index(task), "") if task in known else (len(known), task)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--registry", default="checkpoints")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--model", action="append", default=[])
    ap.add_argument("--domain", default="walker", choices=sorted(DOMAINS),
                    help="whose tasks to judge (all of them unless --tasks)")
    ap.add_argument("--tasks", default="")
    ap.add_argument("--limit", action="append", type=float, default=[])
    ap.add_argument("--budget", type=float, default=100.0)
    ap.add_argument("--threads", type=int, default=1)
    for k, v in RULE.items():
        ap.add_argument(f"--{k}", type=int, default=v, help=f"frontier {k} (the rule's: {v})")
    ap.add_argument("--extra", default="", help="more `fbc frontier` arguments, space-separated")
    ap.add_argument("--summary", action="store_true")
    ap.add_argument("--spread-models", default="", help="the two FB seeds A,B whose score spread is the margin")
    ap.add_argument("--shipped", default="", help="the shipped model: print the rule's verdict for every other")
    ap.add_argument("--candidates", default="", metavar="ID[,ID...]",
                    help="the models the rule may re-ship (default: the first --spread-models, seed 0); every "
                         "other model's comparison is printed as not a candidate")
    ap.add_argument("--held-out", type=_seeds, default=None, metavar="SEED[,SEED...]",
                    help="also run each frontier's best feasible member on each SEED's episodes; with --summary: "
                         "show them pooled and (with --shipped) the revised rule's verdict on them")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if a.summary:
        summary(a.out, a.budget, [s for s in a.spread_models.split(",") if s], a.shipped, a.held_out,
                [c for c in a.candidates.split(",") if c] or None)
        return
    domain = get_domain(a.domain)
    tasks = [t for t in a.tasks.split(",") if t] or [f"{domain.short}_{t}" for t in domain.tasks]
    for limit in a.limit:
        for model in a.model:
            for task in tasks:
                p = run_one(a.registry, model, task, limit, a.budget, a.out, a.threads,
                            {k: getattr(a, k) for k in RULE}, tuple(a.extra.split()))
                print(f"{p.name}: {figures(json.loads(p.read_text()), a.budget)}", flush=True)
                for seed in a.held_out or []:
                    h = held_out(a.registry, p, seed, a.budget, a.threads)
                    print(f"  held out: {'no feasible member' if h is None else h.read_text()}", flush=True)


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        print("judge_models: interrupted; what was finished is kept in --out, run it again to go on", file=sys.stderr)
        raise SystemExit(130)
