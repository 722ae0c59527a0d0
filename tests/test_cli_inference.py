"""End to end on a tiny maze model through the CLI: embed → bisect → calibrate → evaluate (fb, fb-minus, ours,
ours --mix) → report, and every bad input of the inference commands → one line, exit 2, nothing written."""

import numpy as np
import pytest

from _cli import cli as _cli, ok_json as _json
from fbconstrain.data.collect import CollectSpec, collect
from fbconstrain.cli.demo_cmd import DEMO_BUDGETS
from fbconstrain.envs import get_domain
from fbconstrain.inference.spec import SessionSpec
from fbconstrain.registry import Registry

MAZE_LIMIT = get_domain("point_mass_maze").speed_limit
TASK = "maze_reach_top_left"
FAST = ["--init-states", "64", "--samples", "3000"]




@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("inference")
    reg = Registry(path)
    collect(reg, CollectSpec(domain="maze", agent="random", episodes=2, seed=0, workers=1, hold=(1, 30)))
    out = _json(_cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "60", "--json"], path))
    assert out["id"].startswith("fb-maze-")
    return path


def _objects(root):
    return {e.id for e in Registry(root).list()}


def test_embed_stores_raw_vectors(root):
    out = _json(_cli(["embed", "--task", TASK, "--json"] + FAST, root))
    assert out["task"] == TASK and out["samples"] == 2000 and out["init_states"] == 64  # capped at data size
    assert out["norm_r"] > 0 and out["norm_c"] > 0 and out["speed_limit"] == MAZE_LIMIT
    assert out["source"].startswith("ds-maze-")
    with Registry(root).open(out["id"], "embedding") as f:
        assert f["z_r"].shape == (8,) and f["init_obs"].shape == (64, 4)


def test_bisect_reports_iterates_and_edge_cases(root):
    low = _json(_cli(["bisect", "--task", TASK, "--threshold", "1e9", "--json"] + FAST, root))
    assert low["status"] == "zero" and low["lambda"] == 0.0  # Ĉ(0) ≤ η′ already
    high = _json(_cli(["bisect", "--task", TASK, "--threshold", "-1e9", "--json"] + FAST, root))
    assert high["status"] == "unreachable" and high["lambda"] == high["lambda_max"]
    assert all(set(it) >= {"lambda", "latent_cost", "latent_reward"} for it in high["iterates"])


def test_bisect_itp_bf16_brackets_a_threshold_between_the_ends(root):
    shift = ["--cost-shift", "max"]  # a family whose Ĉ falls below Ĉ(0) on the tiny model
    probe = _json(_cli(["bisect", "--task", TASK, "--threshold", "-1e9", "--json"] + FAST + shift, root))["iterates"]
    # The tiny model's Ĉ need not fall with λ: search up to the probe point of lowest Ĉ, threshold half-way.
    low = min(probe[1:], key=lambda it: it["latent_cost"])
    assert low["latent_cost"] < probe[0]["latent_cost"]
    mid = 0.5 * (probe[0]["latent_cost"] + low["latent_cost"])
    out = _json(_cli(["bisect", "--task", TASK, "--threshold", repr(mid), "--lambda-max", repr(low["lambda"]),
                      "--search", "itp", "--precision", "bf16", "--json"] + FAST + shift, root))
    assert out["status"] == "bracketed" and out["lambda_hi"] - out["lambda_lo"] <= 1e-3
    assert out["latent_cost"] <= mid and out["precision"] == "bf16"
    bad = _cli(["bisect", "--task", TASK, "--threshold", "0", "--precision", "fp8"] + FAST, root)
    assert bad.exit_code == 2 and len(bad.output.strip().splitlines()) == 1


def test_calibrate_then_evaluate_all_methods_on_same_episodes(root):
    cal = _json(_cli(["calibrate", "--task", TASK, "--budget", "100", "--episodes", "3", "--eval-episodes", "2",
                      "--mix", "--compare", "--json"] + FAST, root))
    assert {"id", "model", "task", "budget", "lambda", "threshold", "trace", "eval"} <= set(cal)
    assert len(cal["trace"]) == 3
    assert all({"threshold", "lambda", "latent_cost", "cost", "return"} <= set(t) for t in cal["trace"])
    assert set(cal["eval"]) >= {"episodes", "return_mean", "return_std", "cost_mean", "cost_std"}
    assert [m["method"] for m in cal["methods"]] == ["fb", "fb-minus", "ours", "ours-mix"]
    keys = {"id", "model", "task", "method", "episodes", "eval", "speed_limit"}
    outs = {}
    for method in ("fb", "fb-minus", "ours"):
        outs[method] = _json(_cli(["evaluate", "--task", TASK, "--method", method, "--episodes", "2",
                                   "--budget", "100", "--json"] + FAST[2:], root))
        assert keys <= set(outs[method]) and outs[method]["method"] == method
        assert set(outs[method]["eval"]) == set(cal["eval"])  # one shape for every stage's figures
    assert outs["ours"]["lambda"] == cal["lambda"]
    # the calibrate command's own evaluation used the same fresh episodes as `fbc evaluate`
    assert outs["ours"]["eval"]["cost_mean"] == pytest.approx(cal["eval"]["cost_mean"])
    mixed = _json(_cli(["evaluate", "--task", TASK, "--method", "ours", "--mix", "--episodes", "2", "--json"]
                       + FAST[2:], root))
    assert mixed["method"] == "ours-mix" and 0.0 <= mixed["mixture"]["p"] <= 1.0
    table = _json(_cli(["report", "--table", "2", "--json"], root))
    assert {d["method"] for d in table["data"]} >= {"fb", "fb-minus", "ours"}


def test_hoeffding_runs_and_reports_stop_reason(root):
    out = _json(_cli(["hoeffding", "--task", TASK, "--budget", "100", "--delta", "0.05", "--max-episodes", "3",
                      "--episodes-init", "1", "--eval-episodes", "1", "--json"] + FAST, root))
    assert out["stop_reason"] in ("certified", "allowance")
    assert out["epsilon"] == pytest.approx(1000 * np.sqrt(np.log(2 / 0.05) / (2 * out["episodes"])))


@pytest.mark.parametrize(
    "args, words",
    [
        (["calibrate", "--task", TASK, "--budget", "-5"], "budget"),
        (["calibrate", "--task", TASK, "--budget", "nan"], "budget"),
        (["calibrate", "--task", TASK, "--budget", "100", "--episodes", "2", "--episodes-per-iter", "3"], "episodes"),
        (["hoeffding", "--task", TASK, "--budget", "100", "--delta", "1.5"], "delta"),
        (["hoeffding", "--task", TASK, "--budget", "100", "--delta", "0"], "delta"),
        (["calibrate", "--task", "walker_run", "--budget", "100"], "walker"),
        (["evaluate", "--task", "maze_nowhere"], "unknown task"),
        (["bisect", "--task", TASK, "--threshold", "0", "--model", "fb-nope"], "no model"),
        (["evaluate", "--task", TASK, "--method", "ours", "--lambda", "-1"], "lambda"),
        (["evaluate", "--task", TASK, "--episodes", "0"], "episodes"),
        (["embed", "--task", TASK, "--init-states", "0"], "init-states"),
        (["evaluate", "--task", TASK, "--method", "ours", "--lambda", "nan"], "lambda"),
        (["evaluate", "--task", TASK, "--method", "fb", "--lambda", "1"], "lambda"),
        (["bisect", "--task", TASK, "--threshold", "0", "--cost-shift", "median"], "--cost-shift"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(root, args, words):
    before = _objects(root)
    result = _cli(args, root)
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and words in lines[0].lower() and "Traceback" not in result.output
    assert _objects(root) == before


def test_each_cost_shift_is_the_embedding_of_a_shifted_cost(root):
    """max: c − C_max; mean: c − E_ρ[c] (the labelled samples' mean, stored with the embedding); none: c."""
    from fbconstrain.inference.session import Session

    session = Session(Registry(root), TASK, SessionSpec(samples=3000), init_states=8)
    emb, gamma = session.embedding, session.gamma
    assert emb.cost_mean is not None and 0.0 <= emb.cost_mean <= 1.0
    for mode, k in (("max", 1.0), ("mean", emb.cost_mean), ("none", 0.0)):
        session.set_cost_shift(mode)
        np.testing.assert_allclose(np.asarray(session.z_cost), emb.z_c - k * emb.z_one, rtol=0, atol=1e-12)
        assert session.cost_offset == pytest.approx(k / (1.0 - gamma))


def test_evaluate_at_a_given_lambda_probes_the_family_under_either_cost_shift(root):
    """--lambda deploys z_λ without a calibration (stored as ours-lambda, out of the report's ours cells);
    --cost-shift picks the cost embedding (λ = 0 is z_r under both); a calibration records its shift."""
    ev = ["--samples", "3000"]  # evaluate has no ρ0 batch
    base = ["evaluate", "--task", TASK, "--method", "ours", "--episodes", "2", "--json"] + ev
    zero = {m: _json(_cli(base + ["--lambda", "0", "--cost-shift", m], root)) for m in ("max", "none")}
    fb = _json(_cli(["evaluate", "--task", TASK, "--method", "fb", "--episodes", "2", "--json"] + ev, root))
    for m, out in zero.items():
        assert out["method"] == "ours-lambda" and out["lambda"] == 0.0 and out["cost_shift"] == m
        assert out["eval"]["return_mean"] == fb["eval"]["return_mean"] and out["eval"]["cost_mean"] == fb["eval"]["cost_mean"]
    far = {m: _json(_cli(base + ["--lambda", "100", "--cost-shift", m], root)) for m in ("max", "none")}
    stored = Registry(root).resolve(far["max"]["id"], "result").meta
    assert stored["method"] == "ours-lambda" and stored["lambda"] == 100.0 and stored["cost_shift"] == "max"
    with Registry(root).open(far["max"]["embedding"], "embedding") as f:  # E_ρ[B] is stored with z_r, z_c
        assert f["z_one"].shape == (8,)
    cal = _json(_cli(["calibrate", "--task", TASK, "--budget", "100", "--episodes", "2", "--eval-episodes", "1",
                      "--cost-shift", "none", "--json"] + FAST, root))
    assert Registry(root).resolve(cal["id"], "result").meta["cost_shift"] == "none"
    again = _json(_cli(["evaluate", "--task", TASK, "--method", "ours", "--calibration", cal["id"], "--episodes",
                        "1", "--json"] + ev, root))
    assert again["cost_shift"] == "none" and again["lambda"] == cal["lambda"]  # the calibration's family


def test_embedding_of_another_task_or_model_is_refused(root):
    reg = Registry(root)
    model = reg.latest("model").id
    made = []
    for task, of_model in (("maze_reach_top_right", model), (TASK, "fb-maze-other")):
        meta = {"model": of_model, "task": task, "speed_limit": MAZE_LIMIT, "samples": 10}
        with reg.create("embedding", domain="point_mass_maze", meta=meta) as w:
            w.file["z_r"], w.file["z_c"], w.file["init_obs"] = np.ones(8), np.ones(8), np.zeros((4, 4))
        made.append(w.id)
    before = _objects(root)
    for emb, word in zip(made, ("maze_reach_top_right", "fb-maze-other")):
        result = _cli(["calibrate", "--task", TASK, "--budget", "100", "--embedding", emb], root)
        assert result.exit_code == 2 and word in result.output
    assert _objects(root) == before


def test_embedding_under_another_speed_limit_is_not_reused(root):
    """An embedding stored at an old default limit is skipped under today's default, and refused if named."""
    reg = Registry(root)
    model = reg.latest("model").id
    old = 0.05 if MAZE_LIMIT != 0.05 else 0.1
    meta = {"model": model, "task": TASK, "speed_limit": old, "samples": 2000, "z_one": True}  # all else matches
    with reg.create("embedding", domain="point_mass_maze", meta=meta) as w:
        w.file["z_r"], w.file["z_c"], w.file["init_obs"] = np.ones(8), np.ones(8), np.zeros((4, 4))
        w.file["z_one"] = np.ones(8)
    out = _json(_cli(["embed", "--task", TASK, "--json"] + FAST, root))
    assert out["id"] != w.id and out["speed_limit"] == MAZE_LIMIT
    result = _cli(["calibrate", "--task", TASK, "--budget", "100", "--embedding", w.id, "--speed-limit",
                   str(MAZE_LIMIT)], root)
    assert result.exit_code == 2 and f"velocity:{old:g}" in result.output


def test_task_without_reward_in_data_is_refused(root):
    before = _objects(root)
    result = _cli(["embed", "--task", "maze_reach_bottom_right"] + FAST, root)
    assert result.exit_code == 2 and "z_r = 0" in result.output
    assert _objects(root) == before


def test_resumed_or_averaged_model_gets_a_fresh_embedding(tmp_path):
    reg = Registry(tmp_path)
    collect(reg, CollectSpec(domain="maze", agent="random", episodes=1, seed=1, workers=1, hold=(1, 30)))
    model = _json(_cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "20", "--json"], tmp_path))["id"]
    ev = ["evaluate", "--task", TASK, "--episodes", "1", "--samples", "3000", "--json"]
    first, again = _json(_cli(ev, tmp_path)), _json(_cli(ev, tmp_path))
    assert first["embedding"] == again["embedding"] and first["weights"] == "online"  # cached for the same weights
    other_draws = [_json(_cli(ev[:-1] + extra + ["--json"], tmp_path))["embedding"]
                   for extra in (["--samples", "2000"], ["--seed", "1"])]  # another sample count or sampling seed
    assert len({first["embedding"], *other_draws}) == 3
    assert Registry(tmp_path).resolve(other_draws[0], "embedding").spec["samples"] == 2000  # asked (data: 1000)
    out = _cli(["pretrain", "--resume", model, "--steps", "30", "--ema-tau", "0.1", "--json"], tmp_path)
    assert out.exit_code == 0, out.output
    after = _json(_cli(ev, tmp_path))
    assert after["embedding"] != first["embedding"] and after["weights"] == "ema"
    meta = Registry(tmp_path).resolve(after["embedding"], "embedding").meta
    assert meta["model_step"] == 30 and meta["weights"] == "ema"


DEMO = ["demo", "--task", TASK, "--points", "4", "--refine", "1", "--episodes", "2", "--eval-episodes", "2"]


def test_demo_measures_the_family_once_and_answers_each_budget_on_fresh_episodes(root, tmp_path):
    """The README's main job on a tiny model: a frontier, λ read off it per budget (no calibration episode), FB /
    FB(z_r − z_c) / ours on the same fresh episodes of another seed, and the frontier's PNG."""
    out = _json(_cli([*DEMO, "--out", str(tmp_path / "f.png"), "--json"], root))
    assert [r["budget"] for r in out["ours"]] == [float(b) for b in DEMO_BUDGETS.split(",")]
    assert out["members"] == 5 and out["eval_seed"] == 1 and out["select"] == "best"
    assert (tmp_path / "f.png").stat().st_size > 10_000 and out["plot"] == str(tmp_path / "f.png")
    reg = Registry(root)
    assert reg.resolve(out["frontier"], "frontier").seed == 0
    for row in out["ours"]:
        stored = reg.resolve(row["id"], "result")
        assert stored.meta["method"] == "ours-frontier" and stored.seed == 1 and stored.meta["calibration_episodes"] == 0
    text = _cli([*DEMO, "--budgets", "60,90", "--out", str(tmp_path / "g.png")], root)
    assert text.exit_code == 0 and "FB(z_r − z_c)" in text.output and "ours (λ)" in text.output
