"""`fbc pretrain`: JSON contract, resume through the CLI, bad inputs → one line, exit 2, nothing written."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.data.dataset import create_dataset
from fbconstrain.envs import get_domain
from fbconstrain.registry import Registry

from _maze_data import maze_rollouts


def _cli(args):
    return CliRunner().invoke(app, args, env={"FBC_NO_PROGRESS": "1"})


def _maze_dataset(reg: Registry, episodes: int = 2, length: int = 200) -> str:
    """A small real maze dataset from random actions held for 1–20 steps."""
    return maze_rollouts(reg, episodes=episodes, length=length)


def _walker_dataset(reg: Registry) -> str:
    """A walker-shaped dataset (content irrelevant: it only has to be of another domain)."""
    spec = get_domain("walker")
    rng = np.random.default_rng(1)
    with create_dataset(reg, "walker", episode_length=5, spec={}, seed=0, meta={}) as (ds_id, w, _):
        w.append(rng.normal(size=(6, spec.obs_dim)).astype(np.float32), rng.uniform(-1, 1, (6, spec.act_dim)).astype(
            np.float32), rng.normal(size=(6, spec.state_dim)), np.ones(6, np.float32))
    return ds_id


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("clireg")
    reg = Registry(path)
    _maze_dataset(reg)
    _walker_dataset(reg)
    return str(path)


def test_pretrain_json_then_resume(root):
    res = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "20", "--log-every", "5",
                "--save-every", "10", "--seed", "2", "--device", "cpu", "--registry", root, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert res.stdout.strip().count("\n") == 0
    assert out["id"].startswith("fb-maze-") and out["steps"] == 20 and out["seconds"] > 0
    assert out["dataset"].startswith("ds-maze-") and out["preset"] == "tiny"
    assert {"fb_loss", "fb_offdiag", "fb_diag", "ortho_loss", "actor_loss", "q_mean"} <= set(out["final_metrics"])
    entry = Registry(root).resolve(out["id"], "model")
    assert entry.spec["steps"] == 20 and entry.spec["seed"] == 2 and entry.inputs == [out["dataset"]]

    more = _cli(["pretrain", "--resume", out["id"], "--steps", "30", "--registry", root, "--json"])
    assert more.exit_code == 0, more.output
    again = json.loads(more.stdout)
    assert again["id"] == out["id"] and again["start_step"] == 20 and again["steps"] == 30
    other = _cli(["pretrain", "--resume", out["id"], "--domain", "walker", "--steps", "40", "--registry", root])
    assert other.exit_code == 2 and other.stderr.strip().count("\n") == 0 and "not walker" in other.stderr
    assert Registry(root).resolve(out["id"], "model").meta["step"] == 30  # nothing trained

    text = _cli(["pretrain", "--dataset", out["dataset"], "--preset", "tiny", "--steps", "5", "--registry", root])
    assert text.exit_code == 0, text.output
    assert "model fb-maze-" in text.stdout and "final metrics" in text.stdout


def test_spec_file_is_used(root, tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('preset = "tiny"\nsteps = 6\nlatent_dim = 4\nlog_every = 3\n')
    res = _cli(["pretrain", "--domain", "maze", "--spec", str(f), "--layer-norm", "--registry", root, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    entry = Registry(root).resolve(out["id"], "model")
    assert out["steps"] == 6 and entry.spec["latent_dim"] == 4 and entry.meta["d"] == 4
    assert entry.spec["layer_norm"] and entry.meta["arch"]["layer_norm"]


def test_obs_norm_and_lr_decay_flags_reach_the_spec(root):
    res = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "6", "--obs-norm", "--lr-decay",
                "0.5", "--registry", root, "--json"])
    assert res.exit_code == 0, res.output
    entry = Registry(root).resolve(json.loads(res.stdout)["id"], "model")
    assert entry.spec["obs_norm"] and entry.spec["lr_decay"] == 0.5
    assert len(entry.meta["arch"]["obs_shift"]) == 4 and min(entry.meta["arch"]["obs_scale"]) > 0
    bad = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--lr-decay", "-0.1", "--registry", root])
    assert bad.exit_code == 2 and "--lr-decay" in bad.output and "Traceback" not in bad.output


def test_fourier_flags_reach_the_spec_and_the_arch(root):
    res = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "6", "--fourier-features", "5",
                "--fourier-scale", "3", "--registry", root, "--json"])
    assert res.exit_code == 0, res.output
    entry = Registry(root).resolve(json.loads(res.stdout)["id"], "model")
    assert entry.spec["fourier_features"] == 5 and entry.spec["fourier_scale"] == 3.0
    assert np.shape(entry.meta["arch"]["obs_fourier"]) == (4, 5)
    assert entry.meta["arch"]["fourier_in"] == "all"
    res = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "6", "--fourier-features", "5",
                "--fourier-in", "backward", "--registry", root, "--json"])
    assert res.exit_code == 0, res.output
    entry = Registry(root).resolve(json.loads(res.stdout)["id"], "model")
    assert entry.spec["fourier_in"] == "backward" and entry.meta["arch"]["fourier_in"] == "backward"
    for flag, value in (("--fourier-features", "-1"), ("--fourier-scale", "0"), ("--fourier-in", "actor")):
        bad = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", flag, value, "--registry", root])
        lines = bad.stderr.strip().splitlines()  # the message names the flag as typed
        assert bad.exit_code == 2 and len(lines) == 1 and flag in lines[0] and "Traceback" not in bad.output


@pytest.mark.parametrize(
    "args, words",
    [
        (["--domain", "mars"], ["mars"]),
        (["--domain", "walker", "--steps", "0"], ["--steps"]),
        (["--domain", "maze", "--steps", "-3"], ["--steps"]),
        (["--domain", "maze", "--batch-size", "0"], ["--batch-size"]),
        (["--domain", "maze", "--batch-size", "1"], ["--batch-size"]),
        (["--domain", "maze", "--gamma", "1.5"], ["--gamma"]),
        (["--domain", "maze", "--gamma", "1"], ["--gamma"]),
        (["--domain", "maze", "--preset", "nope"], ["unknown preset 'nope'"]),
        (["--domain", "maze", "--steps", "0"], ["--steps"]),
        (["--domain", "maze", "--lr", "nan"], ["--lr", "finite"]),
        (["--domain", "maze", "--lr", "inf"], ["--lr", "finite"]),
        (["--domain", "maze", "--lr", "abc"], ["--lr"]),
        (["--domain", "maze", "--device", "gpu"], ["--device"]),
        (["--domain", "maze", "--method", "sac"], ["--method"]),
        (["--domain", "maze", "--no-such-flag"], ["--no-such-flag"]),
        (["--domain", "maze", "--threads", "0"], ["--threads"]),
        (["--domain", "maze", "--forward-hidden", "a,b"], ["--forward-hidden"]),
        (["--domain", "maze", "--dataset", "nope"], ["nope"]),
        (["--resume", "fb-maze-missing"], ["fb-maze-missing"]),
        ([], ["--domain"]),
    ],
)
def test_bad_inputs_one_line_exit_2_nothing_written(root, args, words):
    reg = Registry(root)
    before = {e.id for e in reg.list("model")}
    res = _cli(["pretrain", "--preset", "tiny", *args, "--registry", root] if "--resume" not in args
               else ["pretrain", *args, "--registry", root])
    assert res.exit_code == 2, res.output
    line = res.stderr.strip()
    assert line.count("\n") == 0 and line.startswith("error:"), res.stderr
    for w in words:
        assert w in line
    assert {e.id for e in reg.list("model")} == before and res.stdout == ""


def test_dataset_of_another_domain_and_spec_typo(root, tmp_path):
    reg = Registry(root)
    walker = reg.list("dataset", domain="walker")[0].id
    res = _cli(["pretrain", "--domain", "maze", "--dataset", walker, "--preset", "tiny", "--registry", root])
    assert res.exit_code == 2 and "walker" in res.stderr and res.stderr.strip().count("\n") == 0
    typo = tmp_path / "typo.toml"
    typo.write_text("batch_sise = 8\n")
    res = _cli(["pretrain", "--domain", "maze", "--spec", str(typo), "--registry", root])
    assert res.exit_code == 2 and "batch_sise: unknown field" in res.stderr
    assert res.stderr.strip().count("\n") == 0


def test_quadruped_dataset_in_the_old_action_space_is_refused(tmp_path):
    """A quadruped dataset stored before the ExORL action map (no ``action_map`` in its meta) holds raw
    MuJoCo controls: one line, exit 2, nothing written. A walker one loads (there both conventions agree)."""
    reg = Registry(tmp_path)
    rng = np.random.default_rng(0)
    ids = {}
    for domain in ("quadruped", "walker"):
        spec = get_domain(domain)
        with create_dataset(reg, domain, episode_length=5, spec={}, seed=0, meta={}) as (ds_id, w, meta):
            w.append(rng.normal(size=(6, spec.obs_dim)).astype(np.float32),
                     rng.uniform(-1, 1, (6, spec.act_dim)).astype(np.float32), rng.normal(size=(6, spec.state_dim)),
                     np.ones(6, np.float32))
        ids[domain] = ds_id
        assert reg.resolve(ds_id, "dataset").meta["action_map"] == "unit-to-ctrlrange"
    path = reg.resolve(ids["quadruped"], "dataset").path
    import h5py

    with h5py.File(path, "r+") as f:  # make it look like a dataset written before the action map existed
        meta = json.loads(f.attrs["meta"])
        del meta["action_map"]
        f.attrs["meta"] = json.dumps(meta)
    before = {e.id for e in reg.list()}
    res = _cli(["pretrain", "--domain", "quadruped", "--dataset", ids["quadruped"], "--preset", "tiny",
                "--registry", str(tmp_path)])
    assert res.exit_code == 2 and "raw MuJoCo controls" in res.stderr and res.stderr.strip().count("\n") == 0
    assert {e.id for e in reg.list()} == before
    from fbconstrain.data.dataset import load_dataset

    assert load_dataset(reg, ids["walker"]).episodes == 1


def test_every_spec_field_has_an_option_with_help():
    """The options are derived from the spec: one per field (``preset`` is the CLI's ``--preset``), named after
    it, with the field's description and the presets' values as help, in its group's panel of ``--help``."""
    import typer.main

    from fbconstrain.fb.spec import GROUPS, PretrainSpec, field_group

    cmd = typer.main.get_command(app).commands["pretrain"]
    params = {p.name: p for p in cmd.params}
    for name, info in PretrainSpec.model_fields.items():
        param = params[name]
        assert "--" + name.replace("_", "-") in param.opts and param.help, name
        if name != "preset":
            assert param.help.startswith(info.description) and param.rich_help_panel == GROUPS[field_group(name)]
    # the flag names and aliases users know stay as they were
    assert params["latent_dim"].opts == ["--latent-dim", "-d"]
    for flag in ("layer_norm", "obs_norm", "compile"):
        assert params[flag].secondary_opts == ["--no-" + flag.replace("_", "-")]
    assert "paper 50 (maze 100)" in params["latent_dim"].help and "May change on --resume" in params["steps"].help
    assert {"domain", "dataset", "resume", "preset", "spec_file", "threads", "registry", "as_json"} <= set(params)
    text = _cli(["pretrain", "--help"])
    assert text.exit_code == 0
    for title in ("Input", *GROUPS.values(), "Options"):
        assert f"\n{title}:\n" in text.stdout, title
    for param in cmd.params:
        assert all(opt in text.stdout for opt in param.opts), param.name


def test_pretrain_without_a_dataset_collects_the_domain_default_first(tmp_path):
    """`fbc pretrain --domain maze` on an empty registry: one announced line, the default recipe (with fewer
    episodes here), a dataset stored like any other, then training on it."""
    from fbconstrain.data.recipes import DEFAULT_RECIPES, recipe_command

    result = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "20", "--collect-episodes", "2",
                   "--registry", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    reg = Registry(tmp_path)
    ds = reg.resolve(out["dataset"], "dataset")
    recipe = DEFAULT_RECIPES["point_mass_maze"]
    assert ds.domain == "point_mass_maze" and ds.meta["episodes"] == 2
    assert ds.spec["agent"] == recipe["agent"] and tuple(ds.spec["hold"]) == recipe["hold"]
    assert ds.spec["start"] == recipe["start"] and ds.spec["seed"] == recipe["seed"]
    assert recipe_command("maze") in result.stderr and "collecting the default one first" in result.stderr
    assert [e.kind for e in reg.list()].count("dataset") == 1
    again = _cli(["pretrain", "--domain", "maze", "--preset", "tiny", "--steps", "20", "--registry", str(tmp_path),
                  "--json"])  # the dataset now exists: no second collection
    assert again.exit_code == 0 and json.loads(again.stdout)["dataset"] == ds.id
    assert "collecting" not in again.stderr


def test_every_domain_has_a_default_recipe():
    from fbconstrain.data.recipes import default_collect_spec, recipe_command
    from fbconstrain.envs.tasks import DOMAINS

    for name in DOMAINS:
        spec = default_collect_spec(name)
        assert spec.domain == name and spec.episodes >= 100
        assert recipe_command(name).startswith(f"fbc collect --domain {get_domain(name).short} ")
