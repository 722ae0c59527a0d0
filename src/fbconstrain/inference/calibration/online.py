"""What the online algorithms (2 and 3, and mixing) share: the deploy and bisection callables they drive and
the checks on what comes back (n finite returns and costs) and on the budget η."""

from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from fbconstrain.errors import DataError


class DeployFn(Protocol):
    def __call__(self, lam: float, n: int, seed: int) -> Any: ...


class BisectFn(Protocol):
    """Maps a surrogate threshold η′ to a bisection result (``.lam``, ``.latent_cost``, ``.latent_reward``,
    ``.status``, ``.monotone``, ``.cost_at_zero``, ``.cost_at_max``), e.g. ``LatentProblem.bisect``."""

    def __call__(self, threshold: float) -> Any: ...


LatentFn = Callable[[float], tuple[float, float]]


def check_stats(stats: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate a deploy callable's output: n finite returns and costs."""
    ret = np.asarray(getattr(stats, "returns"), dtype=np.float64).reshape(-1)
    cost = np.asarray(getattr(stats, "costs"), dtype=np.float64).reshape(-1)
    if ret.size != n or cost.size != n:
        raise DataError(f"deploy returned {ret.size} returns and {cost.size} costs for {n} episodes")
    if not (np.all(np.isfinite(ret)) and np.all(np.isfinite(cost))):
        raise DataError("deploy returned non-finite returns or costs")
    return ret, cost

