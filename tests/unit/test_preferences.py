"""The simulated preference teacher, the Bradley-Terry loss and the uncertainty queue, on hand values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from col_core.learn.preferences import (
    PreferenceData,
    PreferenceRewardModel,
    PreferenceRewardConfig,
    preference_loss,
    segment_returns,
    select_pairs,
    uncertainty_scores,
)
from col_core.pilots.preference_teacher import (
    TEACHERS,
    PreferenceTeacher,
    TeacherConfig,
    discounted_return,
    landing_rewards,
    preference_probability,
    segment_scale,
    teacher_answer,
)


class FixedRng:
    """A generator whose draws are given (choice, then mistake)."""

    def __init__(self, *draws):
        self.draws = list(draws)

    def random(self):
        return self.draws.pop(0)


# ----------------------------------------------------------------------------- teacher
def test_myopic_return_weights_the_last_step_most():
    assert discounted_return([1.0, 2.0, 3.0], 1.0) == 6.0
    assert discounted_return([1.0, 2.0, 3.0], 0.5) == pytest.approx(0.25 * 1 + 0.5 * 2 + 3)


def test_myopia_can_reverse_a_preference():
    early, late = [2.0, 0.0, 0.0], [0.0, 0.0, 1.5]  # A has the larger return, B's comes last
    assert preference_probability(early, late, math.inf, 1.0) == 1.0
    assert preference_probability(early, late, math.inf, 0.5) == 0.0  # 0.5 < 1.5


def test_bradley_terry_probability_on_hand_values():
    assert preference_probability([1.0], [0.0], beta=1.0) == pytest.approx(1 / (1 + math.exp(-1)))
    assert preference_probability([1.0], [0.0], beta=2.0, scale=2.0) == pytest.approx(1 / (1 + math.exp(-1)))
    assert preference_probability([0.0], [0.0], beta=math.inf) == 0.5


def test_oracle_answers_the_larger_return_and_same_on_a_tie():
    rng = np.random.default_rng(0)
    assert teacher_answer([1.0, 1.0], [0.5, 0.5], TEACHERS["oracle"], rng) == "a"
    assert teacher_answer([0.0], [0.3], TEACHERS["oracle"], rng) == "b"
    assert teacher_answer([0.2, 0.1], [0.1, 0.2], TEACHERS["oracle"], rng) == "same"


def test_rational_choice_follows_the_draw():
    c = TeacherConfig(beta=1.0)  # P(A) = sigmoid(1) = 0.731
    assert teacher_answer([1.0], [0.0], c, FixedRng(0.70, 0.9)) == "a"
    assert teacher_answer([1.0], [0.0], c, FixedRng(0.75, 0.9)) == "b"


def test_mistake_flips_the_answer():
    c = TeacherConfig(mistake_rate=0.1)
    assert teacher_answer([1.0], [0.0], c, FixedRng(0.5, 0.05)) == "b"
    assert teacher_answer([1.0], [0.0], c, FixedRng(0.5, 0.2)) == "a"


def test_skip_when_both_returns_are_below_the_threshold():
    c = TeacherConfig(skip_rate=0.5)
    assert teacher_answer([0.2], [0.4], c, FixedRng(0.0, 0.9), scale=1.0) == "skip"
    assert teacher_answer([0.2], [0.6], c, FixedRng(0.0, 0.9), scale=1.0) == "b"
    assert teacher_answer([0.2], [0.6], c, FixedRng(0.0, 0.9), scale=2.0) == "skip"  # threshold 1.0


def test_equal_margin_answers_same_even_after_a_mistake():
    c = TeacherConfig(equal_rate=0.1, mistake_rate=1.0)
    assert teacher_answer([1.0], [0.95], c, FixedRng(0.0, 0.0)) == "same"
    assert teacher_answer([1.0], [0.85], c, FixedRng(0.0, 0.0)) == "b"  # flipped from a


def test_noisy_teacher_agrees_at_its_rate_and_is_seeded():
    t1, t2 = PreferenceTeacher("noisy", seed=3), PreferenceTeacher("noisy", seed=3)
    answers = [t1.answer([0.5], [0.0]) for _ in range(4000)]
    assert answers == [t2.answer([0.5], [0.0]) for _ in range(4000)]
    assert np.mean([a == "a" for a in answers]) == pytest.approx(1 / (1 + math.exp(-1.0)), abs=0.025)


@pytest.mark.parametrize("bad", [dict(beta=0.0), dict(beta=float("nan")), dict(gamma=0.0), dict(gamma=1.5),
                                 dict(mistake_rate=-0.1), dict(skip_rate=2.0), dict(equal_rate=float("nan"))])
def test_teacher_config_refuses_bad_knobs(bad):
    with pytest.raises(ValueError):
        TeacherConfig(**bad)


def test_teacher_refuses_empty_or_nan_clips():
    with pytest.raises(ValueError):
        teacher_answer([], [1.0], TEACHERS["oracle"], np.random.default_rng(0))
    with pytest.raises(ValueError):
        teacher_answer([np.nan], [1.0], TEACHERS["oracle"], np.random.default_rng(0))


def test_landing_rewards_are_progress_plus_the_sparse_reward():
    obs = np.zeros((3, 15))
    obs[:, 2] = [3.52, 2.52, 2.52]  # 2 m above the pad, then 1 m
    obs[2, 0] = 1.0  # then 1 m to the side as well
    r = landing_rewards(obs, [0.0, 0.5])
    assert r == pytest.approx([1.0, 0.5 + 1.0 - math.sqrt(2.0)])
    assert segment_scale([1.0, -3.0]) == 2.0


# ----------------------------------------------------------------------------- loss
def test_segment_returns_sum_per_segment():
    r = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert segment_returns(r, torch.tensor([0, 0, 1, 1]), 3).tolist() == [3.0, 7.0, 0.0]


def test_preference_loss_on_hand_values():
    ra, rb = torch.tensor([2.0, 0.0, 1.0, 0.0]), torch.tensor([1.0, 1.0, 1.0, 3.0])
    target = torch.tensor([1.0, 0.0, 0.5, 1.0])
    loss, m = preference_loss(ra, rb, target)
    sig = lambda x: 1 / (1 + math.exp(-x))
    hand = -(math.log(sig(1)) + math.log(1 - sig(-1)) + math.log(0.5) + math.log(sig(-3))) / 4
    assert float(loss) == pytest.approx(hand, rel=1e-6)
    assert m["accuracy"] == pytest.approx(2 / 3)  # the "same" pair is not counted


def test_same_answer_pulls_returns_together():
    ra = torch.tensor([2.0], requires_grad=True)
    rb = torch.tensor([0.0], requires_grad=True)
    loss, _ = preference_loss(ra, rb, torch.tensor([0.5]))
    loss.backward()
    assert ra.grad.item() > 0 > rb.grad.item()  # descent lowers A and raises B


def test_model_learns_which_clip_is_better():
    rng = np.random.default_rng(0)
    data = PreferenceData(2, 1)
    for _ in range(60):  # the true reward is obs[0]; clips of 5 steps
        oa, ob = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
        data.add(oa, np.zeros((5, 1)), ob, np.zeros((5, 1)), "a" if oa[:, 0].sum() > ob[:, 0].sum() else "b")
    assert not data.add(oa, np.zeros((5, 1)), ob, np.zeros((5, 1)), "skip") and len(data) == 60
    m = PreferenceRewardModel(2, 1, PreferenceRewardConfig(fit_steps=300), seed=0)
    fit = m.fit(data)
    assert fit["accuracy"] > 0.9
    assert m(np.array([2.0, 0.0]), np.zeros(1)) > m(np.array([-2.0, 0.0]), np.zeros(1))
    again = PreferenceRewardModel.from_state_dict(m.state_dict())
    assert np.allclose(again(oa, np.zeros((5, 1))), m(oa, np.zeros((5, 1))))


def test_preference_data_refuses_bad_clips():
    data = PreferenceData(2, 1)
    with pytest.raises(ValueError):
        data.add(np.zeros((3, 2)), np.zeros((3, 1)), np.zeros((3, 2)), np.zeros((3, 1)), "maybe")
    with pytest.raises(ValueError):
        data.add(np.zeros((3, 3)), np.zeros((3, 1)), np.zeros((3, 2)), np.zeros((3, 1)), "a")
    with pytest.raises(ValueError):
        data.add(np.full((3, 2), np.nan), np.zeros((3, 1)), np.zeros((3, 2)), np.zeros((3, 1)), "a")


# ----------------------------------------------------------------------------- queue
def test_single_model_scores_nearest_half_first():
    s = uncertainty_scores([3.0, 0.1, -1.0], [0.0, 0.0, 0.0])
    assert s[1] > s[2] > s[0]
    assert s[1] == pytest.approx(1 - abs(2 / (1 + math.exp(-0.1)) - 1))
    assert select_pairs(s, 2).tolist() == [1, 2]


def test_ensemble_scores_by_disagreement():
    # pair 0: members agree (both sure A); pair 1: they disagree; pair 2: both say 0.5
    ra = np.array([[3.0, 3.0, 0.0], [3.0, -3.0, 0.0]])
    rb = np.zeros((2, 3))
    s = uncertainty_scores(ra, rb)
    assert s[0] == 0.0 and s[2] == 0.0 and s[1] > 0.4
    assert select_pairs(s, 3).tolist() == [1, 0, 2]  # ties: lower index first


def test_queue_refuses_bad_input():
    with pytest.raises(ValueError):
        uncertainty_scores([[1.0, 2.0]], [[1.0]])
    with pytest.raises(ValueError):
        uncertainty_scores([np.nan], [0.0])
    with pytest.raises(ValueError):
        select_pairs([1.0], -1)
