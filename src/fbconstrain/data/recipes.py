"""Each domain's default dataset: the recipe its shipped model was (or will be) trained on (docs/data.md).

``fbc pretrain --domain D`` with no dataset of D in the registry collects this one first, so the README's
``fbc pretrain --domain maze`` works on a fresh clone; ``fbc collect`` with the same flags makes it by hand.
"""

from __future__ import annotations

from typing import Any

from fbconstrain.data.spec import CollectSpec
from fbconstrain.envs import get_domain

#: CollectSpec fields per domain (canonical names). RND data depends on the worker count (one learner per
#: worker), so the recipe fixes it.
DEFAULT_RECIPES: dict[str, dict[str, Any]] = {
    "point_mass_maze": {"agent": "random", "hold": (1, 40), "start": "uniform", "episodes": 300, "seed": 0},
    "walker": {"agent": "rnd", "episodes": 200, "seed": 0, "workers": 2},
    "quadruped": {"agent": "rnd", "episodes": 200, "seed": 0, "workers": 2},
}


def default_collect_spec(domain: str) -> CollectSpec:
    """The :class:`CollectSpec` of the domain's default dataset."""
    name = get_domain(domain).name
    return CollectSpec(domain=name, **DEFAULT_RECIPES[name])


def recipe_command(domain: str) -> str:
    """The ``fbc collect`` command line that makes the domain's default dataset."""
    spec = default_collect_spec(domain)
    parts = [f"fbc collect --domain {get_domain(domain).short}", f"--agent {spec.agent}"]
    if spec.agent == "random" and spec.hold != (1, 1):
        lo, hi = spec.hold
        parts.append(f"--hold {lo}-{hi}" if hi != lo else f"--hold {lo}")
    if spec.start != "default":
        parts.append(f"--start {spec.start}")
    parts.append(f"--episodes {spec.episodes}")
    if spec.workers is not None:
        parts.append(f"--workers {spec.workers}")
    parts.append(f"--seed {spec.seed}")
    return " ".join(parts)
