"""Table cells of `fbc report`: mean±std formatting."""

from fbconstrain.report import _fmt


def test_cells_round_by_magnitude_and_print_numerical_zeros_as_zero() -> None:
    assert _fmt(423.8, 4.2) == "424±4"
    assert _fmt(3.2, 1.1) == "3.20±1.10"
    assert _fmt(0.0, 0.0) == "0±0"
    assert _fmt(1e-129, 1e-128) == "0±0"  # a tolerance-tail return, not "0.00±0.00"
    assert _fmt(-1e-9, 0.0) == "0±0"  # no "-0"
    assert _fmt(0.001, 0.3) == "0.00±0.30"  # a real spread keeps its decimals
    assert _fmt(float("nan"), 0.0) == "—"
