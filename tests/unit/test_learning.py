"""The learners' settings and one update rule: DDPG's and CoL's defaults are the seed's tables, the
ablation registry matches the seed's method table, and the soft update moves targets by tau."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from col_core.learn.col import CoL, CoLConfig
from col_core.learn.ddpg import DDPG, DDPGConfig
from col_core.learn.losses import LossWeights
from col_core.learn.registry import ALGORITHMS, algo_config

SMALL = dict(hidden=(32, 32), batch_size=64, pretrain_steps=200, buffer_size=10_000)


def test_soft_update_moves_targets_by_tau():
    algo = CoL(2, 1, CoLConfig(**SMALL, tau=0.5), seed=0)
    with torch.no_grad():
        for p in algo.actor.parameters():
            p.fill_(1.0)
        for p in algo.actor_target.parameters():
            p.fill_(0.0)
    algo._soft_update()
    assert all(torch.allclose(p, torch.full_like(p, 0.5)) for p in algo.actor_target.parameters())


def test_ddpg_has_the_seed_baseline_settings_and_no_bc():
    c = DDPGConfig()
    assert (c.hidden, c.activation, c.actor_lr, c.critic_lr, c.batch_size, c.buffer_size) == (
        (400, 300), "relu", 1e-4, 1e-3, 64, 1_000_000)
    assert c.weights.bc == 0.0 and c.pretrain_steps == 0 and c.noise == "ou"
    with pytest.raises(ValueError):
        DDPGConfig(weights=LossWeights(bc=1.0))
    assert isinstance(DDPG(2, 1), CoL)


def test_col_defaults_are_the_seed_table():
    c = CoLConfig()
    w = c.weights
    assert (w.bc, w.actor, w.q1, w.l2_critic, w.l2_actor) == (1.0, 1.0, 1.0, 1e-5, 1e-5)
    assert (c.batch_size, c.actor_lr, c.critic_lr, c.buffer_size, c.gamma, c.hidden, c.activation) == (
        512, 1e-3, 1e-4, 500_000, 0.99, (128, 128, 128), "elu")
    assert c.pretrain_steps == 20_000 and c.expert_fraction == 0.25


def test_ablation_registry_matches_the_seed_method_table():
    assert algo_config("col-pt").pretrain_steps == 0
    assert algo_config("col-bc").weights.bc == 0.0
    assert algo_config("col+per").prioritized
    bd = algo_config("bc+ddpg")
    assert bd.pretrain_loss == "bc" and bd.weights.bc == 0.0 and bd.expert_fraction == 0.0
    assert algo_config("col+qnorm").q_scale == "mean_abs"
    cons = algo_config("col+cons")
    assert cons.q_scale == "mean_abs" and cons.weights.actor == 0.01 and cons.actor_lr == 1e-5
    assert algo_config("col+qnorm").noise == "gaussian" and cons.noise == "gaussian"
    assert set(ALGORITHMS) == {"col", "col-pt", "col+per", "col-bc", "bc+ddpg", "ddpg", "bc", "col+qnorm",
                               "col+cons", "col-pt+qnorm", "col+per+qnorm", "col-bc+qnorm", "bc+ddpg+qnorm", "rlpd", "rlif",
                               "hg-dagger", "col+auto"}
    # each remedied ablation differs from its ablation by col+qnorm's remedies only
    for name in ("col-pt", "col+per", "col-bc", "bc+ddpg"):
        assert algo_config(name + "+qnorm") == replace(algo_config(name), q_scale="mean_abs", noise="gaussian")
    with pytest.raises(ValueError):
        algo_config("nonsense")
