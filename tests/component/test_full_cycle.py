"""The last CoL stages in ``col_core.cycle``: advantage switching and a tiny full cycle.

The full cycle here runs at a toy size (a few episodes, tens of updates) so that it completes in
seconds; whether evaluations and RL keep what the demonstrations taught is a benchmark
(docs/learning.md), not a test.
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

from col_core import cycle
from col_core.cycle import (
    AdvantageSwitching,
    EpisodeOutcome,
    FullCycleConfig,
    Modality,
    critic_advantage,
    run_full_cycle,
)
from col_core.learn.bc import BCConfig
from col_core.learn.reward import RewardModelConfig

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


def tiny_config(**kw) -> FullCycleConfig:
    base = FullCycleConfig(
        demo_episodes=1, intervention_episodes=1, evaluation_episodes=1, rl_episodes=1, eval_episodes=2,
        bc=replace(BCConfig.realtime(), max_updates=20),
        col=replace(cycle.cycle_col(), pretrain_steps=20, batch_size=64, buffer_size=5000),
        updates_per_step=0.1, reward=RewardModelConfig(fit_steps=20, batch_size=64), refit_steps=10)
    return replace(base, **kw)


@pytest.fixture(scope="module")
def tiny():
    rows = []
    result = run_full_cycle(tiny_config(), log=rows.append)
    return result, rows


def test_tiny_full_cycle_reports_a_success_rate_per_stage(tiny):
    result, rows = tiny
    assert [s.stage for s in result.stages] == ["demonstration", "intervention", "evaluation", "rl"]
    assert rows == result.stages  # logged as they were measured
    for s in result.stages:
        assert 0.0 <= s.success_rate <= 1.0 and s.episodes == 1 and s.wall_s >= 0
    assert set(result.success()) == {"demonstration", "intervention", "evaluation", "rl"}
    assert result.baseline == result.success()["intervention"]
    demo, inter, ev, rl = result.stages
    assert 0 < demo.human_samples <= inter.human_samples == ev.human_samples == rl.human_samples
    assert ev.labels == rl.labels == result.label_stats["live_labels"] > 0  # RL gets no labels
    assert inter.updates == 0 < ev.updates < rl.updates
    assert np.isnan(inter.human_advantage) and np.isfinite(ev.human_advantage)
    assert np.isfinite(result.pretrain_advantage)
    assert result.label_stats["episode_labels"] == 1
    assert result.reward_fits[-1]["updates"] == 20 + 10  # first fit, one refit per evaluated episode


def test_tiny_full_cycle_is_deterministic(tiny):
    result, _ = tiny
    again = run_full_cycle(tiny_config())
    strip = lambda stages: repr([replace(s, wall_s=0.0) for s in stages])
    assert strip(again.stages) == strip(result.stages)
    for k, v in result.actor_critic["actor"].items():
        torch.testing.assert_close(again.actor_critic["actor"][k], v, rtol=0, atol=0)


def test_session_data_feeds_the_buffers_with_the_intervention_reward():
    config = tiny_config()
    session = cycle.run_session(cycle.SessionConfig(condition="col", episodes=2, gusts=False, bc=config.bc),
                                config.schedule()[:2])
    t = session.trajectory
    assert len(t) == sum(r.steps for r in session.records) and t.human.sum() == session.human_samples
    overridden = t.human & np.isfinite(session.agent_actions).all(axis=1)
    assert overridden.any()  # a 20-update policy gets taken over
    ac = cycle._actor_critic(config, session)
    # the actor starts as the session's policy
    np.testing.assert_array_equal(ac.learner.algo.act(t.obs[0]), cycle.load_policy(session.final_model).act(t.obs[0]))
    cycle._load_session(ac, session)
    assert len(ac.learner.expert) == session.human_samples
    assert len(ac.learner.agent) == len(t) + int(overridden.sum())
    stored = ac.learner.agent.sample_indices(np.arange(len(ac.learner.agent))).reward.numpy()
    assert (stored <= 0).all() and (stored[len(t):] < 0).any()  # R_I on the overridden proposals
    assert ac.learner.data.count("override") == int(overridden.sum())


def test_full_cycle_config_is_validated():
    with pytest.raises(ValueError):
        FullCycleConfig(demo_episodes=0)
    with pytest.raises(ValueError):
        FullCycleConfig(rl_episodes=-1)
    assert FullCycleConfig(demo_episodes=1, intervention_episodes=0, evaluation_episodes=2,
                           rl_episodes=1).schedule() == [D, E, E, RL]
