"""Shared test setup: the exact tabular FB model of the gridworld CMDP and a deploy callable with its exact values."""

import numpy as np

from fbconstrain.evaluate import EpisodeStats
from fbconstrain.inference.embed import embed
from fbconstrain.inference.search.latent import policy_z
from fbconstrain.oracle import TabularFB, gridworld_cmdp


def exact_family():
    """(cmdp, model, emb): the CMDP, its exact FB model and the embeddings of its reward and cost."""
    cmdp = gridworld_cmdp()
    model = TabularFB(cmdp)
    obs, r, c = model.dataset()
    return cmdp, model, embed(model, obs, r, c)


def true_values(cmdp, model, emb, lam: float) -> tuple[float, float]:
    """Exact (J_r, J_c) of π_{z_λ}."""
    return cmdp.evaluate(model.policy_actions(policy_z(model, emb.z_r, emb.z_c, lam)))


def exact_deploy(cmdp, model, emb, scale: float = 1.0, offset: float = 0.0):
    """A deploy callable: n identical episodes of π_{z_λ}'s exact return and (affinely distorted) cost."""
    def deploy(lam: float, n: int, seed: int) -> EpisodeStats:
        jr, jc = true_values(cmdp, model, emb, lam)
        return EpisodeStats(returns=np.full(n, jr), costs=np.full(n, scale * jc + offset))

    return deploy
