"""Inference stage specs: defaults, bounds, extra keys, cross-field rules."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from fbconstrain.cli.common import flag_name
from fbconstrain.errors import validation_message
from fbconstrain.inference.spec import BisectSpec, CalibrateSpec, EmbedSpec, EvaluateSpec, HoeffdingSpec


def test_defaults() -> None:
    c = CalibrateSpec(budget=100)
    assert (c.episodes, c.episodes_per_iter, c.rule, c.select, c.lambda_max, c.tol) == (30, 1, "bracket", "safe", 100.0, 1e-3)
    h = HoeffdingSpec(budget=100)
    assert h.delta == 0.05 and h.cost_max is None and h.growth == "double"
    assert BisectSpec(threshold=-250.0).threshold == -250.0  # latent thresholds may be negative
    assert EmbedSpec().samples == 50_000 and (h.max_episodes, h.episodes_init) == (400, 8)


def test_every_cli_default_is_its_spec_default() -> None:
    """The inference commands' options show and use the spec's defaults (a default lives in one place)."""
    import typer.main

    from fbconstrain.cli.app import app
    from fbconstrain.inference.spec import SearchSpec

    specs = {"embed": [EmbedSpec, SearchSpec], "bisect": [BisectSpec], "calibrate": [CalibrateSpec, EmbedSpec],
             "hoeffding": [HoeffdingSpec, EmbedSpec], "evaluate": [EvaluateSpec, EmbedSpec]}
    group = typer.main.get_command(app)
    checked = 0
    for name, classes in specs.items():
        for param in group.commands[name].params:
            for cls in classes:
                field = cls.model_fields.get(param.name)
                if field is not None and not field.is_required() and field.default is not None and param.name != "seed":
                    assert param.default == field.default, (name, param.name, param.default, field.default)
                    checked += 1
                    break
    assert checked >= 30


@pytest.mark.parametrize(
    "cls,data",
    [
        (CalibrateSpec, dict(budget=-1)),
        (CalibrateSpec, dict(budget=float("inf"))),
        (CalibrateSpec, dict(budget=float("nan"))),
        (CalibrateSpec, dict(budget=100, episodes=2, episodes_per_iter=3)),
        (CalibrateSpec, dict(budget=100, episodes_per_iter=0)),
        (CalibrateSpec, dict(budget=100, rule="magic")),
        (CalibrateSpec, dict(budget=100, bogus=1)),
        (CalibrateSpec, dict(budget=100, lambda_max=0)),
        (CalibrateSpec, dict(budget=100, tol=0)),
        (CalibrateSpec, dict(budget=100, tol=500)),
        (HoeffdingSpec, dict(budget=100, delta=0)),
        (HoeffdingSpec, dict(budget=100, delta=1)),
        (HoeffdingSpec, dict(budget=100, delta=1.5)),
        (HoeffdingSpec, dict(budget=100, cost_max=0)),
        (HoeffdingSpec, dict(budget=100, max_episodes=2, episodes_init=3)),
        (BisectSpec, dict(threshold=float("nan"))),
        (BisectSpec, dict()),
        (EmbedSpec, dict(samples=0)),
        (EvaluateSpec, dict(episodes=0)),
        (EvaluateSpec, dict(method="crl-fb")),
        (EvaluateSpec, {"lambda": -1.0, "method": "ours"}),
        (EvaluateSpec, {"lambda": 1.0, "method": "fb"}),
        (EvaluateSpec, {"lambda": 1.0, "method": "ours", "mix": True}),
        (EvaluateSpec, dict(method="fb", mix=True)),
        (EvaluateSpec, dict(budget=float("inf"))),
    ],
)
def test_invalid_specs(cls, data) -> None:
    with pytest.raises(ValidationError) as err:
        cls(**data)
    line = validation_message(err.value, "input", flag_name)
    assert "\n" not in line and line.startswith("invalid input: ")


def test_validation_message_names_the_flag() -> None:
    with pytest.raises(ValidationError) as err:
        CalibrateSpec(budget=100, episodes_per_iter=0)
    assert validation_message(err.value, "input", flag_name).startswith("invalid input: --episodes-per-iter: ")
    with pytest.raises(ValidationError) as err:
        EvaluateSpec(**{"lambda": -1.0, "method": "ours"})
    assert "--lambda: " in validation_message(err.value, "input", flag_name)
