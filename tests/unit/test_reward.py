"""Credit assignment of live labels, the intervention reward R_I, the human reward model R_H and
the reward hook (``col_core.learn.reward``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from col_core.learn.buffers import ExpertBuffer
from col_core.learn.reward import (
    CreditConfig,
    RelabelledSampler,
    RewardData,
    RewardModel,
    RewardModelConfig,
    add_evaluations,
    credit_weights,
    episode_credit,
    human_reward,
    intervention_reward,
    label_credit,
)

# At 1 Hz the window edges fall on whole steps, so the weights are easy to write down.
ONE_HZ = CreditConfig(delay_min=1.0, delay_max=3.0, control_hz=1.0)


def test_uniform_credit_covers_the_window_before_the_press():
    w = credit_weights(10, 12, ONE_HZ)
    # Step i spans delays [(10 - i - 1), (10 - i)] s: steps 7 and 8 lie inside [1, 3] s.
    expected = np.zeros(12)
    expected[[7, 8]] = 0.5
    np.testing.assert_allclose(w, expected)
    assert w[10:].sum() == 0  # never the press step or later


def test_credit_at_10_5_hz_spans_0_3_to_1_5_s():
    c = CreditConfig()
    w = credit_weights(40, 60, c)
    assert w.sum() == pytest.approx(1.0)
    nonzero = np.flatnonzero(w > 0)
    # delay 0.3 s = 3.15 steps, 1.5 s = 15.75 steps: steps 40-16 .. 40-4 are credited.
    assert nonzero.min() == 40 - 16 and nonzero.max() == 40 - 4
    inner = w[40 - 15: 40 - 4]
    np.testing.assert_allclose(inner, 1 / 10.5 / 1.2)  # full steps get dt / window
    assert 0 < w[40 - 16] < inner[0] and 0 < w[40 - 4] < inner[0]  # partial overlaps at the edges


def test_credit_near_the_start_loses_the_part_before_step_0_and_allows_late_presses():
    early = credit_weights(2, 10, ONE_HZ)
    np.testing.assert_allclose(early, [0.5] + [0.0] * 9)  # step -1's half is gone
    late = credit_weights(12, 10, ONE_HZ)  # pressed two steps after the episode ended
    np.testing.assert_allclose(late[[9]], [0.5])
    assert late.sum() == pytest.approx(0.5)


def test_gamma_credit_is_normalised_and_peaks_early():
    c = CreditConfig(delay_min=0.0, delay_max=2.0, shape="gamma", control_hz=10.0)
    w = credit_weights(30, 40, c)
    assert w.sum() == pytest.approx(1.0)
    # gamma(2, 0.28): mode at 0.28 s, i.e. the steps 2-3 before the press carry most credit.
    assert int(np.argmax(w)) in (27, 28)
    assert w[10:20].sum() < w[20:30].sum()


def test_label_credit_averages_overlapping_labels():
    target, weight = label_credit([(10, 1), (11, -1)], 12, ONE_HZ)
    # step 8 is credited by both presses (0.5 each), step 7 by the first, step 9 by the second.
    np.testing.assert_allclose(weight[[7, 8, 9]], [0.5, 1.0, 0.5])
    np.testing.assert_allclose(target[[7, 8, 9]], [1.0, 0.0, -1.0])
    assert target[:7].tolist() == [0.0] * 7


def test_episode_credit_covers_the_last_seconds():
    np.testing.assert_allclose(episode_credit(5, last_s=2.0, weight=0.5, control_hz=1.0), [0, 0, 0, 0.5, 0.5])
    np.testing.assert_allclose(episode_credit(3, last_s=None, weight=1.0), [1, 1, 1])


def test_intervention_reward_on_hand_made_episode():
    agent = np.zeros((8, 2))
    human_act = np.zeros((8, 2))
    human = np.zeros(8, dtype=bool)
    human[4:6] = True
    human_act[4] = [1.0, 1.0]  # d = sqrt(2) / (2 sqrt(2)) = 0.5
    human_act[5] = [2.0, 0.0]  # d = 2 / (2 sqrt(2)) = 0.707...
    r = intervention_reward(agent, human_act, human, window_s=2.0, control_hz=1.0)
    np.testing.assert_allclose(r, [0, 0, -0.5, -0.5, -0.5, -1 / np.sqrt(2), 0, 0])


def test_intervention_reward_is_zero_without_take_over_and_bounded():
    rng = np.random.default_rng(0)
    a, h = rng.uniform(-1, 1, (20, 4)), rng.uniform(-1, 1, (20, 4))
    assert not intervention_reward(a, h, np.zeros(20, bool)).any()
    full = intervention_reward(a, h, np.ones(20, bool))
    assert (full <= 0).all() and (full >= -1).all()
    corner = intervention_reward(-np.ones((1, 4)), np.ones((1, 4)), np.ones(1, bool))
    np.testing.assert_allclose(corner, [-1.0])  # opposite corners of the stick box


def test_intervention_reward_overlapping_windows_take_the_larger_penalty():
    agent, human_act = np.zeros((6, 1)), np.zeros((6, 1))
    human = np.array([False, True, False, True, False, False])
    human_act[1], human_act[3] = 0.4, 1.6  # d = 0.2, 0.8
    r = intervention_reward(agent, human_act, human, window_s=1.0, control_hz=1.0)
    np.testing.assert_allclose(r, [-0.2, -0.2, -0.8, -0.8, 0, 0])
    # 3 s: step 0 lies before both take-overs; the earlier take-over's own step keeps its R_I.
    r = intervention_reward(agent, human_act, human, window_s=3.0, control_hz=1.0)
    np.testing.assert_allclose(r, [-0.8, -0.2, -0.8, -0.8, 0, 0])


def test_intervention_reward_rejects_bad_input():
    with pytest.raises(ValueError):
        intervention_reward(np.zeros((3, 2)), np.zeros((3, 3)), np.ones(3, bool))
    with pytest.raises(ValueError):
        intervention_reward(np.full((2, 2), np.nan), np.zeros((2, 2)), np.ones(2, bool))


def _separable(n=400, seed=0):
    """Good iff the action points the same way as the state's first coordinate."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)
    labels = np.where(np.sign(obs[:, 0]) == np.sign(act[:, 0]), 1.0, -1.0)
    return obs, act, labels


def test_reward_model_fits_separable_data_and_round_trips():
    obs, act, labels = _separable()
    model = RewardModel(3, 1, RewardModelConfig(hidden=(32, 32), fit_steps=600, batch_size=64), seed=0)
    metrics = model.fit(obs, act, labels, np.ones(len(labels)))
    assert metrics["accuracy"] > 0.9
    test_obs, test_act, test_labels = _separable(seed=1)
    r = model(test_obs, test_act)
    assert r.shape == (400,) and (np.abs(r) <= 1).all()
    assert np.mean(np.sign(r) == test_labels) > 0.85
    assert isinstance(model(test_obs[0], test_act[0]), np.floating)
    again = RewardModel.from_state_dict(model.state_dict())
    np.testing.assert_array_equal(again(test_obs, test_act), r)


def test_reward_model_weights_decide_conflicting_labels():
    obs = np.zeros((2, 1), np.float32)
    act = np.zeros((2, 1), np.float32)
    model = RewardModel(1, 1, RewardModelConfig(hidden=(8,), lr=1e-2, fit_steps=300, batch_size=64, weight_decay=0), seed=0)
    model.fit(obs, act, [1.0, -1.0], [3.0, 1.0])  # p(good) -> 3 / 4, r -> 2 * 0.75 - 1
    assert model(obs[0], act[0]) == pytest.approx(0.5, abs=0.1)
    with pytest.raises(ValueError):
        model.fit(obs, act, [2.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError):
        model.fit(obs, act, [1.0, 1.0], [0.0, 0.0])


def test_reward_data_keeps_sources_and_drops_zero_weights():
    data = RewardData(2, 1)
    data.add(np.ones((3, 2)), np.zeros((3, 1)), 1.0, 1.0, "demonstration")
    add_evaluations(data, np.zeros((12, 2)), np.zeros((12, 1)), [(10, 1)], -1, ONE_HZ, episode_last_s=2.0,
                    episode_weight=0.5)
    assert data.count("demonstration") == 3
    assert data.count("evaluation") == 2  # the two credited steps only
    assert data.count("outcome") == 2  # the last 2 s at 1 Hz
    o, _a, y, w, src = data.arrays()
    assert len(o) == len(y) == len(w) == len(src) == 7 and (w > 0).all()
    with pytest.raises(ValueError):
        data.add(np.ones((1, 2)), np.zeros((1, 1)), 1.0, 1.0, "guess")


def test_relabelled_sampler_adds_r_h_to_the_stored_reward():
    buf = ExpertBuffer(3, 1, seed=0)
    obs, act, _labels = _separable(64)
    stored = np.full(64, -0.25, np.float32)
    buf.add_batch(obs, act, stored, obs, np.zeros(64))
    model = RewardModel(3, 1, RewardModelConfig(hidden=(16,)), seed=0)
    batch = RelabelledSampler(buf, human_reward(model)).sample(16)
    expected = model(batch.obs.numpy(), batch.action.numpy()) - 0.25
    np.testing.assert_allclose(batch.reward.numpy(), expected, rtol=1e-5, atol=1e-6)
    assert batch.reward.dtype == torch.float32 and not batch.reward.requires_grad
