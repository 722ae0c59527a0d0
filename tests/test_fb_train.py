"""FB training loop: loss goes down, checkpoints and metrics, exact resume, non-finite loss handling, specs."""

import json
import math

import numpy as np
import pytest
import torch

from fbconstrain.data.dataset import Transitions, load_dataset
from fbconstrain.errors import DataError, DomainMismatchError, SpecError, TrainingError
from fbconstrain.fb.checkpoint import export_model, load_checkpoint, load_model, read_metrics
from fbconstrain.fb.metrics import COLUMNS, metrics_paths
from fbconstrain.fb.spec import PretrainSpec, load_spec_file, make_spec, resolve_spec
from fbconstrain.fb.train import pretrain, resume, train
from fbconstrain.inference.model import LatentModel
from fbconstrain.registry import Registry

from _maze_data import maze_rollouts
from _checkpoints import assert_same_training_state, states_equal


@pytest.fixture(scope="module")
def reg(tmp_path_factory):
    r = Registry(tmp_path_factory.mktemp("fbreg"))
    maze_rollouts(r)
    return r


def tiny(**changes) -> PretrainSpec:
    return resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", **changes})


def _train_interrupted(reg, spec: PretrainSpec, model_id: str, at: int = 15) -> None:
    """Train ``spec`` as ``model_id`` and interrupt it (KeyboardInterrupt) once ``at`` steps are done."""

    def interrupt(done, total, info):
        if done >= at:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pretrain(reg, "maze", spec, model_id=model_id, progress=interrupt)


# ---------------------------------------------------------------------------------------------- specs
def test_paper_preset_is_table_3():
    s = resolve_spec("walker", preset="paper")
    assert (s.latent_dim, s.gamma, s.batch_size, s.lr, s.actor_lr, s.tau) == (50, 0.98, 512, 1e-4, 1e-4, 0.01)
    assert (s.policy_noise, s.noise_clip, s.steps) == (0.2, 0.3, 1_000_000)
    assert s.forward_hidden == (1024, 1024) and s.backward_hidden == (256, 256, 256)
    assert s.preprocessor_hidden == (1024, 1024) and s.ortho_coef == 1.0 and s.z_mix_ratio == 0.5
    m = resolve_spec("point_mass_maze", preset="paper")
    assert (m.latent_dim, m.gamma) == (100, 0.99)
    c = resolve_spec("point_mass_maze", preset="cpu")
    # d 50: d 100 degraded at batch 256; γ 0.98: the maze models came to rest closer to their goals than at 0.99
    assert (c.latent_dim, c.gamma) == (50, 0.98) and c.preset == "cpu"


def test_spec_precedence_and_validation(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('[pretrain]\nbatch_size = 64\nforward_hidden = [48, 48]\nlr = 0.003\n')
    s = resolve_spec("walker", preset="tiny", spec_file=f, overrides={"lr": 0.01, "steps": None})
    assert s.batch_size == 64 and s.forward_hidden == (48, 48) and s.lr == 0.01 and s.steps == 200
    assert resolve_spec("walker", preset="tiny", overrides={"actor_hidden": "64,32"}).actor_hidden == (64, 32)
    j = tmp_path / "run.json"
    j.write_text(json.dumps({"preset": "tiny", "latent_dim": 4}))
    assert resolve_spec("walker", spec_file=j).latent_dim == 4 and load_spec_file(j)["preset"] == "tiny"
    bad = tmp_path / "typo.toml"
    bad.write_text("batch_sise = 64\n")
    with pytest.raises(SpecError, match="batch_sise: unknown field"):
        resolve_spec("walker", preset="tiny", spec_file=bad)
    for field, value in [("steps", 0), ("batch_size", -1), ("batch_size", 1), ("gamma", 1.0), ("lr", 0),
                         ("forward_hidden", "0,4"), ("z_mix_ratio", 1.5)]:
        with pytest.raises(SpecError, match=field):
            resolve_spec("walker", preset="tiny", overrides={field: value})
    with pytest.raises(SpecError, match="unknown preset"):
        resolve_spec("walker", preset="huge")
    assert make_spec(s.record()) == s  # the stored record round-trips
    for value in (float("nan"), float("inf")):
        with pytest.raises(SpecError, match="lr: Input should be a finite number"):
            resolve_spec("walker", preset="tiny", overrides={"lr": value})


def test_spec_fields_are_grouped_and_the_shipped_flat_record_loads():
    from pathlib import Path

    from fbconstrain.fb.spec import GROUPS, field_group, fields_by_group, stored_values

    groups = fields_by_group()
    assert list(groups) == list(GROUPS) and all(groups.values())
    assert sorted(n for names in groups.values() for n in names) == sorted(set(PretrainSpec.model_fields) - {"preset"})
    assert field_group("latent_dim") == "architecture" and field_group("preset") is None
    # the record stays flat, so the shipped v5 checkpoint's spec (written before the groups) loads unchanged
    shipped = Registry(Path(__file__).resolve().parents[1] / "checkpoints").resolve("fb-maze-cpu-v5", "model")
    spec = make_spec(stored_values(shipped.spec))
    # fields added since take their defaults or (stored_values) the values files before them were trained with
    added = {k: v for k, v in spec.record().items() if k not in shipped.spec}
    assert spec.record() == {**shipped.spec, **added} and added == {
        "method": "fb", "lambda_lr": 1e-4, "lambda_cap": 100.0, "cost_z": "mixture", "cost_z_share": 0.5,
        "conservative": "off", "conservative_samples": 12, "conservative_ood_share": 0.5,
        "conservative_target": 50.0, "conservative_alpha": None}
    assert (spec.preset, spec.latent_dim, spec.gamma) == ("cpu", 50, 0.98)
    assert spec.arch(4, 2) == shipped.meta["arch"]  # and its architecture is what the spec builds


def test_the_arch_dict_is_built_in_one_place():
    from fbconstrain.fb.model import HEADS, FBModel, model_arch
    from fbconstrain.fb.networks import fourier_frequencies

    spec = tiny(fourier_features=3, fourier_in="backward")
    w = fourier_frequencies(4, 3, spec.fourier_scale, spec.seed)
    arch = spec.arch(4, 2, obs_shift=[0.0] * 4, obs_scale=[1.0] * 4, obs_fourier=w)
    assert arch["heads"] == HEADS and arch["fourier_in"] == "backward" and arch["d"] == spec.latent_dim
    assert FBModel.from_arch(arch).arch == arch == model_arch(**arch)
    assert "fourier_in" not in spec.arch(4, 2) and "obs_shift" not in spec.arch(4, 2)


# ---------------------------------------------------------------------------------------------- training
def test_tiny_fb_lowers_its_loss_and_checkpoints_metrics(reg):
    res = pretrain(reg, "maze", tiny(steps=200, log_every=50, save_every=100, seed=1))
    rows = res.metrics
    assert [r["step"] for r in rows] == [50, 100, 150, 200]
    first, last = rows[0], rows[-1]
    assert last["fb_loss"] < first["fb_loss"] and last["actor_loss"] < first["actor_loss"]
    assert last["ortho_loss"] < first["ortho_loss"]
    assert all(math.isfinite(v) for r in rows for v in r.values())
    # checkpoint: header, weights, metrics table, side files
    model, entry = load_model(reg, res.id)
    assert isinstance(model, LatentModel) and not model.training and entry.kind == "model"
    assert entry.meta["step"] == 200 and entry.meta["finished"] and entry.inputs == [res.dataset]
    assert entry.domain == "point_mass_maze" and entry.spec["preset"] == "tiny" and entry.seed == 1
    assert (entry.meta["obs_dim"], entry.meta["act_dim"], entry.meta["d"]) == (4, 2, 8)
    for k, v in res.model.state_dict().items():
        assert torch.equal(model.state_dict()[k], v)
    cols, table = read_metrics(reg, res.id)
    assert cols == COLUMNS and table.shape == (4, len(COLUMNS))
    csv_path, jsonl_path = metrics_paths(reg, res.id)
    lines = csv_path.read_text().splitlines()
    assert lines[0].split(",") == COLUMNS and len(lines) == 5
    recs = [json.loads(x) for x in jsonl_path.read_text().splitlines()]
    assert recs[-1]["step"] == 200 and recs[-1]["fb_loss"] == pytest.approx(last["fb_loss"], rel=1e-6)
    with torch.no_grad():
        obs = torch.zeros(3, 4)
        z = model.project(torch.ones(8))
        assert model.policy(obs, z).shape == (3, 2)
        assert torch.allclose(model.backward(obs).norm(dim=1), torch.full((3,), math.sqrt(8)), rtol=1e-5)
    reg.rm(res.id)
    assert not csv_path.exists() and not jsonl_path.exists()


def test_interrupted_then_resumed_run_ends_with_exactly_the_same_weights(reg):
    spec = tiny(steps=30, log_every=5, save_every=10, seed=3)
    full = pretrain(reg, "maze", spec)
    _train_interrupted(reg, spec, "fb-maze-interrupted")
    assert reg.resolve("fb-maze-interrupted", "model").meta["step"] == 10
    resumed = resume(reg, "fb-maze-interrupted")
    assert resumed.start_step == 10 and resumed.steps == 30
    a, b = load_checkpoint(reg, full.id), load_checkpoint(reg, "fb-maze-interrupted")
    assert_same_training_state(a, b)
    assert [r[0] for r in b.metrics_rows] == [5, 10, 15, 20, 25, 30]
    # already finished: resuming needs more steps; other fields may not change
    with pytest.raises(SpecError, match="already trained 30 of 30"):
        resume(reg, "fb-maze-interrupted")
    with pytest.raises(SpecError, match="cannot change lr"):
        resume(reg, "fb-maze-interrupted", overrides={"lr": 0.5, "steps": 40})
    longer = resume(reg, "fb-maze-interrupted", overrides={"steps": 35})
    assert longer.steps == 35 and reg.resolve("fb-maze-interrupted", "model").meta["step"] == 35
    # one engine call checks the domain the caller expects, before reading the checkpoint
    with pytest.raises(DomainMismatchError, match="of domain point_mass_maze, not walker"):
        resume(reg, "fb-maze-interrupted", domain="walker", overrides={"steps": 40})
    assert resume(reg, "fb-maze-interrupted", domain="maze", overrides={"steps": 36}).steps == 36


def test_non_finite_loss_names_the_step_and_keeps_last_good_checkpoint(reg):
    ds = load_dataset(reg, reg.list("dataset")[0].id)
    good = ds.transitions()
    first = train(good, tiny(steps=10, log_every=5, save_every=5, seed=4), domain="point_mass_maze",
                  registry=reg, dataset_id=ds.id, model_id="fb-maze-nan")
    assert first.steps == 10
    before = reg.resolve("fb-maze-nan", "model").path.read_bytes()
    # Badly scaled data (finite, 1e25 in 3% of rows) blows the measure loss up to inf when first sampled.
    bad_obs = good.obs.copy()
    rows = np.random.default_rng(0).choice(len(good), size=len(good) * 3 // 100, replace=False)
    bad_obs[rows] = 1e25
    bad = Transitions(bad_obs, good.action, good.next_obs, good.discount, good.next_physics)
    ck = load_checkpoint(reg, "fb-maze-nan")
    with pytest.raises(TrainingError) as err:
        train(bad, tiny(steps=200, log_every=1, save_every=2, seed=4), domain="point_mass_maze", registry=reg,
              dataset_id=ds.id, model_id="fb-maze-nan", checkpoint=ck)
    msg = str(err.value)
    assert "non-finite loss at step" in msg and "\n" not in msg
    step = int(msg.split("at step ")[1].split()[0])
    kept = reg.resolve("fb-maze-nan", "model")
    expect = max(10, (step - 1) // 2 * 2)  # last even step before the bad one (or the resume point)
    assert 10 < step <= 200 and kept.meta["step"] == expect and f"at step {expect}" in msg
    model, _ = load_model(reg, "fb-maze-nan")
    assert all(torch.isfinite(p).all() for p in model.state_dict().values())
    if expect == 10:
        assert kept.path.read_bytes() == before


def test_non_finite_data_is_refused(reg):
    ds = load_dataset(reg, reg.list("dataset")[0].id)
    t = ds.transitions()
    obs = t.obs.copy()
    obs[7, 1] = np.inf
    with pytest.raises(DataError, match="non-finite values in obs .first at transition 7"):
        train(Transitions(obs, t.action, t.next_obs, t.discount, t.next_physics), tiny(), domain="point_mass_maze")


def test_checkpoint_keeps_a_data_sample_and_exports_slim(reg, tmp_path):
    import h5py

    from fbconstrain.errors import RegistryError
    from fbconstrain.inference.samples import SAMPLE_GROUP

    res = pretrain(reg, "maze", tiny(steps=5, log_every=5, sample_rows=300))
    with h5py.File(reg.resolve(res.id, "model").path, "r") as f:
        assert f[SAMPLE_GROUP]["next_obs"].shape == (300, 4) and f[SAMPLE_GROUP]["next_physics"].shape == (300, 4)
    release = Registry(tmp_path / "release")
    slim = export_model(reg, res.id, new_id=res.id, target=release)
    assert slim.meta["slim"] and slim.meta["exported_from"] == res.id and slim.inputs == [res.dataset]
    assert slim.size_bytes < reg.resolve(res.id, "model").size_bytes
    model, _ = load_model(release, res.id)
    for k, v in res.model.state_dict().items():
        assert torch.equal(model.state_dict()[k], v)
    with pytest.raises(RegistryError, match="cannot resume"):
        load_checkpoint(release, res.id)


def test_slim_copy_thins_the_sample_to_the_same_seeded_rows_of_every_array(reg, tmp_path):
    import h5py
    from typer.testing import CliRunner

    from fbconstrain.cli.app import app
    from fbconstrain.inference.samples import SAMPLE_GROUP

    res = pretrain(reg, "maze", tiny(steps=5, log_every=5, sample_rows=300))
    base = ["registry", "cp", res.id, "fb-thin", "--to", str(tmp_path / "release"), "--registry", str(reg.root)]
    runner = CliRunner()
    refused = runner.invoke(app, base + ["--sample-rows", "40"])  # without --slim: one line, exit 2, nothing written
    assert refused.exit_code == 2 and "needs --slim" in refused.output and not (tmp_path / "release").exists()
    ok = runner.invoke(app, base + ["--slim", "--sample-rows", "40"])
    assert ok.exit_code == 0, ok.output
    with h5py.File(reg.resolve(res.id, "model").path, "r") as f:
        full = {k: f[SAMPLE_GROUP][k][()] for k in ("next_obs", "action", "next_physics")}
    thin_entry = Registry(tmp_path / "release").resolve("fb-thin", "model")
    assert thin_entry.meta["sample_rows"] == 40
    with h5py.File(thin_entry.path, "r") as f:
        thin = {k: f[SAMPLE_GROUP][k][()] for k in full}
    # every thinned row is a stored row, the same row in the three arrays, in stored order, no repeats
    rows = [int(np.flatnonzero((full["next_physics"] == r).all(axis=1))[0]) for r in thin["next_physics"]]
    assert len(set(rows)) == 40 and rows == sorted(rows)
    for k in full:
        np.testing.assert_array_equal(thin[k], full[k][rows])


# ---------------------------------------------------------------------------------------------- averaged weights
def test_averaged_weights_follow_the_polyak_rule_and_start_from_the_online_ones():
    from fbconstrain.fb.agent import FBAgent
    from fbconstrain.fb.model import FBModel

    spec = tiny(ema_tau=0.25, seed=1)
    torch.manual_seed(0)
    agent = FBAgent(FBModel.from_arch(spec.arch(4, 2)), spec)
    assert all(torch.equal(a, b) for a, b in zip(agent.ema.parameters(), agent.model.parameters()))
    before = [p.detach().clone() for p in agent.ema.parameters()]
    g = torch.Generator().manual_seed(0)
    n = spec.batch_size
    batch = type("B", (), {})()
    batch.obs, batch.action = torch.randn(n, 4, generator=g), torch.rand(n, 2, generator=g) * 2 - 1
    batch.next_obs, batch.discount = torch.randn(n, 4, generator=g), torch.ones(n)
    agent.update(batch)
    for old, new, online in zip(before, agent.ema.parameters(), agent.model.parameters()):
        assert torch.allclose(new, 0.75 * old + 0.25 * online.detach(), atol=1e-6)
    assert not all(torch.equal(a, b) for a, b in zip(agent.ema.parameters(), agent.model.parameters()))
    assert FBAgent(FBModel.from_arch(spec.arch(4, 2)), tiny()).ema is None  # off by default (paper)


def test_averaged_weights_resume_exactly_and_are_what_inference_loads(reg, tmp_path):
    from fbconstrain.errors import RegistryError

    spec = tiny(steps=30, log_every=5, save_every=10, seed=5, ema_tau=0.1)
    full = pretrain(reg, "maze", spec)
    _train_interrupted(reg, spec, "fb-maze-ema-interrupted")
    resume(reg, "fb-maze-ema-interrupted")
    a, b = load_checkpoint(reg, full.id), load_checkpoint(reg, "fb-maze-ema-interrupted")
    assert states_equal(a.state["ema"], b.state["ema"]) and states_equal(a.state["model"], b.state["model"])
    inference, _ = load_model(reg, full.id)  # auto: the averaged copy
    online, _ = load_model(reg, full.id, weights="online")
    assert states_equal(inference.state_dict(), a.state["ema"]) and states_equal(online.state_dict(), a.state["model"])
    assert not states_equal(a.state["ema"], a.state["model"])
    slim = export_model(reg, full.id, new_id=full.id, target=Registry(tmp_path / "release"))
    shipped, _ = load_model(Registry(slim.path.parent.parent), full.id)
    assert states_equal(shipped.state_dict(), a.state["ema"])
    # A run without an average can start one on resume (from its current weights); nothing else changes.
    plain = pretrain(reg, "maze", tiny(steps=10, save_every=10, seed=6))
    with pytest.raises(RegistryError, match="no averaged"):
        load_model(reg, plain.id, weights="ema")
    resume(reg, plain.id, overrides={"steps": 12, "ema_tau": 0.5})
    ck = load_checkpoint(reg, plain.id)
    assert ck.state["ema"] is not None and ck.entry.spec["ema_tau"] == 0.5


def test_lr_decay_is_a_cosine_over_the_last_share_of_steps():
    from fbconstrain.fb.agent import lr_scale

    assert [lr_scale(s, 100, 0.0) for s in (0, 50, 99)] == [1.0, 1.0, 1.0]  # Table 3: constant
    assert lr_scale(69, 100, 0.3) == 1.0 and lr_scale(70, 100, 0.3) == 1.0
    assert lr_scale(85, 100, 0.3) == pytest.approx(0.5)  # half-way through the 30-step cosine
    assert lr_scale(80, 100, 0.3) == pytest.approx(0.5 * (1 + math.cos(math.pi / 3)))  # 0.75
    assert lr_scale(100, 100, 0.3) == pytest.approx(0.0) and lr_scale(0, 100, 1.0) == 1.0


def test_lr_decay_sets_the_optimiser_rates_and_resumes_exactly(reg):
    spec = tiny(steps=30, log_every=5, save_every=10, seed=7, lr_decay=0.5)
    full = pretrain(reg, "maze", spec)
    lrs = [g["lr"] for g in full.agent.optimizer.param_groups]  # the rate of the last update, step 29 of 30
    last = 0.5 * (1 + math.cos(math.pi * 14 / 15))
    assert lrs == pytest.approx([spec.lr * last, spec.actor_lr * last])
    _train_interrupted(reg, spec, "fb-maze-decay-interrupted", at=20)
    resume(reg, "fb-maze-decay-interrupted")
    a, b = load_checkpoint(reg, full.id), load_checkpoint(reg, "fb-maze-decay-interrupted")
    assert states_equal(a.state["model"], b.state["model"])
    constant = pretrain(reg, "maze", tiny(steps=30, log_every=5, save_every=10, seed=7))
    assert not states_equal(load_checkpoint(reg, constant.id).state["model"], a.state["model"])
    with pytest.raises(SpecError, match="lr_decay"):
        tiny(lr_decay=1.5)


def _resume_and_slim_copy_keep(reg, tmp_path, spec: PretrainSpec, model_id: str, arch_key: str, obs) -> None:
    """An interrupted-then-resumed run of ``spec`` ends with ``model_id``'s weights and ``arch[arch_key]``, and a
    slim copy of ``model_id`` gives the same B."""
    copy_id = f"{model_id}-interrupted"
    _train_interrupted(reg, spec, copy_id, at=10)
    resume(reg, copy_id)
    a, b = load_checkpoint(reg, model_id), load_checkpoint(reg, copy_id)
    assert states_equal(a.state["model"], b.state["model"]) and b.arch[arch_key] == a.arch[arch_key]
    slim = export_model(reg, model_id, new_id=model_id, target=Registry(tmp_path / "release"))
    shipped, _ = load_model(Registry(slim.path.parent.parent), model_id)
    model, _ = load_model(reg, model_id)
    with torch.no_grad():
        assert torch.equal(shipped.backward(obs), model.backward(obs))


def test_obs_norm_stores_the_dataset_statistics_and_inference_applies_them(reg, tmp_path):
    from fbconstrain.fb.model import FBModel

    ds = load_dataset(reg, reg.list("dataset")[0].id).transitions()
    spec = tiny(steps=20, log_every=5, save_every=10, seed=8, obs_norm=True)
    full = pretrain(reg, "maze", spec)
    arch = reg.resolve(full.id, "model").meta["arch"]
    assert arch["obs_shift"] == pytest.approx(ds.obs.mean(0).tolist(), abs=1e-6)
    assert arch["obs_scale"] == pytest.approx(ds.obs.std(0).tolist(), rel=1e-4)
    model, _ = load_model(reg, full.id)
    # The same weights without the statistics, fed standardised observations, give the same B and actions.
    plain = FBModel.from_arch({k: v for k, v in arch.items() if k not in ("obs_shift", "obs_scale")})
    plain.load_state_dict(model.state_dict())
    obs = torch.as_tensor(ds.next_obs[:16])
    std_obs = (obs - torch.tensor(arch["obs_shift"])) / torch.tensor(arch["obs_scale"])
    z = model.project(torch.randn(16, model.d))
    with torch.no_grad():
        assert torch.allclose(model.backward(obs), plain.backward(std_obs), atol=1e-5)
        assert torch.allclose(model.policy(obs, z), plain.policy(std_obs, z), atol=1e-5)
        assert not torch.allclose(model.backward(obs), plain.backward(obs), atol=1e-3)
    # Resume continues exactly (the statistics come from the checkpoint), and a slim copy keeps them.
    _resume_and_slim_copy_keep(reg, tmp_path, spec, full.id, "obs_scale", obs)
    with pytest.raises(ValueError, match="positive"):
        FBModel.from_arch({**arch, "obs_scale": [0.0] * 4})


def test_fourier_encoder_appends_exact_sin_cos_features():
    from fbconstrain.fb.networks import ObsEncoder, fourier_frequencies

    w = [[1.0, 0.0, 2.0], [0.0, 0.5, -1.0]]
    enc = ObsEncoder(2, fourier=w)
    x = torch.tensor([[0.25, 0.5], [0.1, -0.2]])
    phase = 2 * math.pi * x @ torch.tensor(w)
    assert enc.out_dim == 8
    assert torch.allclose(enc(x), torch.cat([x, torch.sin(phase), torch.cos(phase)], -1), atol=1e-6)
    # hand value: s = (0.25, 0.5), first frequency (1, 0): phase π/2 → sin 1, cos 0
    assert enc(x)[0, 2].item() == pytest.approx(1.0) and enc(x)[0, 5].item() == pytest.approx(0.0, abs=1e-6)
    normed = ObsEncoder(2, shift=[0.25, 0.5], scale=[2.0, 2.0], fourier=w)
    assert torch.allclose(normed(x[:1]), torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0]]), atol=1e-6)
    assert ObsEncoder(2).out_dim == 2 and not list(ObsEncoder(2, fourier=w).state_dict())  # kept in arch
    for bad in ([[1.0, 2.0]], [[float("nan")], [1.0]], [[], []]):
        with pytest.raises(ValueError, match="obs_fourier"):
            ObsEncoder(2, fourier=bad)
    a, b = fourier_frequencies(4, 512, 10.0, seed=3), fourier_frequencies(4, 512, 10.0, seed=3)
    assert a == b and a != fourier_frequencies(4, 512, 10.0, seed=4)
    assert np.std(a) == pytest.approx(10.0, rel=0.05) and np.shape(a) == (4, 512)


def test_fourier_features_are_drawn_once_per_run_and_kept_by_resume_and_slim_copies(reg, tmp_path):
    from fbconstrain.fb.networks import fourier_frequencies

    spec = tiny(steps=20, log_every=5, save_every=10, seed=9, fourier_features=6, fourier_scale=5.0)
    full = pretrain(reg, "maze", spec)
    arch = reg.resolve(full.id, "model").meta["arch"]
    assert arch["obs_fourier"] == fourier_frequencies(4, 6, 5.0, seed=9)
    model, _ = load_model(reg, full.id)
    assert model.backward_net.mlp.layers[0].in_features == 4 + 12
    obs = torch.as_tensor(load_dataset(reg, reg.list("dataset")[0].id).transitions().next_obs[:8])
    _resume_and_slim_copy_keep(reg, tmp_path, spec, full.id, "obs_fourier", obs)
    with pytest.raises(SpecError, match="fourier_features"):
        tiny(fourier_features=-1)


def test_fourier_features_in_b_alone():
    from fbconstrain.fb.model import FBModel
    from fbconstrain.fb.networks import fourier_frequencies

    w = fourier_frequencies(4, 3, 2.0, seed=0)
    arch = dict(obs_dim=4, act_dim=2, d=4, preprocessor_hidden=(8,), embed_dim=8, forward_hidden=(8,),
                backward_hidden=(8,), actor_hidden=(8,))
    only_b = FBModel(**arch, obs_fourier=w, fourier_in="backward")
    assert only_b.backward_net.mlp.layers[0].in_features == 4 + 6
    assert only_b.actor.embed_s.layers[0].in_features == 4 and only_b.forward_net.embed_sa.layers[0].in_features == 6
    rebuilt = FBModel.from_arch(only_b.arch)  # what a checkpoint stores rebuilds the same layout
    assert rebuilt.arch == only_b.arch and rebuilt.backward_net.obs_in.out_dim == 10
    assert FBModel(**arch, obs_fourier=w).actor.embed_s.layers[0].in_features == 10  # default: every network
    with pytest.raises(ValueError, match="fourier_in"):
        FBModel(**arch, obs_fourier=w, fourier_in="actor")
