"""scripts/judge_models.py (issue 33's re-ship rule): it runs ``fbc frontier`` through the CLI on a real tiny model,
resumes from the JSON it kept, and its summary's figures are the ones the rule names, read off the members."""

import json

import pytest

from _cli import registry_copy
from _scripts import load_script
from fbconstrain.registry import Registry

TASK = "maze_reach_top_left"


def _load():
    return load_script("judge_models")


def test_figures_are_the_rules_on_hand_made_members():
    jm = _load()
    members = [{"lambda": lam, "return": r, "cost": c} for lam, r, c in
               [(0.0, 500, 300), (0.1, 480, 110), (0.2, 400, 95), (0.4, 420, 100), (0.8, 100, 5)]]
    rec = {"members": members[::-1], "baselines": {"fb-minus": {"return_mean": 390, "cost_mean": 60}}}
    g = jm.figures(rec, 100.0)
    assert g["fb"] == (500, 300) and g["minus"] == (390, 60)
    assert g["best"] == (420, 100, 0.4)  # cost ≤ η counts; 480 at 110 does not
    assert g["jump"] == (190, 0.0, 0.1)  # |110 − 300|, adjacent in λ (not in the stored order)
    assert jm.figures({**rec, "members": [m for m in members if m["cost"] > 100]}, 100.0)["best"] is None


def test_the_verdict_is_the_stated_rule_against_the_shipped_model_and_the_better_seed():
    jm = _load()
    scores = {("ship", 1.2): (300.0, 250.0), ("s0", 1.2): (240.0, 230.0), ("s1", 1.2): (250.0, 320.0),
              ("up", 1.2): (311.0, 241.0), ("low-zero", 1.2): (400.0, 229.0), ("edge", 1.2): (310.0, 300.0),
              ("mid", 1.2): (280.0, 315.0), ("other-limit", 0.4): (999.0, 999.0)}
    v = jm.decide(scores, "ship", ["s0", "s1"], 1.2)  # margin |240 − 250| = 10
    assert set(v) == {"s0", "s1", "up", "low-zero", "edge", "mid"}  # not the shipped model, not another limit
    assert v["up"].startswith("RE-SHIP")  # 311 > 300 + 10 and zero-shot 241 ≥ 250 − 10
    assert v["low-zero"].startswith("keep")  # zero-shot 229 < 250 − 10
    assert v["edge"].startswith("keep")  # 310 is not more than 300 + 10
    assert v["mid"].startswith("keep") and "; beats s1 (280.0 vs 250.0 + 10.0" in v["mid"]  # the seed, not shipped
    assert "does not beat s1 (311.0 vs 250.0 + 10.0; zero-shot 241.0 vs 320.0 − 10.0)" in v["up"]
    assert "s1" not in v["s1"].split(":", 1)[1]  # a seed is not judged against itself

    four, one = frozenset("abcd"), frozenset("a")
    tasks = {key: four for key in scores} | {("up", 1.2): one}
    v = jm.decide(scores, "ship", ["s0", "s1"], 1.2, tasks)
    assert v["up"] == "not judged: 1 of the shipped model's 4 tasks" and v["mid"].startswith("keep")
    assert list(jm.decide(scores, "ship", ["s0", "s1"], 1.2, tasks | {("s0", 1.2): one}).values())[0].startswith(
        "not judged")  # no margin from an incomplete seed


def test_the_rule_scores_at_the_shipped_models_own_default_limit():
    jm = _load()
    rows = {("ship", 0.4): {"walker_stand": {}}, ("ship", 1.2): {"walker_stand": {}},
            ("q", 0.35): {"quadruped_roll": {}}}
    assert jm.rule_limit(rows, "ship") == 1.2  # the walker's shipped speed limit
    assert jm.rule_limit({("q", 0.2): {"quadruped_roll": {}}}, "q") is None  # not judged at 0.35: no verdict
    assert jm.rule_limit(rows, "q") == 0.35 and jm.rule_limit(rows, "absent") is None


def test_it_runs_frontiers_through_the_cli_resumes_and_scores(tiny_maze_registry, tmp_path_factory, monkeypatch,
                                                             capsys):
    jm = _load()
    root = registry_copy(tiny_maze_registry, tmp_path_factory, "judge")
    model = Registry(root).list("model")[0].id
    out = tmp_path_factory.mktemp("judge_out")
    argv = ["judge_models", "--registry", str(root), "--out", str(out), "--model", model, "--tasks", TASK,
            "--limit", "0.014", "--points", "3", "--refine", "1", "--episodes", "1",
            "--extra", "--samples 2000 --per-round 1"]
    monkeypatch.setattr("sys.argv", argv)
    jm.main()
    (kept,) = out.glob("*.json")
    assert kept.name == f"{model}__{TASK}__0.014.json"
    rec = json.loads(kept.read_text())
    assert len(rec["members"]) == 4 and rec["episodes"] == 1 and rec["wall_s"] > 0
    assert len(Registry(root).list("frontier")) == 1
    stamp = kept.stat().st_mtime_ns
    jm.main()  # resumes: the kept JSON answers, no second frontier
    assert kept.stat().st_mtime_ns == stamp and len(Registry(root).list("frontier")) == 1
    capsys.readouterr()
    scores = jm.summary(out, 100.0, [])
    feasible = [m["return"] for m in rec["members"] if m["cost"] <= 100]
    assert scores == {(model, 0.014): (pytest.approx(max(feasible) if feasible else 0.0),
                                       pytest.approx(rec["members"][0]["return"]))}
    assert "**score** (1 tasks)" in capsys.readouterr().out


def test_a_bad_model_id_is_one_line_exit_2_and_writes_nothing(tiny_maze_registry, tmp_path, monkeypatch, capsys):
    jm = _load()
    for bad in ("no-such-model", "../x"):
        monkeypatch.setattr("sys.argv", ["judge_models", "--registry", str(tiny_maze_registry), "--out", str(tmp_path),
                                         "--model", bad, "--tasks", TASK, "--limit", "0.014"])
        with pytest.raises(SystemExit) as stop:
            jm.main()
        assert stop.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and bad in err[0]
    assert list(tmp_path.iterdir()) == []


def test_held_out_reruns_the_best_feasible_member_and_its_own_seed_gives_its_episodes_back(
        tiny_maze_registry, tmp_path_factory, monkeypatch, capsys):
    jm = _load()
    root = registry_copy(tiny_maze_registry, tmp_path_factory, "judge_held")
    model = Registry(root).list("model")[0].id
    out = tmp_path_factory.mktemp("judge_held_out")
    argv = ["judge_models", "--registry", str(root), "--out", str(out), "--model", model, "--tasks", TASK,
            "--limit", "0.014", "--points", "3", "--refine", "1", "--episodes", "2", "--budget", "1000",
            "--extra", "--samples 2000 --per-round 1"]
    for seed in ("0", "1"):
        monkeypatch.setattr("sys.argv", argv + ["--held-out", seed])
        jm.main()
    (frontier,) = out.glob("*.json")
    rec = json.loads(frontier.read_text())
    best = jm._best(rec, 1000.0)  # every member costs ≤ 1000 per 1000-step episode: one is feasible
    own = json.loads((out / "heldout" / f"{frontier.stem}__s0.json").read_text())
    assert (own["lambda"], own["return"], own["cost"], own["episodes"]) == (best["lambda"], best["return"],
                                                                            best["cost"], 2)
    fresh = json.loads((out / "heldout" / f"{frontier.stem}__s1.json").read_text())
    assert fresh["lambda"] == best["lambda"] and fresh["seed"] == 1
    assert len(Registry(root).list("frontier")) == 1  # the frontier was kept, not re-run
    capsys.readouterr()
    jm.summary(out, 1000.0, [])
    table = capsys.readouterr().out
    assert f"{own['return']:.0f} / {own['cost']:.0f} (0) |" in table  # the lowest seed's is shown
    assert f"mean {own['return']:.1f}, 1 of 1 within η" in table


def test_the_revised_rule_also_asks_for_no_more_tasks_over_the_budget_on_held_out_episodes():
    jm = _load()
    scores = {("ship", 1.2): (250.0, 250.0), ("s0", 1.2): (330.0, 330.0), ("s1", 1.2): (270.0, 380.0)}
    assert jm.decide(scores, "ship", ["s0", "s1"], 1.2)["s0"].startswith("RE-SHIP")  # 330 > 250 + 60
    over = {("ship", 1.2): 0, ("s0", 1.2): 2, ("s1", 1.2): 0}
    v = jm.decide(scores, "ship", ["s0", "s1"], 1.2, over=over)
    assert v["s0"].startswith("keep") and "tasks over η 2 vs 0" in v["s0"]  # two tasks over η on fresh episodes
    assert v["s1"].startswith("keep")  # 270 is not more than 250 + 60
    assert jm.decide(scores, "ship", ["s0", "s1"], 1.2, over={**over, ("s0", 1.2): 0})["s0"].startswith("RE-SHIP")


def _frontier(out, model, task, best_return, best_cost=80.0):
    """A hand-made stored frontier with one feasible member (λ 0.5) above an infeasible zero-shot member."""
    members = [{"lambda": 0.0, "return": 900.0, "cost": 300.0},
               {"lambda": 0.5, "return": best_return, "cost": best_cost}]
    rec = {"members": members, "baselines": {"fb-minus": {"return_mean": 100.0, "cost_mean": 50.0}}, "wall_s": 1.0}
    (out / f"{model}__{task}__1.2.json").write_text(json.dumps(rec))


def _draw(out, model, task, seed, ret, cost):
    (out / "heldout").mkdir(exist_ok=True)
    rec = {"lambda": 0.5, "seed": seed, "return": ret, "cost": cost, "episodes": 10}
    (out / "heldout" / f"{model}__{task}__1.2__s{seed}.json").write_text(json.dumps(rec))


def test_held_out_draws_pool_into_one_mean_and_the_verdict_reads_the_pooled_figures(tmp_path, capsys):
    jm = _load()
    for model in ("ship", "s0", "s1"):
        _frontier(tmp_path, model, "walker_stand", 500.0)
    draws = {"ship": [(300, 50), (330, 60), (270, 70)], "s0": [(420, 90), (400, 120), (410, 100)],
             "s1": [(340, 40), (350, 40), (330, 40)]}
    for model, figs in draws.items():
        for seed, (r, c) in zip((2, 3, 4), figs):
            _draw(tmp_path, model, "walker_stand", seed, r, c)
    _draw(tmp_path, "s1", "walker_stand", 5, 0, 0)  # a seed not named is not pooled
    held = jm._held(tmp_path, [2, 3, 4])
    assert held[("s0", "walker_stand", 1.2)] == {"return": 410.0, "cost": 310 / 3, "seed": "2,3,4", "episodes": 30,
                                                 "draws": [420, 400, 410]}
    assert ("s0", "walker_stand", 1.2) not in jm._held(tmp_path, [2, 6])  # a draw missing: not pooled
    assert jm._held(tmp_path, None)[("s1", "walker_stand", 1.2)]["seed"] == "2"  # default: the lowest seed
    jm.summary(tmp_path, 100.0, ["s0", "s1"], "ship", [2, 3, 4])
    text = capsys.readouterr().out
    assert "mean 410.0, 0 of 1 within η (per seed 420.0 / 400.0 / 410.0)" in text  # pooled cost 103.3 > η
    assert "| 410 / 103 ✗ (2,3,4) |" in text
    # s0: 410 > 300 + |410 − 340| but one task over η against none → kept; s1: 340 is not > 300 + 70
    verdicts = text.split("the revised rule on held-out seed(s) 2, 3, 4 at 1.2 m/s")[1]
    assert "- s0: keep the shipped model: does not beat ship (410.0 vs 300.0 + 70.0" in verdicts
    assert "tasks over η 1 vs 0" in verdicts and "- s1: not a candidate (reported only): does not beat" in verdicts


def test_only_the_candidates_can_be_re_shipped_so_no_seed_is_picked_by_its_return(tmp_path, capsys):
    jm = _load()
    for model, best in (("ship", 300.0), ("s0", 320.0), ("s1", 420.0), ("vc", 430.0)):
        _frontier(tmp_path, model, "walker_stand", best)
    jm.summary(tmp_path, 100.0, ["s0", "s1"], "ship")  # margin |320 − 420| = 100: nothing beats 300 + 100 but s1, vc
    text = capsys.readouterr().out
    assert "- s0: keep the shipped model: does not beat ship (320.0 vs 300.0 + 100.0" in text  # the default candidate
    assert "- s1: not a candidate (reported only): beats ship (420.0 vs 300.0 + 100.0" in text  # seed 1 never ships
    assert "- vc: not a candidate (reported only): beats ship" in text and "RE-SHIP" not in text
    jm.summary(tmp_path, 100.0, ["s0", "s1"], "ship", candidates=["s0", "vc"])  # a variant named as a candidate
    text = capsys.readouterr().out
    assert "- vc: RE-SHIP: beats ship (430.0 vs 300.0 + 100.0" in text and "- s1: not a candidate" in text
    jm.summary(tmp_path, 100.0, ["s0", "s1"], "ship", candidates=["typo"])  # a candidate with no frontiers
    assert "- typo: not judged: no frontiers of it at 1.2 m/s" in capsys.readouterr().out
    for model in ("ship", "s0", "s1"):  # held-out draws for all but the candidate vc
        _draw(tmp_path, model, "walker_stand", 2, 300.0, 50.0)
    jm.summary(tmp_path, 100.0, ["s0", "s1"], "ship", [2], candidates=["vc"])
    held = capsys.readouterr().out.split("the revised rule on held-out seed(s) 2")[1]
    assert "- vc: not judged: not every task's member run on held-out seed(s) 2" in held
    v = jm.decide({("ship", 1.2): (300.0, 0.0), ("s0", 1.2): (320.0, 0.0), ("s1", 1.2): (420.0, 0.0)}, "ship",
                  ["s0", "s1"], 1.2, candidates={"s0"})
    assert v["s1"].startswith("not a candidate") and v["s0"].startswith("keep")


def test_held_out_seeds_are_distinct_integers():
    jm = _load()
    assert jm._seeds("2,3,4") == [2, 3, 4] and jm._seeds("7") == [7]
    for bad in ("2,2", "", "two", "2,x"):
        with pytest.raises(Exception, match="distinct seeds"):
            jm._seeds(bad)
