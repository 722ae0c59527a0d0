"""Conservative FB (Jeen et al. 2024; issue 33): the penalties against the reference formulas, α's Lagrange step,
the spec, the checkpoint, exact resume and the CLI."""

import json

import pytest
import torch
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.errors import SpecError
from fbconstrain.fb import losses as L
from fbconstrain.fb.agent import CONSERVATIVE_METRICS, DeviceData, FBAgent
from fbconstrain.fb.checkpoint import load_checkpoint, read_metrics
from fbconstrain.fb.model import FBModel
from fbconstrain.fb.spec import make_spec, resolve_spec
from fbconstrain.fb.train import pretrain, resume
from fbconstrain.registry import Registry

from _checkpoints import assert_same_training_state, states_equal
from _maze_data import maze_rollouts


@pytest.fixture(scope="module")
def reg(tmp_path_factory):
    r = Registry(tmp_path_factory.mktemp("cfbreg"))
    maze_rollouts(r, episodes=2, length=200)
    return r


def tiny(**changes):
    return resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", **changes})


def _reference_penalty(kind, f_samples, f_data, z, b):
    """The reference's formulas written out per head and row: logsumexp over the action samples, minus the data."""
    k_heads, s, n, _ = f_samples.shape
    total = 0.0
    for k in range(k_heads):
        if kind == "vc":
            lse = [torch.log(sum(torch.exp(f_samples[k, j, i] @ z[i]) for j in range(s))) for i in range(n)]
            total += sum(lse) / n - sum(f_data[k, i] @ z[i] for i in range(n)) / n
        else:
            lse = [torch.log(sum(torch.exp(f_samples[k, j, i] @ b[t]) for j in range(s)))
                   for i in range(n) for t in range(n)]
            total += sum(lse) / n**2 - sum(f_data[k, i] @ b[t] for i in range(n) for t in range(n)) / n**2
    return total


@pytest.mark.parametrize("kind", ["vc", "mc"])
def test_penalty_equals_the_reference_formula_on_hand_made_tensors(kind):
    g = torch.Generator().manual_seed(0)
    f_samples = torch.randn(2, 5, 3, 4, generator=g, dtype=torch.float64)
    f_data = torch.randn(2, 3, 4, generator=g, dtype=torch.float64)
    z, b = torch.randn(3, 4, generator=g, dtype=torch.float64), torch.randn(3, 4, generator=g, dtype=torch.float64)
    got = L.conservative_penalty(kind, f_samples, f_data, z, b)
    assert float(got) == pytest.approx(float(_reference_penalty(kind, f_samples, f_data, z, b)), rel=1e-12)
    # when every sample is the data action, the penalty is log S per head: the logsumexp of S equal values
    same = f_data[:, None].expand(2, 5, 3, 4)
    assert float(L.conservative_penalty(kind, same, f_data, z, b)) == pytest.approx(2 * torch.log(torch.tensor(5.0)).item())
    with pytest.raises(ValueError, match="unknown conservative penalty"):
        L.conservative_penalty("xx", f_samples, f_data, z, b)


def test_the_samples_split_as_the_reference_and_the_spec_refuses_other_splits():
    assert tiny(conservative="vc").conservative_split() == (6, 2)  # 12 × 0.5: 6 uniform, 2 × (π(s), π(s'), data)
    assert tiny(conservative="mc", conservative_samples=16, conservative_ood_share=0.25).conservative_split() == (4, 4)
    assert tiny(conservative="vc", conservative_ood_share=1.0).conservative_split() == (12, 0)
    for bad in ({"conservative_samples": 10}, {"conservative_ood_share": 0.3}):
        with pytest.raises(SpecError, match="three equal actor groups"):
            tiny(conservative="vc", **bad)
    with pytest.raises(SpecError, match="conservative_target"):  # τ ≤ 0 would raise α for ever
        tiny(conservative="vc", conservative_target=0)
    with pytest.raises(SpecError, match="conservative applies to method fb only"):
        tiny(conservative="vc", method="crl-fb")
    s = tiny(conservative="mc", conservative_alpha=0.5)
    assert make_spec(s.record()) == s  # the stored record round-trips


def _agent(**changes):
    spec = tiny(**changes)
    torch.manual_seed(0)
    return FBAgent(FBModel.from_arch(spec.arch(4, 2)), spec), spec


def _data(n=64):
    g = torch.Generator().manual_seed(1)
    return DeviceData(torch.randn(n, 4, generator=g), torch.rand(n, 2, generator=g) * 2 - 1,
                      torch.randn(n, 4, generator=g), torch.ones(n), torch.device("cpu"))


def test_alpha_takes_the_reference_lagrange_step_before_weighting_the_penalty():
    """log α starts at 0 (α = 1); one Adam step on −½α(P − τ) moves it by −lr·sign(P − τ) on the first step."""
    for target, sign in ((1e6, +1), (1e-3, -1)):  # a penalty far below / above τ: α falls / rises
        agent, spec = _agent(conservative="vc", conservative_target=target, batch_size=32)
        metrics = agent.step(_data())
        penalty, alpha = metrics[-2:].tolist()
        assert agent.metric_names[-2:] == CONSERVATIVE_METRICS
        expected = float(torch.exp(torch.tensor(-sign * spec.lr)))  # Adam's first step is lr·sign(grad)
        assert alpha == pytest.approx(expected, rel=1e-6) and penalty == penalty  # finite
    fixed, _ = _agent(conservative="mc", conservative_alpha=0.25, batch_size=32)
    assert fixed.step(_data())[-1].item() == 0.25 and float(fixed.log_alpha.detach()) == 0.0  # fixed α: no tuning


def test_the_penalty_only_adds_to_fb_and_off_keeps_fbs_stream():
    """Off, the agent draws and trains exactly as before the option existed; on, the update differs."""
    plain, _ = _agent(batch_size=32)
    off, _ = _agent(conservative="off", batch_size=32)
    on, _ = _agent(conservative="vc", batch_size=32, conservative_alpha=1.0)
    data = _data()
    for a in (plain, off, on):
        torch.manual_seed(3)
        a.step(data)
    assert states_equal(plain.model.state_dict(), off.model.state_dict())
    assert not states_equal(plain.model.state_dict(), on.model.state_dict())
    assert torch.equal(plain.generator.get_state(), off.generator.get_state())


@pytest.mark.parametrize("kind", ["vc", "mc"])
def test_conservative_run_checkpoints_alpha_and_resumes_exactly(reg, kind):
    spec = tiny(steps=20, log_every=5, save_every=10, seed=2, conservative=kind)
    full = pretrain(reg, "maze", spec, model_id=f"fb-maze-{kind}-full")
    cols, table = read_metrics(reg, full.id)
    assert {"conservative_penalty", "alpha"} <= set(cols) and table.shape[0] == 4
    ck = load_checkpoint(reg, full.id)
    assert ck.state["conservative"] is not None and ck.entry.spec["conservative"] == kind
    assert float(ck.state["conservative"]["log_alpha"]) != 0.0  # α was tuned

    def interrupt(done, total, info):
        if done >= 12:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pretrain(reg, "maze", spec, model_id=f"fb-maze-{kind}-cut", progress=interrupt)
    resume(reg, f"fb-maze-{kind}-cut")
    other = load_checkpoint(reg, f"fb-maze-{kind}-cut")
    assert_same_training_state(ck, other, generator=False)
    assert torch.equal(ck.state["conservative"]["log_alpha"], other.state["conservative"]["log_alpha"])
    assert states_equal(ck.state["conservative"]["optimizer"]["state"][0],
                        other.state["conservative"]["optimizer"]["state"][0])


def test_cli_trains_conservative_fb_and_refuses_it_for_crl_fb_in_one_line(reg):
    root = str(reg.root)
    runner = CliRunner()
    res = runner.invoke(app, ["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "6", "--log-every", "3",
                              "--conservative", "mc", "--device", "cpu", "--registry", root, "--json"],
                        env={"FBC_NO_PROGRESS": "1"})
    assert res.exit_code == 0, res.output
    assert {"conservative_penalty", "alpha"} <= set(json.loads(res.stdout)["final_metrics"])
    bad = runner.invoke(app, ["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "6", "--method", "crl-fb",
                              "--conservative", "vc", "--registry", root], env={"FBC_NO_PROGRESS": "1"})
    assert bad.exit_code == 2 and bad.output.strip().count("\n") == 0
    assert "conservative applies to method fb only" in bad.output
