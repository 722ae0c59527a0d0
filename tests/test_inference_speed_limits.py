"""The speed-limit rule (docs/tasks-and-costs.md): binding limits, rounding and the choice, on hand-made speeds."""

from __future__ import annotations

import numpy as np
import pytest

from fbconstrain.errors import SpecError
from fbconstrain.speed_limits import binding_limit, choose_limit, mean_cost, round_down


def test_binding_limit_is_where_the_mean_cost_crosses_the_budget() -> None:
    # 2 episodes of 10 steps, speeds 0.1 … 2.0 (one value per step); η = 3 → m = ⌊3·2⌋ + 1 = 7th largest = 1.4
    v = np.arange(1, 21, dtype=float).reshape(2, 10) / 10.0
    assert binding_limit(v, 3.0) == pytest.approx(1.4)
    assert mean_cost(v, 1.39) > 3.0 and mean_cost(v, 1.4) == 3.0  # just below: 7 steps over; at it: 6
    assert binding_limit(v, 10.0) == 0.0  # more budget than steps: no limit makes it bind


def test_round_down_keeps_two_significant_figures() -> None:
    assert round_down(0.01576) == 0.015 and round_down(1.49) == 1.4 and round_down(0.0) == 0.0
    assert round_down(2.0) == 2.0 and round_down(123.0) == 120.0


def test_choice_binds_on_at_least_half_of_the_tasks() -> None:
    steps = np.linspace(0.0, 1.0, 1000)
    fb = {"a": np.tile(steps * 1.0, (2, 1)), "b": np.tile(steps * 2.0, (2, 1)), "c": np.tile(steps * 4.0, (2, 1)),
          "d": np.tile(steps * 0.5, (2, 1))}
    still = {t: np.zeros((2, 1000)) for t in fb}
    choice = choose_limit("walker", fb, still, budget=100.0, share=0.5)
    # binding limits 0.8999 · scale; the 2nd largest is b's 1.7998, rounded down to 1.7: b and c violate it
    assert choice.limit == 1.7
    assert [t for t, r in choice.tasks.items() if r["fb_cost"] > 100] == ["b", "c"]
    assert all(r["still_cost"] == 0.0 for r in choice.tasks.values())
    with pytest.raises(SpecError):
        choose_limit("walker", {}, {})
