"""π_z(s) = argmax_a F(s, a, z)ᵀ z over a grid (paper eq. 5): picks the best candidate, keeps the protocol."""

import torch
from torch import nn

from fbconstrain.inference.search.argmax import GridArgmaxPolicy, with_policy
from fbconstrain.inference.model import LatentModel


class Quadratic(nn.Module):
    """F(s, a, z) = −(a − t)² per coordinate, so F·z with z = (1, 1) peaks at a = t; the actor says 0."""

    d, act_dim = 2, 2

    def __init__(self, target, act_dim=2):
        super().__init__()
        self.w = nn.Parameter(torch.zeros(1))
        self.t = torch.tensor(target)
        self.act_dim = act_dim

    def project(self, z):
        return z

    def backward(self, next_obs):
        return torch.ones(next_obs.shape[0], 2)

    def successor(self, obs, action, z):
        return -((action - self.t) ** 2)

    def policy(self, obs, z):
        return torch.zeros(obs.shape[0], self.act_dim)


def test_grid_argmax_finds_the_best_action_and_beats_the_actor():
    model = GridArgmaxPolicy(Quadratic([0.5, -0.5]))
    assert isinstance(model, LatentModel)
    a = model.policy(torch.zeros(3, 4), torch.ones(2))
    torch.testing.assert_close(a, torch.tensor([[0.5, -0.5]] * 3))
    off_grid = GridArgmaxPolicy(Quadratic([0.01, 0.02]))  # the actor's action (0, 0) is the best candidate
    torch.testing.assert_close(off_grid.policy(torch.zeros(1, 4), torch.ones(2)), torch.zeros(1, 2))


def test_auto_uses_the_grid_only_for_small_action_spaces():
    assert isinstance(with_policy(Quadratic([0.0, 0.0]), "auto"), GridArgmaxPolicy)
    big = Quadratic([0.0, 0.0], act_dim=6)
    assert with_policy(big, "auto") is big
    assert with_policy(big, "actor") is big
