"""The learners' one shape (``Algorithm``): act, update -> Metrics (TD errors with them), and the
state-dict round trip through ``from_state_dict``."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from col_core.learn.algorithm import Algorithm, Metrics
from col_core.learn.bc import BC, BCConfig
from col_core.learn.col import CoL, CoLConfig
from col_core.learn.ddpg import DDPG
from col_core.learn.types import make_batch


def _batch(n=8, obs_dim=3, act_dim=2, seed=0):
    g = np.random.default_rng(seed)
    return make_batch(g.normal(size=(n, obs_dim)), g.uniform(-1, 1, (n, act_dim)), g.normal(size=n),
                      g.normal(size=(n, obs_dim)), np.zeros(n), np.ones(n, dtype=bool))


@pytest.mark.parametrize("make", [lambda: BC(3, 2, BCConfig(hidden=(8,)), seed=0),
                                  lambda: CoL(3, 2, CoLConfig(hidden=(8,)), seed=0),
                                  lambda: DDPG(3, 2, seed=0)], ids=["bc", "col", "ddpg"])
def test_every_learner_is_an_algorithm_and_round_trips(make):
    algo = make()
    assert isinstance(algo, Algorithm)
    metrics = algo.update(_batch())
    assert isinstance(metrics, Metrics) and all(isinstance(v, float) for v in metrics.values())
    again = type(algo).from_state_dict(algo.state_dict())
    obs = np.linspace(-1, 1, 3).astype(np.float32)
    np.testing.assert_array_equal(again.act(obs), algo.act(obs))
    assert again.updates == algo.updates == 1


def test_a_critic_update_returns_its_td_errors():
    algo = CoL(3, 2, CoLConfig(hidden=(8,)), seed=0)
    m = algo.update(_batch(n=8))
    assert m.td_errors.shape == (8,) and not m.td_errors.requires_grad and torch.isfinite(m.td_errors).all()
    assert not hasattr(algo, "last_td_errors")
    assert BC(3, 2, BCConfig(hidden=(8,)), seed=0).update(_batch()).td_errors is None
