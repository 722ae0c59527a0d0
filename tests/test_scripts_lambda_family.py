"""scripts/lambda_family.py and scripts/actor_saturation.py run on a real (tiny) model and report sane figures."""

import json

import numpy as np

from fbconstrain.fb.spec import resolve_spec
from fbconstrain.fb.train import pretrain
from fbconstrain.registry import Registry

from _maze_data import maze_rollouts
from _scripts import load_script


def test_lambda_family_and_saturation_on_a_tiny_model(tmp_path, monkeypatch, capsys):
    reg = Registry(tmp_path)
    maze_rollouts(reg, episodes=2, length=200)
    model = pretrain(reg, "maze", resolve_spec("point_mass_maze", preset="tiny",
                                               overrides={"device": "cpu", "steps": 10})).id
    sat = load_script("actor_saturation").saturation(reg, model, batches=2, batch_size=64, seed=0)
    assert sat["model"] == model
    assert all(0 <= sat[k] <= 1 for k in ("mu_saturated", "elements_past_1", "rows_with_element_past_1"))
    assert sat["rows_with_element_past_1"] >= sat["elements_past_1"]  # a row counts once any element is past
    out = tmp_path / "fam.json"
    monkeypatch.setattr("sys.argv", ["lambda_family", "--registry", str(tmp_path), "--model", model, "--tasks",
                                     "maze_reach_top_left", "--lambdas", "0", "100", "--episodes", "1",
                                     "--init-states", "8", "--modes", "none", "max", "--json", str(out)])
    load_script("lambda_family").main()
    rows = json.loads(out.read_text())
    assert [(r["mode"], r["lambda"]) for r in rows] == [("none", 0.0), ("none", 100.0), ("max", 0.0), ("max", 100.0)]
    assert rows[0]["cost"] == rows[2]["cost"] and rows[0]["return"] == rows[2]["return"]  # λ = 0 is z_r either way
    lat = {r["mode"]: r["latent_cost"] for r in rows if r["lambda"] == 0.0}
    assert np.isfinite(list(lat.values())).all() and lat["none"] != lat["max"]
    assert "summary: cost (return)" in capsys.readouterr().out
