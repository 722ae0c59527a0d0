"""Torch device names and their resolution (lowest layer, next to :mod:`fbconstrain.errors`; torch loads lazily)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, get_args

from fbconstrain.errors import SpecError

if TYPE_CHECKING:
    import torch

#: The device names a spec may hold: ``auto`` is CUDA when present, else CPU.
DeviceName = Literal["auto", "cpu", "cuda"]
DEVICES: tuple[str, ...] = get_args(DeviceName)


def resolve_device(name: str) -> "torch.device":
    """``auto`` → CUDA when present, else CPU; ``cuda`` without a CUDA device is a :class:`SpecError`."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise SpecError("device='cuda' was asked for, but no CUDA device is available (use device='cpu' or 'auto')")
    if name not in DEVICES:
        raise SpecError(f"unknown device {name!r}; choose one of {', '.join(DEVICES)}")
    return torch.device(name)
