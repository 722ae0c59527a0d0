"""``fbc frontier`` and ``fbc calibrate --frontier`` on a tiny maze model through the CLI: the stored object, its
members are ``fbc evaluate --lambda``'s episodes, the member at λ₀ is FB(z_r − z_c), any budget is answered from
it with no calibration episode, a calibration's own history serves too, and foreign ids are refused."""

import numpy as np
import pytest

from _cli import cli as _cli, ok_json as _json, registry_copy
from fbconstrain.registry import Registry
from fbconstrain.results import load_frontier

TASK = "maze_reach_top_left"
SAMPLES = ["--samples", "3000"]  # frontier and evaluate search nothing in the latent space
FAST = ["--init-states", "64", *SAMPLES]
SMALL = ["--points", "6", "--refine", "2", "--per-round", "1", "--episodes", "2"]


@pytest.fixture(scope="module")
def root(tiny_maze_registry, tmp_path_factory):
    return registry_copy(tiny_maze_registry, tmp_path_factory, "frontier")


@pytest.fixture(scope="module")
def front(root):
    return _json(_cli(["frontier", "--task", TASK, "--budgets", "60,100", *SMALL, "--json", *SAMPLES], root))


def test_frontier_is_stored_with_every_members_episodes(root, front):
    record, entry = load_frontier(Registry(root), front["id"])
    assert entry.kind == "frontier" and entry.id.startswith("frt-maze-") and entry.seed == 0
    lams = [m["lambda"] for m in record["members"]]
    assert len(lams) == 6 + 2 and lams == sorted(lams) and lams[0] == 0.0
    assert [m["round"] for m in record["members"]].count(0) == 6
    for m in record["members"]:
        assert len(m["returns"]) == len(m["costs"]) == 2 and m["cost"] == pytest.approx(np.mean(m["costs"]))
    assert [p["budget"] for p in front["picks"]] == [60.0, 100.0] and front["select"] == "best"
    assert set(front["baselines"]) == {"fb-minus"}
    shown = _cli(["registry", "list", "--kind", "frontier"], root)
    assert shown.exit_code == 0 and front["id"] in shown.output


def test_a_member_is_fbc_evaluate_at_its_lambda_and_lambda0_is_fb_minus(root, front):
    """The same seed gives the same episodes: the frontier's member at λ is `fbc evaluate --lambda λ`."""
    record, _ = load_frontier(Registry(root), front["id"])
    member = record["members"][3]
    ev = _json(_cli(["evaluate", "--task", TASK, "--method", "ours", "--lambda", repr(member["lambda"]),
                     "--episodes", "2", "--json", *SAMPLES], root))
    with Registry(root).open(ev["id"], "result") as f:
        assert np.array_equal(f["returns"][()], member["returns"]) and np.array_equal(f["costs"][()], member["costs"])
    at_scale = next(m for m in record["members"] if m["lambda"] == pytest.approx(front["scale"], rel=1e-12))
    minus = front["baselines"]["fb-minus"]
    assert (at_scale["return"], at_scale["cost"]) == (minus["return_mean"], minus["cost_mean"])


def test_calibrate_reads_any_budget_off_the_frontier_with_no_calibration_episode(root, front):
    out = _json(_cli(["calibrate", "--task", TASK, "--budget", "80", "--frontier", front["id"], "--seed", "1",
                      "--eval-episodes", "2", "--json", *FAST], root))
    assert out["method"] == "ours-frontier" and out["calibration_episodes"] == 0 and out["frontier"] == front["id"]
    assert out["episodes_read"] == 2 * 8 and out["episodes_at_lambda"] == 2
    assert out["lambda"] in [m["lambda"] for m in front["members"]]
    assert not any("frontier's own" in n for n in out["notes"])  # seed 1: episodes the frontier never saw
    assert any("no member" in n for n in out["notes"]) == (not out["calibration_feasible"])
    stored = Registry(root).resolve(out["id"], "result")
    assert stored.meta["method"] == "ours-frontier" and front["id"] in stored.inputs
    same_seed = _json(_cli(["calibrate", "--task", TASK, "--budget", "80", "--frontier", front["id"],
                            "--eval-episodes", "2", "--json", *FAST], root))
    assert any("frontier's own" in n for n in same_seed["notes"])  # judged on the episodes it was chosen by
    assert out["select"] == "best" and stored.meta["select"] == "best"  # a frontier's default: best
    given = _json(_cli(["calibrate", "--task", TASK, "--budget", "80", "--frontier", front["id"], "--select", "safe",
                        "--seed", "1", "--eval-episodes", "2", "--json", *FAST], root))
    assert given["select"] == "safe"


def test_a_calibrations_history_serves_another_budget(root):
    cal = _json(_cli(["calibrate", "--task", TASK, "--budget", "100", "--episodes", "4", "--eval-episodes", "2",
                      "--json", *FAST], root))
    out = _json(_cli(["calibrate", "--task", TASK, "--budget", "70", "--frontier", cal["id"], "--select", "closest",
                      "--eval-episodes", "2", "--json", *FAST], root))
    assert out["episodes_read"] == 4 and out["lambda"] in [t["lambda"] for t in cal["trace"]]
    plain = _json(_cli(["calibrate", "--task", TASK, "--budget", "70", "--frontier", cal["id"], "--eval-episodes", "2",
                        "--json", *FAST], root))
    assert plain["select"] == "safe"  # a calibration's history: safe unless given


def test_foreign_objects_and_bad_specs_are_one_line(root, front):
    for args, words in [
        (["calibrate", "--task", TASK, "--budget", "80", "--frontier", front["id"], "--cost-shift", "max"],
         "measured another family: cost_shift none (here max)"),
        (["calibrate", "--task", TASK, "--budget", "80", "--frontier", front["id"], "--speed-limit", "0.02"],
         "measured another family: cost velocity:0.014 (here velocity:0.02)"),
        (["calibrate", "--task", TASK, "--budget", "80", "--frontier", "../x"], "an id is a name"),
        (["frontier", "--task", TASK, "--budgets", "50,-1"], "--budgets"),
        (["frontier", "--task", TASK, "--points", "1"], "--points"),
    ]:
        result = _cli(args + (SAMPLES if args[0] == "frontier" else FAST), root)
        lines = result.output.strip().splitlines()
        assert result.exit_code == 2 and len(lines) == 1 and words in lines[0], (args, result.output)


def test_the_stored_frontier_plots(root, front, tmp_path):
    out = _json(_cli(["report", "--plot", front["id"], "--out", str(tmp_path / "f.png"), "--json"], root))
    assert out == {"plot": str(tmp_path / "f.png"), "frontier": front["id"]}
    assert (tmp_path / "f.png").stat().st_size > 10_000


def test_a_corrupt_frontier_is_one_line(root, front, tmp_path):
    """A frontier file that lost its episodes is refused in one line, exit 2, like every corrupt object."""
    import h5py

    bad = Registry(root).path_for("frontier", front["id"])
    copy = bad.with_name("frt-maze-broken.h5")
    copy.write_bytes(bad.read_bytes())
    with h5py.File(copy, "r+") as f:
        f.attrs["id"] = "frt-maze-broken"
        del f["costs"]
    result = _cli(["calibrate", "--task", TASK, "--budget", "80", "--frontier", "frt-maze-broken", *FAST], root)
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and "corrupt" in lines[0], result.output
    copy.unlink()
