"""Shared test check: two training checkpoints hold the same state (networks, targets, generator, Adam)."""

import torch


def states_equal(a: dict, b: dict) -> bool:
    """Same keys and bit-identical tensors."""
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def assert_same_training_state(a, b, generator: bool = True) -> None:
    """``a`` and ``b`` (loaded checkpoints) agree bit for bit: model, target networks, (generator,) optimiser."""
    for part in ("model", "target_forward", "target_backward"):
        assert states_equal(a.state[part], b.state[part]), part
    if generator:
        assert torch.equal(a.state["generator"], b.state["generator"])
    for pid, slots in a.state["optimizer"]["state"].items():
        assert states_equal(slots, b.state["optimizer"]["state"][pid]), f"optimizer slot {pid}"
