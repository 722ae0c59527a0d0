"""Every seed the engine derives from a run's ``--seed``, in one place, so that streams never overlap.

An episode's environment seed is a function of (run seed, episode index) alone: the same seed gives the
same initial states to every method compared. The offsets keep the streams of different stages apart.

A run seed is an integer in [0, ``MAX_SEED``] = [0, 2³² − 1]: the episode streams use its low 32 bits (a larger
seed would replay a smaller one's episodes), and every seed derived from it (Fourier frequencies, resumed
generators) stays inside the int64 that HDF5 stores and torch accepts. :data:`Seed` is that type for the specs.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from fbconstrain.errors import SpecError

#: Largest run seed (inclusive): 2³² − 1.
MAX_SEED = 2**32 - 1
#: A run seed in a pydantic spec: 0 ≤ seed ≤ MAX_SEED.
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]
#: The help of every ``--seed``.
SEED_HELP = f"Seed for numpy, torch and the environment (same seed → same numbers), 0 to 2**32 - 1 ({MAX_SEED})."


def check_seed(seed: object, flag: str = "--seed") -> int:
    """``seed`` as an int in [0, MAX_SEED], else a :class:`SpecError` naming ``flag``."""
    try:
        value = int(seed)  # type: ignore[call-overload]
        ok = value == seed and 0 <= value <= MAX_SEED
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise SpecError(f"{flag} must be an integer from 0 to {MAX_SEED} (2**32 - 1), got {seed!r}")
    return value

#: Fresh evaluation episodes use ``seed + EVAL_SEED_OFFSET``: they never replay a calibration episode.
EVAL_SEED_OFFSET = 1_000_003
#: The ρ0 batch of the latent estimates (Alg. 1) uses ``seed + INIT_STATES_SEED_OFFSET``.
INIT_STATES_SEED_OFFSET = 7_919


def episode_seed(seed: int, index: int) -> int:
    """A well-mixed 31-bit environment seed for episode (or iteration) ``index`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


def fourier_seed(seed: int) -> int:
    """Seed of the generator that draws the random Fourier frequencies of a model trained with ``seed``."""
    return int(seed) * 7919 + 17


def resume_generator_seed(seed: int, step: int) -> int:
    """Reseed of the batch/noise generator when a run resumes on another device type (its state cannot move)."""
    return int(seed) * 1_000_003 + int(step)
