"""Switching functions between the CoL's modalities (SPEC §1)."""

import pytest

from col_core.cycle import (BudgetSwitching, EpisodeOutcome, ManualSwitching, Modality, PerformanceSwitching,
                            make_switching)

D, I, A = Modality.DEMONSTRATION, Modality.INTERVENTION, Modality.AUTONOMOUS
E, RL = Modality.EVALUATION, Modality.RL


def hist(*items):
    return [EpisodeOutcome(m, s) for m, s in items]


def test_manual_never_switches():
    assert ManualSwitching().next_modality(D, hist(*[(D, True)] * 50)) is D


def test_budget_moves_on_when_spent():
    f = BudgetSwitching(demonstration_episodes=2, intervention_episodes=1, evaluation_episodes=2)
    assert f.next_modality(D, hist((D, False))) is D
    assert f.next_modality(D, hist((D, False), (D, False))) is I
    assert f.next_modality(I, hist((D, False), (D, False), (I, True))) is E
    assert f.next_modality(E, hist((I, True), (E, True))) is E
    assert f.next_modality(E, hist((I, True), (E, True), (E, False))) is RL
    assert f.next_modality(RL, hist(*[(RL, True)] * 30)) is RL  # RL is the last stage
    assert f.next_modality(A, hist((A, True))) is A  # picked by hand: no function leaves it
    assert f.reason(E, hist((I, True), (E, True), (E, False))) == "budget: 2 evaluation episodes"
    # only the episodes since the modality was entered count
    assert f.next_modality(D, hist((D, True), (I, True), (D, True))) is D


def test_performance_needs_a_full_window_at_the_threshold():
    f = PerformanceSwitching(window=3, threshold=2 / 3)
    assert f.next_modality(I, hist((I, True), (I, True))) is I
    assert f.next_modality(I, hist((I, True), (I, False), (I, True))) is E
    assert f.next_modality(E, hist((E, True), (E, False), (E, True))) is RL
    assert "2 of the last 3" in f.reason(E, hist((E, True), (E, False), (E, True)))
    assert f.next_modality(I, hist((I, False), (I, False), (I, True))) is I
    assert f.next_modality(I, hist((D, True), (D, True), (I, True))) is I


def test_make_switching_validates():
    assert make_switching("budget").kind == "budget"
    with pytest.raises(ValueError):
        make_switching("advantage")
    with pytest.raises(ValueError):
        PerformanceSwitching(threshold=1.5)
