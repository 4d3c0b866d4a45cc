"""The agent asks for help: uncertainty estimators, their AUC against take-overs, the request rule."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from col_core.learn.networks import Actor, CriticEnsemble, EnsembleActor
from col_core.learn.uncertainty import (
    RequestRule,
    action_disagreement,
    critic_disagreement,
    HelpClassifier,
    member_spread,
    novelty,
    policy_uncertainty,
    rank_auc,
    request_threshold,
    sensitivity,
    takeover_ahead,
)
from col_core.pilots import HumanConfig, SimulatedHuman


def test_rank_auc_on_hand_values():
    assert rank_auc([0.1, 0.2, 0.8, 0.9], [0, 0, 1, 1]) == 1.0
    assert rank_auc([0.9, 0.8, 0.2, 0.1], [0, 0, 1, 1]) == 0.0
    # one positive (0.5) beats 1 of 2 negatives and ties none: 0.5; a tie counts a half
    assert rank_auc([0.3, 0.5, 0.7], [0, 1, 0]) == 0.5
    assert rank_auc([0.5, 0.5, 0.1, 0.9], [1, 0, 0, 1]) == 0.875  # (tie 0.5 + 1 + 1 + 1) / 4 pairs
    assert np.isnan(rank_auc([0.1, 0.2], [1, 1]))
    with pytest.raises(ValueError):
        rank_auc([0.1, float("nan")], [0, 1])


def test_rank_auc_matches_the_pairwise_definition():
    rng = np.random.default_rng(0)
    s, y = rng.integers(0, 5, 60).astype(float), rng.random(60) < 0.3
    pos, neg = s[y], s[~y]
    pairwise = np.mean([(p > n) + 0.5 * (p == n) for p in pos for n in neg])
    assert rank_auc(s, y) == pytest.approx(pairwise)


def test_takeover_ahead_labels_agent_steps_before_an_onset_in_the_same_episode():
    human = [0, 0, 0, 1, 1, 0, 0, 0, 1]
    episode = [0, 0, 0, 0, 0, 0, 1, 1, 1]
    label, scored = takeover_ahead(human, episode, horizon=2)
    assert scored.tolist() == [True, True, True, False, False, True, True, True, False]
    assert label.tolist() == [False, True, True, False, False, False, True, True, False]
    # a take-over that answered a request labels nothing
    label, _ = takeover_ahead(human, episode, horizon=2, asked=[0, 0, 0, 1, 0, 0, 0, 0, 0])
    assert label.tolist() == [False] * 6 + [True, True, False]
    # a human first step of an episode is not an onset after an agent step of the episode before
    label, _ = takeover_ahead([0, 1], [0, 1], horizon=3)
    assert not label.any()


def test_request_rule_fires_at_the_target_rate_whatever_the_units():
    for scale in (1e-3, 50.0):
        rule = RequestRule(rate=0.1, window=200, warmup=20)
        u = np.random.default_rng(1).random(4000) * scale
        fired = [rule.update(x) for x in u]
        assert not any(fired[:20])  # silent while warming up
        assert np.mean(fired[20:]) == pytest.approx(0.1, abs=0.02)
    assert request_threshold([1, 2, 3, 4, 5, 6, 7, 8, 9, 10], 0.2) == pytest.approx(8.2)
    with pytest.raises(ValueError):
        RequestRule(rate=0.0)
    with pytest.raises(ValueError):
        RequestRule().update(float("nan"))


def test_estimators_have_one_value_per_state():
    torch.manual_seed(0)
    obs = torch.randn(7, 5)
    ens = EnsembleActor(5, 2, hidden=(8,), n=3)
    critic = CriticEnsemble(5, 2, hidden=(8,), n=4)
    for u in (action_disagreement(ens, obs), critic_disagreement(critic, ens, obs), sensitivity(Actor(5, 2, (8,)), obs)):
        assert u.shape == (7,) and (u >= 0).all() and u.max() > 0
    # identical members agree: no disagreement
    same = member_spread(torch.ones(3, 4, 2))
    assert same.shape == (4,) and float(same.abs().max()) == 0.0
    assert isinstance(policy_uncertainty(ens, obs[0].numpy()), float)
    assert sensitivity(Actor(5, 2, (8,)), obs[0]).shape == (1,)
    with pytest.raises(TypeError):
        action_disagreement(Actor(5, 2, (8,)), obs)
    ref = np.array([[0.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(novelty(ref, [[0.0, 1.0], [3.0, 4.0]]), [1.0, 0.0])
    np.testing.assert_allclose(novelty(ref, [7.0, 4.0], scale=[1.0, 2.0]), [4.0])  # (7, 2) to (3, 2), scaled


def test_the_help_classifier_learns_where_take_overs_come():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((400, 3)).astype(np.float32)
    y = x[:, 1] > 1.0  # a rare region of the state space
    clf = HelpClassifier(3, seed=0).fit(x[:200], y[:200])
    p = clf(x[200:])
    assert p.shape == (200,) and rank_auc(p.numpy(), y[200:]) > 0.9


def test_the_simulated_person_answers_a_request_after_their_reaction_delay():
    class Never:
        def reset(self):
            pass

        def in_danger(self, obs, step):
            return False

        def recovered(self, obs, step):
            return True

    class Zero:
        def reset(self, seed=None):
            pass

        def act(self, obs, prev=None):
            return np.zeros(2)

    cfg = HumanConfig(control_hz=10.0, reaction_delay=0.3, handback_hold=0.5, noise_std=0, tremor_std=0)
    person = SimulatedHuman(Zero(), 2, cfg, takeover=Never(), seed=0)
    obs, agent = np.zeros(3), np.full(2, 0.5)
    assert [person.supervise(obs, agent)[1] for _ in range(5)] == [False] * 5  # no danger: never unasked
    assert person.request() and not person.request()  # a second request while one is pending is ignored
    control = [person.supervise(obs, agent)[1] for _ in range(12)]
    assert control[:3] == [False] * 3 and control[3] is True  # 0.3 s at 10 Hz = 3 steps later
    assert sum(control) == 5  # then hands back after the usual 0.5 s of "recovered"
    assert person.takeovers == person.requested_takeovers == 1
