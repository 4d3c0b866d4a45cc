"""Observation history on the flown env: the actions the gymnasium wrapper records against the
demonstrations' features, and a history policy flying a bare env (the wrapper under the env
checker is in test_envs.py)."""

from __future__ import annotations

import numpy as np

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.learn.bc import BC, BCConfig
from col_core.learn.demos import collect, with_history
from col_core.learn.history import History, HistoryPolicy
from col_core.pilots import QuadrotorPilot


def test_the_wrapper_records_the_executed_actions_and_matches_the_demonstrations():
    base = QuadrotorLandingEnv()
    h = History(2, 15, 4)
    t, _ = collect(base, QuadrotorPilot(), episodes=1, seed=3)
    feats = with_history(t, h)
    env, seen = h.wrap(QuadrotorLandingEnv()), []
    o, _ = env.reset(seed=3)
    for a in t.action:
        seen.append(o)
        o, *_ = env.step(a)
    np.testing.assert_allclose(np.stack(seen), feats.obs, atol=1e-6)
    np.testing.assert_array_equal(feats.obs[1:], feats.next_obs[:-1])


def test_history_policy_flies_a_bare_env_as_the_wrapped_one():
    h = History(1, 15, 4)
    bc = BC(h.feature_dim, 4, BCConfig.baseline(), seed=0)
    bare = evaluate(QuadrotorLandingEnv(), HistoryPolicy(bc, h), episodes=2, seed=5)
    wrapped = evaluate(h.wrap(QuadrotorLandingEnv()), bc, episodes=2, seed=5)
    np.testing.assert_array_equal(bare["returns"], wrapped["returns"])
    assert bare["mean_length"] == wrapped["mean_length"]
