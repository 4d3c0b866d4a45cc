"""The worker's actor-critic phase, its pure parts: label credit from the store, episode data and
its intervention reward, the phase's buffers and labels, live advantage switching on a given
estimate, and the version selection on hand scores."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.actor_critic import (ActorCriticPhase, ActorCriticSettings, VersionSelection, episode_data, episode_score,
                              stored_rewards)
from col_core.learn.reward import stored_label_credit
from tests.helpers import TINY_ACTOR_CRITIC as TINY
from tests.helpers import episode_row, label_row, metric_row, scored_episode, step_row


def test_stored_label_credit_spreads_a_press_and_weighs_replay_ranges():
    target, weight = stored_label_credit([(2, 5, 1.0, "live"), (4, 9, -1.0, "replay")], 8, replay_weight=0.5)
    np.testing.assert_allclose(weight, [0, 0, 0.25, 0.25, 0.75, 0.75, 0.5, 0.5])
    np.testing.assert_allclose(target, [0, 0, 1, 1, (0.25 - 0.5) / 0.75, (0.25 - 0.5) / 0.75, -1, -1])
    assert stored_label_credit([(9, 12, 1.0, "live")], 8)[1].sum() == 0  # past the end: nothing
    with pytest.raises(ValueError):
        stored_label_credit([], 3, replay_weight=-1)


def _steps(controllers, terminated_last=True):
    n = len(controllers)
    return [step_row(i, np.full(15, i, np.float32), np.full(4, 0.5, np.float32), np.full(4, -0.5, np.float32), c,
                     terminated=terminated_last and i == n - 1) for i, c in enumerate(controllers)]


def test_episode_data_links_steps_and_drops_a_cut_last_step():
    ep = episode_data(episode_row(1, "intervention"), _steps(["agent", "human", "human", "agent"]))
    np.testing.assert_array_equal(ep.next_obs[:3, 0], [1, 2, 3])
    assert ep.valid.all() and ep.done.tolist() == [0, 0, 0, 1]
    cut = episode_data(episode_row(2, "rl"), _steps(["agent"] * 3, terminated_last=False))
    assert cut.valid.tolist() == [True, True, False]
    # R_I: the overridden proposals (d = |0.5 - -0.5| * 2 / 4 = 0.5) and the agent step before them
    r_exec, r_prop = stored_rewards(ep, window_s=1.0)
    np.testing.assert_allclose(r_prop, [-0.5, -0.5, -0.5, 0.0])
    np.testing.assert_allclose(r_exec, [-0.5, 0.0, 0.0, 0.0])
    assert not stored_rewards(episode_data(episode_row(3, "demonstration"), _steps(["human"] * 3)))[1].any()


def test_delay_compensation_puts_the_persons_later_action_in_r_e_and_the_executed_steps_in_r():
    from dataclasses import replace

    from col_core.learn.bc import BC, BCConfig

    bc = BC(15, 4, BCConfig.realtime(), seed=0)
    ph = ActorCriticPhase(replace(TINY, delay_compensation=0.2), seed=0, bc_actor=bc.actor.state_dict())
    assert ph.delay_steps == 2  # 0.2 s at 10.5 Hz
    who = ["agent", "agent", "human", "human", "human", "agent", "human"]
    ep = episode_data(episode_row(1, "intervention"), _steps(who))
    ph.add_episode(ep)
    # (0 -> 2) is not a pair (step 1 was the agent's); (1 -> 3) and (2 -> 4) are: steps 2..4 the person's,
    # and step 6 answers step 4 only across the agent's step 5 (not a pair)
    assert len(ph.expert) == 2
    got = ph.expert.sample_indices([0, 1])
    np.testing.assert_array_equal(got.obs.numpy(), ep.obs[[1, 2]])
    np.testing.assert_array_equal(got.action.numpy(), ep.action[[3, 4]])
    np.testing.assert_array_equal(got.next_obs.numpy(), ep.next_obs[[1, 2]])  # t's own transition
    assert len(ph.agent) == len(who) + int(np.isfinite(ep.proposal).all(axis=1)[ep.human].sum())


def test_phase_buffers_and_labels():
    from col_core.learn.bc import BC, BCConfig

    bc = BC(15, 4, BCConfig.realtime(), seed=0)
    ph = ActorCriticPhase(TINY, seed=0, bc_actor=bc.actor.state_dict())
    ph.add_episode(episode_data(episode_row(1, "intervention"), _steps(["agent", "human", "human", "agent"])))
    ph.add_episode(episode_data(episode_row(1, "intervention"), _steps(["agent"] * 2)))  # same id: ignored
    assert len(ph.expert) == 2 and len(ph.agent) == 4 + 2  # executed steps + the two overridden proposals
    labels = [label_row(7, 1, "bad", 0, 1, "live"), label_row(8, 99, "good", 0, 1, "live")]
    assert ph.add_labels(labels) == 1  # episode 99 is not known yet: its label waits
    assert ph.add_labels(labels) == 0  # each label once
    assert ph.data.count("evaluation") == 2
    # the actor starts as the BC policy
    obs = np.zeros(15, np.float32)
    np.testing.assert_allclose(ph.algo.act(obs), bc.actor.act(obs), atol=1e-6)


def test_live_advantage_switching_reads_the_workers_estimate():
    from app.sim import LiveAdvantageSwitching
    from col_core.cycle import EpisodeOutcome, Modality

    D, I, E, RL = Modality.DEMONSTRATION, Modality.INTERVENTION, Modality.EVALUATION, Modality.RL
    estimate = {"row": None}
    f = LiveAdvantageSwitching(lambda: estimate["row"], margin=0.05, evaluation_episodes=2)
    h = [EpisodeOutcome(D, True)]
    assert f.next_modality(D, h) is D  # no estimate yet
    estimate["row"] = metric_row("human_advantage", -0.01)
    assert f.next_modality(D, h) is D  # within the margin
    estimate["row"] = metric_row("human_advantage", -0.2)
    assert f.next_modality(D, h) is I and f.next_modality(I, h) is E
    assert "-0.200" in f.reason(D, h)
    assert f.next_modality(E, [EpisodeOutcome(E, True)]) is E
    assert f.next_modality(E, [EpisodeOutcome(E, True)] * 2) is RL
    assert f.next_modality(RL, h) is RL
    estimate["row"] = metric_row("human_advantage", float("nan"))
    assert f.next_modality(D, h) is D


# ---------------------------------------------------------------------------- version selection
def _actor(value: float) -> dict:
    return {"w": torch.full((2,), value)}


def test_version_selection_keeps_a_version_only_on_its_own_episodes():
    sel = VersionSelection(block=2, tolerance=0.05)
    sel.start(1, _actor(1.0))
    assert sel.record(1, 0.8) is None  # the first champion flies its block
    assert sel.record(7, 0.0) is None and sel.record(1, None) is None  # another version, no score: nothing
    assert sel.record(1, 0.6) == "next" and sel.champion_score == pytest.approx(0.7)
    sel.candidate(2, _actor(2.0))
    assert sel.record(2, 0.7) is None
    assert sel.record(2, 0.64) == "next"  # 0.67 >= 0.7 - 0.05: kept
    assert sel.champion == 2 and sel.champion_score == pytest.approx(0.67)
    sel.candidate(3, _actor(3.0))
    sel.record(3, 0.5)
    assert sel.record(3, 0.6) == "revert"  # 0.55 < 0.62
    assert sel.champion == 2 and float(sel.champion_actor["w"][0]) == 2.0
    sel.candidate(4, sel.champion_actor, is_champion=True)  # the champion's weights again, as v4
    assert sel.champion == 4
    sel.record(4, 0.9)
    assert sel.record(4, 0.9) == "next"  # its new episodes join its record
    assert sel.champion_score == pytest.approx((0.7 + 0.64 + 0.9 + 0.9) / 4)
    assert [d["decision"] for d in sel.decisions] == ["champion", "kept", "rejected", "champion"]
    again = VersionSelection(block=2, tolerance=0.05)
    again.load_state_dict(sel.state_dict())
    assert again.state_dict() == sel.state_dict()
    assert sel.metrics()["champion_version"] == 4.0 and sel.metrics()["selection_rejected"] == 1.0
    with pytest.raises(ValueError):
        VersionSelection(block=0, tolerance=0.0)
    with pytest.raises(ValueError):
        ActorCriticSettings(select_tolerance=float("nan"))


def test_version_selection_flies_more_episodes_when_the_difference_is_small():
    sel = VersionSelection(block=2, tolerance=0.0, max_episodes=6, z=1.645)
    sel.start(1, _actor(1.0))
    sel.record(1, 0.9)
    assert sel.record(1, 0.8) == "next"  # the champion's record: 0.9, 0.8
    sel.candidate(2, _actor(2.0))
    sel.record(2, 0.1)
    assert sel.record(2, 0.0) == "revert"  # clearly worse after one block
    assert sel.decisions[-1]["episodes"] == 2
    sel.candidate(3, sel.champion_actor, is_champion=True)
    sel.record(3, 0.85), sel.record(3, 0.85)  # record 0.9, 0.8, 0.85, 0.85
    sel.candidate(4, _actor(4.0))
    decisions = [sel.record(4, x) for x in (0.8, 0.9, 0.86, 0.84)]
    assert decisions == [None, None, None, None]  # within the noise: it keeps flying
    assert sel.record(4, 0.9) is None and sel.record(4, 0.86) == "next"  # at 6 the sign decides: 0.86 >= 0.85
    assert sel.champion == 4 and sel.decisions[-1] == {"version": 4, "score": pytest.approx(0.86), "decision": "kept",
                                                       "champion_score": pytest.approx(0.85), "episodes": 6}
    # the setting reaches the phase, and the old rule is max_episodes = block
    assert VersionSelection(5, 0.0).max_episodes == 5
    with pytest.raises(ValueError):
        ActorCriticSettings(select_z=-1.0)


def test_episode_score_is_the_return_and_zero_after_a_takeover():
    assert episode_score(scored_episode()) == pytest.approx(0.8)
    assert episode_score(scored_episode(human=True)) == 0.0  # a person had to take over: the version erred
    assert episode_score(scored_episode(mode="intervention")) is None
    assert episode_score(scored_episode(outcome="aborted")) is None
    assert episode_score(scored_episode(version=None)) is None
    assert episode_score(scored_episode(ret=float("nan"))) is None


def test_pretraining_and_the_reward_fit_report_their_progress():
    from col_core.learn.bc import BC, BCConfig

    bc = BC(15, 4, BCConfig.realtime())
    ph = ActorCriticPhase(TINY, seed=0, bc_actor=bc.actor.state_dict())
    ph.add_episode(episode_data(episode_row(1, "intervention"), _steps(["agent", "human", "human", "agent"])))
    fit, train = [], []
    ph.pretrain(reward_progress=lambda d, n: fit.append((d, n)), progress=lambda d, n: train.append((d, n)))
    steps, pre = TINY.reward.fit_steps, TINY.col.pretrain_steps
    assert fit == [(i, steps) for i in range(1, steps + 1)] and train == [(i, pre) for i in range(1, pre + 1)]
    stopped = []  # a stopped loop reports only the steps it ran
    assert ph.train(10, should_stop=lambda: len(stopped) >= 3, progress=lambda d, n: stopped.append((d, n))) == 3
    assert stopped == [(1, 10), (2, 10), (3, 10)]


def test_an_evaluation_before_any_demonstration_trains_on_the_agents_steps_alone():
    # A run that starts in Evaluation: R_E is empty. Pre-training and training draw from R alone
    # instead of failing on the empty expert buffer (the worker used to crash and restart).
    from col_core.learn.bc import BC, BCConfig

    ph = ActorCriticPhase(TINY, seed=0, bc_actor=BC(15, 4, BCConfig.realtime()).actor.state_dict())
    ph.add_episode(episode_data(episode_row(1, "evaluation"), _steps(["agent"] * 6)))
    ph.add_labels([label_row(1, 1, "good", 0, 5, "replay")])
    ph.pretrain()
    assert ph.train(5) == 5 and np.isfinite(list(ph.loss.values())).all()
    assert len(ph.expert) == 0 and len(ph.agent) == 6
