"""Advantage switching in ``col_core.cycle`` on hand-made critics, and the full cycle's settings."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from torch import nn

from col_core.cycle import AdvantageSwitching, EpisodeOutcome, FullCycleConfig, Modality, critic_advantage

D, I, E, RL = Modality.DEMONSTRATION, Modality.INTERVENTION, Modality.EVALUATION, Modality.RL


class _Critic(nn.Module):
    """Q(s, a) = -||a - s[:2]||^2: the best action copies the first two state coordinates."""

    def forward(self, obs, action):
        return -((action - obs[:, :2]) ** 2).sum(-1)


class _Actor(nn.Module):
    def __init__(self, gain: float):
        super().__init__()
        self.gain = gain

    def forward(self, obs):
        return self.gain * obs[:, :2]


def _agent(gain: float):
    return SimpleNamespace(critic=_Critic(), actor=_Actor(gain), obs_dim=3, act_dim=2)


def _history(n=60, noise=0.3, modality=I, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 3)).astype(np.float32)
    human = obs[:, :2] + noise * rng.normal(size=(n, 2)).astype(np.float32)
    return [EpisodeOutcome(modality, True, n, human_obs=obs, human_actions=human)]


def test_critic_advantage_is_q_of_the_human_minus_q_of_the_policy():
    obs = np.array([[1.0, 0.0, 0.0]], np.float32)
    a_h = np.array([[0.0, 0.0]], np.float32)
    # perfect agent: Q(s, pi(s)) = 0, Q(s, a_H) = -1
    np.testing.assert_allclose(critic_advantage(_agent(1.0))(obs, a_h), [-1.0])
    # agent that outputs 0: the same action as the human, no advantage either way
    np.testing.assert_allclose(critic_advantage(_agent(0.0))(obs, a_h), [0.0])


def test_advantage_switching_moves_on_once_the_agent_beats_the_human():
    good_agent = AdvantageSwitching(critic_advantage(_agent(1.0)), min_states=50)
    assert good_agent.human_advantage(_history()) < 0
    assert good_agent.next_modality(D, _history(modality=D)) is I
    assert good_agent.next_modality(I, _history()) is E
    weak_agent = AdvantageSwitching(critic_advantage(_agent(0.0)), min_states=50)
    assert weak_agent.human_advantage(_history()) > 0  # the human's actions are worth more
    assert weak_agent.next_modality(I, _history()) is I


def test_advantage_switching_needs_enough_states_and_beats_the_margin():
    f = AdvantageSwitching(critic_advantage(_agent(1.0)), min_states=100)
    assert f.next_modality(I, _history(n=60)) is I  # 60 < 100 human states
    assert f.next_modality(I, _history(n=60) + _history(n=60, seed=1)) is E  # recent episodes pooled
    gap = -f.human_advantage(_history(n=200))  # ~ 2 * 0.3^2
    assert f.next_modality(I, _history(n=200)) is E
    strict = replace(f, margin=2 * gap)
    assert strict.next_modality(I, _history(n=200)) is I
    # no human states at all (e.g. evaluations only), and the later modalities stay put
    assert f.next_modality(I, [EpisodeOutcome(I, True)]) is I
    assert f.next_modality(E, _history(n=200)) is E and f.next_modality(RL, _history(n=200)) is RL
    with pytest.raises(ValueError):
        AdvantageSwitching(critic_advantage(_agent(1.0)), margin=-1.0)


def test_advantage_switching_uses_only_the_recent_window():
    f = AdvantageSwitching(critic_advantage(_agent(1.0)), window=50, min_states=50)
    old_bad_agent_like = _history(n=200, noise=0.0)  # human = optimum: A_H = 0, no switch alone
    assert f.next_modality(I, old_bad_agent_like) is I
    assert f.next_modality(I, old_bad_agent_like + _history(n=50, seed=2)) is E


def test_full_cycle_config_is_validated():
    with pytest.raises(ValueError):
        FullCycleConfig(demo_episodes=0)
    with pytest.raises(ValueError):
        FullCycleConfig(rl_episodes=-1)
    assert FullCycleConfig(demo_episodes=1, intervention_episodes=0, evaluation_episodes=2,
                           rl_episodes=1).schedule() == [D, E, E, RL]
