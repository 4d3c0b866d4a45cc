"""Observation history: order and fill rule on hand values, the buffer against the pure function,
bad values, and the checkpoint's k round trip and mismatch (the wrapper on the flown env is
tests/component/test_history.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import col_core  # noqa: F401
from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import (
    CheckpointError,
    checkpoint,
    history_of,
    learner_of,
    read_checkpoint,
    require_history,
    save_checkpoint,
)
from col_core.learn.history import History, HistoryBuffer, HistoryMismatch


def _hand_episode():
    # 2-d observations o_t = (t, 10 t), 1-d actions a_t = 100 + t
    obs = np.array([[t, 10 * t] for t in range(4)], np.float32)
    act = np.array([[100 + t] for t in range(3)], np.float32)
    return obs, act


def test_feature_order_and_fill_rule_on_hand_values():
    obs, act = _hand_episode()
    f = History(2, 2, 1).episode_features(obs, act)
    # [o_t, o_{t-1}, o_{t-2}, a_{t-1}, a_{t-2}]; before the start: o_0 and zero actions
    np.testing.assert_array_equal(f, np.array([
        [0, 0, 0, 0, 0, 0, 0, 0],
        [1, 10, 0, 0, 0, 0, 100, 0],
        [2, 20, 1, 10, 0, 0, 101, 100],
        [3, 30, 2, 20, 1, 10, 102, 101],
    ], np.float32))
    assert History(2, 2, 1).feature_dim == 8


def test_history_zero_is_the_bare_observation():
    obs, act = _hand_episode()
    np.testing.assert_array_equal(History(0, 2, 1).episode_features(obs, act), obs)
    env = QuadrotorLandingEnv()
    assert History(0, 15, 4).wrap(env) is env


def test_the_buffer_gives_the_pure_functions_features_step_by_step():
    rng = np.random.default_rng(0)
    obs, act = rng.normal(size=(30, 5)).astype(np.float32), rng.normal(size=(29, 2)).astype(np.float32)
    for k in (0, 1, 3):
        h = History(k, 5, 2)
        want = h.episode_features(obs, act)
        buf = HistoryBuffer(h)
        got = [buf.reset(obs[0])] + [buf.step(act[t], obs[t + 1]) for t in range(29)]
        np.testing.assert_array_equal(np.stack(got), want)
        np.testing.assert_array_equal(h.current(want), obs)


def test_transitions_restart_the_fill_rule_at_each_episode():
    obs, act = _hand_episode()
    h = History(1, 2, 1)
    # two episodes: steps 0-2 of the hand episode, then the same again
    o, a, n = np.r_[obs[:3], obs[:3]], np.r_[act, act], np.r_[obs[1:], obs[1:]]
    f, nf = h.transitions(o, a, n, np.array([0, 0, 0, 1, 1, 1]))
    full = h.episode_features(obs, act)
    np.testing.assert_array_equal(f, np.r_[full[:3], full[:3]])
    np.testing.assert_array_equal(nf, np.r_[full[1:], full[1:]])


def test_bad_history_values_are_refused():
    for bad in (-1, 17, 1.5, True, "1"):
        with pytest.raises(ValueError):
            History(bad, 15, 4)
    with pytest.raises(ValueError, match="observation of size 3"):
        History(1, 2, 1).buffer().reset(np.zeros(3))
    with pytest.raises(RuntimeError):
        History(1, 2, 1).buffer().step(np.zeros(1), np.zeros(2))


def test_checkpoint_round_trip_keeps_k_and_a_mismatch_is_a_clear_error(tmp_path):
    h = History(2, 15, 4)
    bc = BC(h.feature_dim, 4, BCConfig.baseline(), seed=1)
    path = tmp_path / "p.pt"
    save_checkpoint(path, checkpoint(bc, h, env_id="col/QuadrotorLanding-v0"))
    state = read_checkpoint(path)
    assert history_of(state) == h
    again = learner_of(state)
    x = np.random.default_rng(0).normal(size=h.feature_dim).astype(np.float32)
    np.testing.assert_array_equal(again.act(x), bc.act(x))
    assert require_history(state, History(2, 15, 4)) == h
    with pytest.raises(HistoryMismatch, match="k=2.*k=1"):
        require_history(state, History(1, 15, 4))
    with pytest.raises(ValueError, match="feature size"):
        checkpoint(bc, History(1, 15, 4))


def test_older_checkpoints_are_k0_and_bad_files_are_refused(tmp_path):
    bc = BC(15, 4, BCConfig.baseline(), seed=1)
    torch.save(bc.state_dict(), tmp_path / "old.pt")  # written before history existed
    assert history_of(read_checkpoint(tmp_path / "old.pt")) == History(0, 15, 4)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        read_checkpoint(tmp_path / "junk.pt")
    torch.save({**bc.state_dict(), "history": {"k": 1, "obs_dim": 15, "act_dim": 4}}, tmp_path / "lie.pt")
    with pytest.raises(CheckpointError, match="does not match its history"):
        read_checkpoint(tmp_path / "lie.pt")
