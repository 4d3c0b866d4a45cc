"""BC's ensemble option: independent members, the mean action, one checkpoint that flies as is."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import actor_of, checkpoint, learner_of
from col_core.learn.history import History
from col_core.learn.networks import EnsembleActor


def _data(n=64, seed=0):
    g = np.random.default_rng(seed)
    obs = g.normal(size=(n, 3)).astype(np.float32)
    return obs, np.tanh(obs[:, :2] @ np.array([[1.0, -0.5], [0.3, 0.8]], np.float32))


def test_one_member_is_todays_bc_bit_for_bit():
    obs, act = _data()
    a, b = BC(3, 2, BCConfig(hidden=(8,), epochs=3), seed=1), BC(3, 2, BCConfig(hidden=(8,), epochs=3, ensemble=1), seed=1)
    assert a.fit(obs, act) == b.fit(obs, act)
    for x, y in zip(a.actor.state_dict().values(), b.actor.state_dict().values()):
        torch.testing.assert_close(x, y, rtol=0, atol=0)


def test_members_learn_independently_and_the_policy_is_their_mean():
    obs, act = _data()
    bc = BC(3, 2, BCConfig(hidden=(16,), epochs=20, ensemble=3), seed=0)
    assert isinstance(bc.actor, EnsembleActor) and len(bc.actor.members) == 3
    fit = bc.fit(obs, act)
    outs = bc.actor.member_outputs(torch.as_tensor(obs)).detach()
    assert not torch.allclose(outs[0], outs[1])  # own initialisation and own shuffles
    np.testing.assert_allclose(bc.act(obs[0]), outs[:, 0].mean(0).numpy(), atol=1e-6)
    member_mse = ((outs - torch.as_tensor(act)) ** 2).sum(-1).mean(-1)
    assert fit["loss_bc"] == pytest.approx(float(member_mse.mean()), rel=1e-5)


def test_an_ensemble_checkpoint_flies_and_resumes():
    obs, act = _data()
    bc = BC(3, 2, BCConfig(hidden=(8,), epochs=2, ensemble=2), seed=0)
    bc.fit(obs, act)
    state = checkpoint(bc, History(0, 3, 2))
    np.testing.assert_allclose(actor_of(state).act(obs[1]), bc.act(obs[1]), atol=1e-6)
    again = learner_of(state)
    assert again.config.ensemble == 2 and again.updates == bc.updates
    with pytest.raises(ValueError):
        BCConfig(ensemble=0)
