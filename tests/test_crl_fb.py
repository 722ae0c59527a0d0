"""CRL_FB pretraining (paper §4.1, eq. 7–10): the Lagrangian's math, the conditioning, checkpoints and exact resume."""

import json
import math

import pytest
import torch
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.fb import losses as L
from fbconstrain.fb.conditioning import CRL_METRICS, ConstrainedConditioning, eta_unit, task_vector
from fbconstrain.fb.checkpoint import export_model, load_checkpoint, load_model, model_method, read_metrics
from fbconstrain.fb.metrics import metric_columns
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.networks import Multiplier
from fbconstrain.fb.spec import resolve_spec
from fbconstrain.fb.train import pretrain, resume
from fbconstrain.fb.agent import METRIC_NAMES
from fbconstrain.registry import Registry

from _maze_data import maze_rollouts
from _checkpoints import assert_same_training_state, states_equal


@pytest.fixture(scope="module")
def reg(tmp_path_factory):
    r = Registry(tmp_path_factory.mktemp("crlreg"))
    maze_rollouts(r, episodes=2, length=200)
    return r


def tiny(**changes):
    return resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", "method": "crl-fb", **changes})


# ---------------------------------------------------------------------------------------------- the math
def test_the_spec_and_the_networks_know_the_same_methods():
    from typing import get_args

    from fbconstrain.fb.model import METHODS
    from fbconstrain.fb.spec import PretrainSpec

    assert get_args(PretrainSpec.model_fields["method"].annotation) == METHODS


def test_eta_unit_and_task_vector_exact():
    assert eta_unit(50, 0.98) == pytest.approx(math.sqrt(50) / 0.02)
    z_r, z_c = torch.ones(3, 2), -torch.ones(3, 2)
    t = task_vector(z_r, z_c, torch.tensor([0.5, -1.0, 0.0]))
    assert t.tolist() == [[1, 1, -1, -1, 0.5], [1, 1, -1, -1, -1.0], [1, 1, -1, -1, 0.0]]
    assert task_vector(torch.ones(2), torch.zeros(2), 0.25).tolist() == [1, 1, 0, 0, 0.25]  # one task, scalar η


def test_lagrangian_actor_loss_matches_eq_10_and_pushes_the_cost_down():
    """−mean[min_k F_kᵀz_r − λ (max_k F_kᵀz_c − η)], and its gradient lowers the latent cost exactly when λ > 0."""
    g = torch.Generator().manual_seed(0)
    f = torch.randn(2, 3, 4, generator=g, dtype=torch.float64)
    z_r = torch.tensor([[1.0, 0, 0, 0]] * 3, dtype=torch.float64)
    z_c = torch.tensor([[0, 2.0, 0, 0]] * 3, dtype=torch.float64)  # orthogonal to z_r
    eta = torch.tensor([0.5, -0.5, 0.0], dtype=torch.float64)
    lam = torch.tensor([0.0, 1.0, 3.0], dtype=torch.float64)
    loss, q_r, cost = L.lagrangian_actor_loss(f, z_r, z_c, eta, lam)
    want_q = [min(f[k, i] @ z_r[i] for k in range(2)) for i in range(3)]
    want_c = [max(f[k, i] @ z_c[i] for k in range(2)) for i in range(3)]
    want = -sum(want_q[i] - lam[i] * (want_c[i] - eta[i]) for i in range(3)) / 3
    assert loss.item() == pytest.approx(float(want), rel=1e-12)
    assert q_r.tolist() == pytest.approx([float(v) for v in want_q]) and cost.tolist() == pytest.approx(
        [float(v) for v in want_c])
    # move every F along z_c by s: dq_r/ds = 0, dC/ds = ‖z_c‖ = 2, so d loss/ds = mean_i λ_i · 2 > 0
    s = torch.zeros((), dtype=torch.float64, requires_grad=True)
    moved = f + s * torch.tensor([0, 1.0, 0, 0], dtype=torch.float64)
    lam_param = lam.clone().requires_grad_(True)
    L.lagrangian_actor_loss(moved, z_r, z_c, eta, lam_param)[0].backward()
    assert s.grad.item() == pytest.approx(2 * (0 + 1 + 3) / 3)  # descent lowers the cost
    assert lam_param.grad is None or torch.all(lam_param.grad == 0)  # the actor does not move λ
    s.grad = None
    moved = f + s * torch.tensor([0, 1.0, 0, 0], dtype=torch.float64)
    L.lagrangian_actor_loss(moved, z_r, z_c, eta, torch.zeros(3, dtype=torch.float64))[0].backward()
    assert s.grad.item() == 0.0  # λ = 0: the cost term is off, the actor is FB's


def test_multiplier_loss_gradient_is_the_budget_gap():
    lam = torch.tensor([1.0, 2.0], requires_grad=True)
    cost, eta = torch.tensor([5.0, 1.0]), torch.tensor([3.0, 4.0])
    L.multiplier_loss(lam, cost, eta, scale=2.0).backward()
    assert lam.grad.tolist() == pytest.approx([(3 - 5) / 2 / 2, (4 - 1) / 2 / 2])


def test_multiplier_starts_at_one_and_is_bounded_by_its_cap():
    net = Multiplier(3, (4,), cap=10.0)
    with torch.no_grad():
        for layer in net.mlp.layers:
            layer.weight.zero_(), layer.bias.zero_()
        assert net(torch.randn(5, 3)).tolist() == pytest.approx([1.0] * 5)  # λ = 1 at a zero MLP output
        net.mlp.layers[-1].bias.fill_(1e3)
        assert net(torch.randn(5, 3)).tolist() == pytest.approx([10.0] * 5)  # never above Λ
    with pytest.raises(ValueError, match="cap"):
        Multiplier(3, (4,), cap=1.0)


@pytest.mark.parametrize("over", [True, False])
def test_lambda_rises_over_budget_and_falls_to_zero_under_it(over):
    torch.manual_seed(0)
    net = Multiplier(5, (16,), cap=100.0)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    task = torch.randn(64, 5)
    eta = torch.zeros(64)
    cost = torch.full((64,), 1.0 if over else -1.0)  # latent cost above / below the budget
    start = net(task).mean().item()
    trace = []
    for _ in range(300):
        opt.zero_grad()
        L.multiplier_loss(net(task), cost, eta).backward()
        opt.step()
        trace.append(net(task).mean().item())
    assert 0 <= min(trace) and max(trace) <= 100  # λ ∈ (0, Λ) always
    if over:
        assert trace[-1] > start + 1 and trace[-1] > trace[len(trace) // 2]
    else:
        assert trace[-1] < 0.05 < start


def test_the_task_vector_reaches_f_the_actor_and_lambda():
    spec = tiny()
    torch.manual_seed(0)
    model = FBModel.from_arch(spec.arch(4, 2)).eval()
    d = model.d
    assert model.task_dim == 2 * d + 1 and model.multiplier is not None and model.arch["method"] == "crl-fb"
    obs, act = torch.randn(3, 4), torch.rand(3, 2) * 2 - 1
    z_r, z_c = model.project(torch.randn(3, d)), model.project(torch.randn(3, d))
    with torch.no_grad():
        outs = []
        for eta in (-0.5, 0.5):
            t = task_vector(z_r, z_c, torch.full((3,), eta))
            outs.append((model.policy(obs, t), model.successor(obs, act, t), model.multiplier(t)))
        t2 = task_vector(z_r, model.project(torch.randn(3, d)), torch.full((3,), 0.5))
        other_c = (model.policy(obs, t2), model.successor(obs, act, t2))
    for a, b in zip(outs[0], outs[1]):  # η alone changes every output
        assert not torch.allclose(a, b)
    assert not torch.allclose(other_c[0], outs[1][0]) and not torch.allclose(other_c[1], outs[1][1])  # and z_c
    # an FB model keeps its arch (no method key) and has no multiplier
    fb = FBModel.from_arch(resolve_spec("point_mass_maze", preset="tiny").arch(4, 2))
    assert "method" not in fb.arch and fb.multiplier is None and fb.task_dim == fb.d


def test_training_draws_budgets_in_the_stated_range_and_z_c_from_other_states():
    spec = tiny(batch_size=8)
    cond = ConstrainedConditioning(spec.latent_dim, 4, spec.gamma, torch.device("cpu"))
    b = torch.nn.functional.normalize(torch.randn(8, spec.latent_dim), dim=1) * math.sqrt(spec.latent_dim)
    draws = cond.draw(torch.Generator().manual_seed(1), 8)
    t = cond.task(b, draws)
    z_r, z_c, eta = cond.split(t)
    assert t.shape == (8, 2 * spec.latent_dim + 1)
    assert torch.all(eta.abs() <= cond.unit) and torch.allclose(t[:, -1], 2 * draws[2] - 1)
    assert torch.allclose(z_r[:4], torch.roll(b, -1, 0)[:4]) and torch.allclose(z_c[:4], torch.roll(b, -2, 0)[:4])
    assert torch.allclose(z_c.norm(dim=1), torch.full((8,), math.sqrt(spec.latent_dim)))


def test_family_z_c_is_fbc_embeds_z_c_of_the_same_limit_and_rows(reg):
    """The family draw's z_c of a row is eq. 6 of the velocity indicator at that row's limit, over the batch's
    rows with the current B: what ``fbc embed`` computes (embed_labels) for the same limit, B and rows."""
    from fbconstrain.data.dataset import latest_dataset, load_dataset
    from fbconstrain.envs import get_domain
    from fbconstrain.envs.cost import indicator_cost
    from fbconstrain.fb.conditioning import family_cost_z, family_limits
    from fbconstrain.fb.datasets import relative_speeds
    from fbconstrain.inference.embed import embed_labels

    data = load_dataset(reg, latest_dataset(reg, "point_mass_maze").id).transitions().subset(range(0, 400, 3))
    rel = relative_speeds("maze", data)
    limit = get_domain("maze").speed_limit
    torch.manual_seed(0)
    model = FBModel.from_arch(tiny().arch(data.obs.shape[1], data.action.shape[1])).eval()
    with torch.no_grad():
        b = model.backward(torch.as_tensor(data.next_obs))
    limits = family_limits(torch.tensor([0.0, 0.3, 0.6, 0.999]))
    assert float(limits[0]) == pytest.approx(0.25) and float(limits[-1]) == pytest.approx(0.25 * 8 ** 0.999)
    z = family_cost_z(b.double(), torch.as_tensor(rel), limits.double())
    for i, m in enumerate(limits.tolist()):
        ref = embed_labels(model, data.next_obs, indicator_cost(rel * limit, m * limit))
        assert 0 < float((rel > m).mean()) < 1  # the indicator is on for some rows, off for others
        torch.testing.assert_close(z[i].float(), ref.float(), rtol=1e-5, atol=1e-6)


def test_family_draw_replaces_a_share_of_the_rows_with_the_deployed_encoding():
    spec = tiny(batch_size=64, cost_z="family", cost_z_share=0.5)
    d = spec.latent_dim
    cond = ConstrainedConditioning(d, 16, spec.gamma, torch.device("cpu"), family=True, share=0.5)
    mixture = ConstrainedConditioning(d, 16, spec.gamma, torch.device("cpu"))
    b = torch.nn.functional.normalize(torch.randn(64, d), dim=1) * math.sqrt(d)
    speed = torch.rand(64) * 3
    draws = cond.draw(torch.Generator().manual_seed(1), 64)
    assert len(draws) == 4 and draws[3].shape == (3, 64)
    z_r, z_c, eta = cond.split(cond.task(b, (*draws, speed)))
    z_r0, z_c0, eta0 = mixture.split(mixture.task(b, draws[:3]))
    from fbconstrain.fb.conditioning import family_cost_z, family_limits

    raw = family_cost_z(b, speed, family_limits(draws[3][1]))
    use = draws[3][0] < 0.5
    assert 10 < int(use.sum()) < 54 and torch.equal(z_r, z_r0)  # z_r: the mixture's, untouched
    torch.testing.assert_close(z_c[use], L.project_sphere(raw[use], d))
    assert torch.equal(z_c[~use], z_c0[~use]) and torch.equal(eta[~use], eta0[~use])
    eta_in = torch.clamp(draws[3][2] / raw.norm(dim=1), max=1.0)  # η_in = q/‖z_c‖ (inference/search/crl.py)
    torch.testing.assert_close(eta[use] / cond.unit, eta_in[use])


# ---------------------------------------------------------------------------------------------- training
@pytest.mark.parametrize("cost_z", ["mixture", "family"])
def test_tiny_crl_fb_resumes_exactly_with_either_cost_z_draw(reg, cost_z):
    spec = tiny(steps=20, log_every=5, save_every=10, seed=5, cost_z=cost_z)
    full = pretrain(reg, "maze", spec, model_id=f"fb-maze-crl-{cost_z}-full")
    assert reg.resolve(full.id, "model").spec["cost_z"] == cost_z

    def interrupt(done, total, info):
        if done >= 12:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pretrain(reg, "maze", spec, model_id=f"fb-maze-crl-{cost_z}-cut", progress=interrupt)
    resume(reg, f"fb-maze-crl-{cost_z}-cut")
    assert_same_training_state(load_checkpoint(reg, full.id), load_checkpoint(reg, f"fb-maze-crl-{cost_z}-cut"),
                               generator=False)
    if cost_z == "family":  # the draw changes what is trained
        other = load_checkpoint(reg, "fb-maze-crl-mixture-full")
        assert not states_equal(other.state["model"], load_checkpoint(reg, full.id).state["model"])


def test_a_stored_crl_spec_without_cost_z_reads_as_the_mixture_it_was_trained_with():
    from pathlib import Path

    from fbconstrain.fb.spec import make_spec, stored_values

    shipped = Registry(Path(__file__).resolve().parents[1] / "checkpoints").resolve("fb-maze-crlfb-cpu-v1", "model")
    assert "cost_z" not in shipped.spec
    assert make_spec(stored_values(shipped.spec)).cost_z == "mixture"


# ---------------------------------------------------------------------------------------------- training
def test_tiny_crl_fb_trains_logs_lambda_and_resumes_exactly(reg, tmp_path):
    spec = tiny(steps=30, log_every=5, save_every=10, seed=4)
    full = pretrain(reg, "maze", spec)
    cols, table = read_metrics(reg, full.id)
    assert cols == metric_columns(METRIC_NAMES + CRL_METRICS) and table.shape == (6, len(cols))
    assert all(r["lambda_mean"] >= 0 and r["latent_violation"] >= 0 for r in full.metrics)
    entry = reg.resolve(full.id, "model")
    assert model_method(entry) == "crl-fb" and entry.spec["method"] == "crl-fb"
    ck = load_checkpoint(reg, full.id)
    assert len(ck.state["optimizer"]["param_groups"]) == 3  # F+B, actor, λ
    assert any(k.startswith("multiplier.") for k in ck.state["model"])

    def interrupt(done, total, info):
        if done >= 15:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pretrain(reg, "maze", spec, model_id="fb-maze-crl-interrupted", progress=interrupt)
    assert reg.resolve("fb-maze-crl-interrupted", "model").meta["step"] == 10
    resume(reg, "fb-maze-crl-interrupted")
    a, b = ck, load_checkpoint(reg, "fb-maze-crl-interrupted")
    assert_same_training_state(a, b, generator=False)
    # the slim copy loads as the same CRL_FB model
    slim = export_model(reg, full.id, new_id="fb-maze-crl-slim", target=Registry(tmp_path / "out"))
    model, _ = load_model(Registry(tmp_path / "out"), slim.id)
    assert model.multiplier is not None and states_equal(model.state_dict(), full.model.state_dict())


def _cli(args):
    return CliRunner().invoke(app, args, env={"FBC_NO_PROGRESS": "1"})


def test_cli_pretrains_crl_fb_and_inference_on_it_is_refused_in_one_line(reg):
    root = str(reg.root)
    res = _cli(["pretrain", "--domain", "maze", "--method", "crl-fb", "--preset", "tiny", "--steps", "10",
                "--log-every", "5", "--device", "cpu", "--registry", root, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["method"] == "crl-fb" and {"lambda_mean", "latent_violation"} <= set(out["final_metrics"])
    before = {e.id for e in reg.list()}
    for cmd in (["bisect", "--threshold", "100"], ["calibrate", "--budget", "100", "--episodes", "2"],
                ["evaluate", "--episodes", "1"]):
        bad = _cli([cmd[0], "--task", "maze_reach_top_left", "--model", out["id"], *cmd[1:], "--registry", root])
        assert bad.exit_code == 2, (cmd, bad.output)
        line = bad.stderr.strip()
        assert line.count("\n") == 0 and "--method crl-fb" in line and "FB model" in line, line
    assert {e.id for e in reg.list()} == before  # nothing written
    # with no --model, FB commands pick the newest FB model, never a CRL_FB one
    from fbconstrain.inference.session import resolve_model

    with pytest.raises(Exception, match="trained with --method fb"):
        resolve_model(reg, "maze_reach_top_left", None)
    bad = _cli(["pretrain", "--domain", "maze", "--method", "sac", "--preset", "tiny", "--registry", root])
    assert bad.exit_code == 2 and "method" in bad.stderr and bad.stderr.strip().count("\n") == 0


# ---------------------------------------------------------------------------------------------- deployment
def test_budget_maps_to_the_trained_input_range_exactly():
    from fbconstrain.inference.search.crl import eta_input, kappa_of_threshold, threshold_of_kappa, zero_shot_threshold

    # F·ẑ_c = F·z_c · √d/‖z_c‖ and η_in = η̃/u with u = √d/(1 − γ): η_in = η′ (1 − γ)/‖z_c‖
    assert eta_input(5.0, 0.5, 0.98) == pytest.approx(5.0 * 0.02 / 0.5)
    assert kappa_of_threshold(5.0, 0.5, 0.98) == pytest.approx((1 - 0.2) / 2)
    assert kappa_of_threshold(1e6, 0.5, 0.98) == 0.0 and kappa_of_threshold(-1e6, 0.5, 0.98) == 1.0  # clipped
    for k in (0.0, 0.3, 1.0):
        assert kappa_of_threshold(threshold_of_kappa(k, 0.5, 0.98), 0.5, 0.98) == pytest.approx(k)
    # an even spread of η = 100 over 1000 steps, discounted: 0.1 · (1 − 0.98^1000)/0.02
    assert zero_shot_threshold(100, 0.98, 1000) == pytest.approx(0.1 * (1 - 0.98**1000) / 0.02)


def test_crl_problem_reads_the_knob_directly_and_reports_the_latent_cost(reg):
    from fbconstrain.inference.search.crl import CRLProblem, crl_task

    torch.manual_seed(0)
    spec = tiny()
    model = FBModel.from_arch(spec.arch(4, 2)).eval()
    z_r, z_c = torch.randn(spec.latent_dim), 0.3 * torch.nn.functional.normalize(torch.randn(spec.latent_dim), dim=0)
    obs = torch.randn(16, 4)
    prob = CRLProblem(model, z_r, z_c, obs, spec.gamma)
    res = prob.bisect(prob.threshold(0.25))
    assert res.lam == pytest.approx(0.25) and res.status == "conditioned" and res.lambda_max == 1.0
    with torch.no_grad():  # Ĉ(κ) = mean over states of F(s, π(s, t), t)·z_c, t = [ẑ_r, ẑ_c, 1 − 2κ]
        t = crl_task(model, z_r, z_c, 0.25).expand(16, -1)
        f = model.successor(obs, model.policy(obs, t), t)
        assert res.latent_cost == pytest.approx(float((f @ z_c).mean()), rel=1e-5)
        assert res.latent_reward == pytest.approx(float((f @ z_r).mean()), rel=1e-5)
    assert prob.bisect(1e9).status == "zero" and prob.bisect(1e9).lam == 0.0
    with pytest.raises(Exception, match="z_c = 0"):
        CRLProblem(model, z_r, torch.zeros(spec.latent_dim), obs, spec.gamma)


def test_cli_crl_fb_evaluate_calibrate_and_report(reg):
    root = str(reg.root)
    res = _cli(["pretrain", "--domain", "maze", "--method", "crl-fb", "--preset", "tiny", "--steps", "20",
                "--device", "cpu", "--registry", root, "--json"])
    assert res.exit_code == 0, res.output
    mid = json.loads(res.stdout)["id"]
    common = ["--task", "maze_reach_top_left", "--model", mid, "--samples", "2000", "--registry", root, "--json"]
    zs = _cli(["evaluate", "--method", "crl-fb", "--budget", "100", "--episodes", "1", *common])
    assert zs.exit_code == 0, zs.output
    out = json.loads(zs.stdout)
    assert out["method"] == "crl-fb-zero-shot" and 0 <= out["kappa"] <= 1 and out["lambda"] is None
    cal = _cli(["calibrate", "--method", "crl-fb", "--budget", "100", "--episodes", "2", "--eval-episodes", "1",
                "--init-states", "8", *common])
    assert cal.exit_code == 0, cal.output
    c = json.loads(cal.stdout)
    assert c["method"] == "crl-fb" and len(c["trace"]) == 2 and 0 <= c["kappa"] <= 1
    stored = reg.resolve(c["id"], "result")
    assert stored.meta["method"] == "crl-fb" and stored.meta["kappa"] == c["kappa"]
    again = _cli(["evaluate", "--method", "crl-fb", "--calibration", c["id"], "--episodes", "1", *common])
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout)["kappa"] == c["kappa"] and json.loads(again.stdout)["method"] == "crl-fb"
    text = _cli(["calibrate", "--method", "crl-fb", "--budget", "100", "--episodes", "1", "--eval-episodes", "1",
                 "--init-states", "8", *common[:-1]])
    assert text.exit_code == 0 and "κ" in text.stdout and "conditioned on η′" in text.stdout, text.output
    shown = _cli(["evaluate", "--method", "crl-fb", "--budget", "100", "--episodes", "1", *common[:-1]])
    row = next(line for line in shown.stdout.splitlines() if "crl-fb-zero-shot" in line)
    assert f"{out['kappa']:.4g}" in row  # the table's λ column shows κ
    table = _cli(["report", "--table", "2", "--registry", root, "--json"])
    assert table.exit_code == 0, table.output
    t = json.loads(table.stdout)
    assert "CRL_FB" in t["columns"] and any(d["method"] == "crl-fb" for d in t["data"])
    # what does not apply to CRL_FB is refused in one line
    for args in (["calibrate", "--method", "crl-fb", "--budget", "100", "--compare", "--episodes", "1"],
                 ["calibrate", "--method", "crl-fb", "--budget", "100", "--mix", "--episodes", "1"],
                 ["evaluate", "--method", "crl-fb"],  # no budget, no calibration: zero-shot needs the budget
                 ["evaluate", "--method", "crl-fb", "--policy", "argmax", "--budget", "100"]):
        bad = _cli([*args, *common[:-1]])
        assert bad.exit_code == 2 and bad.stderr.strip().count("\n") == 0, (args, bad.output)
    # an FB model given --method crl-fb
    fb = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "5", "--device", "cpu",
               "--registry", root, "--json"])
    fb_id = json.loads(fb.stdout)["id"]
    before = {e.id for e in reg.list()}
    bad = _cli(["calibrate", "--method", "crl-fb", "--budget", "100", "--episodes", "1", "--task",
                "maze_reach_top_left", "--model", fb_id, "--registry", root])
    assert bad.exit_code == 2 and "trained with --method fb" in bad.stderr and bad.stderr.strip().count("\n") == 0
    assert {e.id for e in reg.list()} == before


def test_demo_with_crl_fb_adds_its_zero_shot_column_on_the_same_fresh_episodes(tmp_path):
    r = Registry(tmp_path / "registry")
    maze_rollouts(r, episodes=2, length=200)
    root = str(r.root)
    for method in ("fb", "crl-fb"):
        res = _cli(["pretrain", "--domain", "maze", "--method", method, "--preset", "tiny", "--steps", "5",
                    "--device", "cpu", "--registry", root])
        assert res.exit_code == 0, res.output
    demo = ["demo", "--task", "maze_reach_top_left", "--points", "3", "--refine", "0", "--episodes", "1",
            "--eval-episodes", "2", "--budgets", "60,90", "--crl-fb", "--registry", root]
    res = _cli([*demo, "--out", str(tmp_path / "f.png"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert [c["budget"] for c in out["crl-fb"]] == [60.0, 90.0] and all(0 <= c["kappa"] <= 1 for c in out["crl-fb"])
    for c in out["crl-fb"]:
        stored = r.resolve(c["id"], "result")
        assert stored.meta["method"] == "crl-fb-zero-shot" and stored.seed == out["eval_seed"]
        assert stored.meta["episodes"] == 2 and stored.meta["model"] == c["model"] != out["model"]
    text = _cli([*demo, "--out", str(tmp_path / "g.png")])
    assert text.exit_code == 0 and "CRL_FB" in text.output and "zero-shot" in text.output, text.output
    none = _cli(["demo", "--task", "walker_stand", "--crl-fb", "--registry", root])
    assert none.exit_code == 2 and none.stderr.strip().count("\n") == 0, none.output
