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


def fast_bf16(device: "torch.device") -> bool:
    """Whether bf16 matmuls run fast here: a CUDA device with bf16 support, or a CPU with AMX tiles (Intel
    Sapphire Rapids and later: oneDNN runs bf16 matmuls on AMX). CPUs without AMX emulate or use AVX-512 BF16
    at best, where bf16 autocast is not known to pay (docs/pretraining.md, "Throughput" and "bf16 training")."""
    import torch

    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    probe = getattr(torch.cpu, "_is_amx_tile_supported", None)
    return device.type == "cpu" and probe is not None and bool(probe())


def resolve_precision(name: str, device: "torch.device") -> str:
    """``auto`` → ``bf16`` where :func:`fast_bf16` holds, else ``fp32``; any other name unchanged."""
    if name != "auto":
        return name
    return "bf16" if fast_bf16(device) else "fp32"
