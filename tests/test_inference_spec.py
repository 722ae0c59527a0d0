"""Inference stage specs: defaults, bounds, extra keys, cross-field rules."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from fbconstrain.cli.common import flag_name
from fbconstrain.errors import validation_message
from fbconstrain.inference.spec import (FLAGS, BisectSpec, CalibrateSpec, EvaluateSpec, HoeffdingSpec,
                                       SessionSpec)


def test_defaults() -> None:
    c = CalibrateSpec(budget=100)
    assert (c.episodes, c.episodes_per_iter, c.rule, c.select, c.lambda_max, c.tol) == (30, 1, "bracket", "safe", 100.0, 1e-3)
    h = HoeffdingSpec(budget=100)
    assert h.delta == 0.05 and h.cost_max is None and h.growth == "double"
    assert BisectSpec(threshold=-250.0).threshold == -250.0  # latent thresholds may be negative
    assert SessionSpec().samples == 50_000 and (h.max_episodes, h.episodes_init) == (400, 8)


# Each command and the specs whose every field must be one of its options (fields it leaves out on purpose).
COMMAND_SPECS = {
    "embed": ([SessionSpec], ("embedding", "policy", "precision", "cost_shift")),
    "bisect": ([BisectSpec, SessionSpec], ()),
    "calibrate": ([CalibrateSpec, SessionSpec], ()),
    "hoeffding": ([HoeffdingSpec, SessionSpec], ("margin",)),  # Algorithm 3 has no ε_latent
    "evaluate": ([EvaluateSpec, SessionSpec], ()),
}


@pytest.mark.parametrize("command", sorted(COMMAND_SPECS))
def test_every_spec_field_is_an_option_with_its_flag_default_and_help(command) -> None:
    """A default, a flag and a help text live in the spec alone: each field of the command's specs is an option
    under the field's flag (``z`` → ``--safe-z``, ``lam`` → ``--lambda``), with the field's default and description."""
    import typer.main
    from pydantic_core import PydanticUndefined

    from fbconstrain.cli.app import app
    from fbconstrain.options import field_flag

    params = {p.opts[0]: p for p in typer.main.get_command(app).commands[command].params if p.opts}
    classes, left_out = COMMAND_SPECS[command]
    checked = 0
    for cls in classes:
        for name, info in cls.model_fields.items():
            if name in left_out:
                assert field_flag(cls, name) not in params
                continue
            param = params.get(field_flag(cls, name))
            assert param is not None, (command, name, field_flag(cls, name))
            assert param.name == name  # the value reaches the field of that name
            want = None if info.default is PydanticUndefined else info.default
            assert param.default == want and param.required == (info.default is PydanticUndefined), (command, name)
            assert param.help and param.help == info.description, (command, name)
            checked += 1
    assert checked >= 5


def test_the_flags_of_fields_named_otherwise_are_what_errors_name() -> None:
    assert FLAGS == {"z": "--safe-z", "lam": "--lambda"}
    assert [flag_name(f) for f in ("z", "episodes_per_iter", "seed")] == ["--safe-z", "--episodes-per-iter", "--seed"]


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
        (SessionSpec, dict(samples=0)),
        (SessionSpec, dict(policy="best")),
        (SessionSpec, dict(seed=2**32)),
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
    with pytest.raises(ValidationError) as err:
        CalibrateSpec(budget=100, z=float("nan"))
    assert validation_message(err.value, "input", flag_name).startswith("invalid input: --safe-z: ")
