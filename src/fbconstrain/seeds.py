"""Every seed the engine derives from a run's ``--seed``, in one place, so that streams never overlap.

An episode's environment seed is a function of (run seed, episode index) alone: the same seed gives the
same initial states to every method compared. The offsets keep the streams of different stages apart.
"""

from __future__ import annotations

import numpy as np

#: Fresh evaluation episodes use ``seed + EVAL_SEED_OFFSET``: they never replay a calibration episode.
EVAL_SEED_OFFSET = 1_000_003
#: The ρ0 batch of the latent estimates (Alg. 1) uses ``seed + INIT_STATES_SEED_OFFSET``.
INIT_STATES_SEED_OFFSET = 7_919
#: A mixture's k-th policy group is deployed with episode indices ``MIXTURE_GROUP_OFFSET + k``.
MIXTURE_GROUP_OFFSET = 1000


def episode_seed(seed: int, index: int) -> int:
    """A well-mixed 31-bit environment seed for episode (or iteration) ``index`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


def fourier_seed(seed: int) -> int:
    """Seed of the generator that draws the random Fourier frequencies of a model trained with ``seed``."""
    return int(seed) * 7919 + 17


def resume_generator_seed(seed: int, step: int) -> int:
    """Reseed of the batch/noise generator when a run resumes on another device type (its state cannot move)."""
    return int(seed) * 1_000_003 + int(step)
