"""The last CoL stages in ``col_core.cycle``: a tiny full cycle, and a session's data in its buffers
(advantage switching on hand-made critics is tests/unit/test_full_cycle.py).

The full cycle here runs at a toy size (a few episodes, tens of updates) so that it completes in
seconds; whether evaluations and RL keep what the demonstrations taught is a benchmark
(docs/learning.md), not a test.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from col_core import cycle
from col_core.cycle import FullCycleConfig, Modality, run_full_cycle
from col_core.learn.bc import BCConfig
from col_core.learn.reward import RewardModelConfig

D, I, E, RL = Modality.DEMONSTRATION, Modality.INTERVENTION, Modality.EVALUATION, Modality.RL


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
    from col_core.learn.delay import shifted_pairs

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
    # R_E: each step with the person's action d = 3 steps later (delay compensation, 0.3 s)
    src, _ = shifted_pairs(t.episode, t.human, config.delay_steps)
    assert config.delay_steps == 3 and len(ac.learner.expert) == len(src) < session.human_samples
    assert len(ac.learner.agent) == len(t) + int(overridden.sum())
    stored = ac.learner.agent.sample_indices(np.arange(len(ac.learner.agent))).reward.numpy()
    assert (stored <= 0).all() and (stored[len(t):] < 0).any()  # R_I on the overridden proposals
    assert ac.learner.data.count("override") == int(overridden.sum())
