"""The ``col_core.cycle`` package's seams: the ``SwitchingFunction`` protocol and the one ``mean_se``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from col_core.bench.runner import mean_se
from col_core.cycle import (
    AdvantageSwitching,
    BudgetSwitching,
    EpisodeOutcome,
    ManualSwitching,
    Modality,
    PerformanceSwitching,
    SwitchingFunction,
)

D, I = Modality.DEMONSTRATION, Modality.INTERVENTION


def _advantage(obs, actions):
    return -np.ones(len(obs))  # the agent is always preferred


@pytest.mark.parametrize("switching", [ManualSwitching(), BudgetSwitching(), PerformanceSwitching(),
                                       AdvantageSwitching(_advantage, min_states=2)],
                         ids=lambda s: s.kind)
def test_every_kind_is_a_switching_function(switching):
    history = [EpisodeOutcome(D, True, 3, np.zeros((3, 15)), np.zeros((3, 4)))] * 2
    assert isinstance(switching, SwitchingFunction)
    assert switching.next_modality(D, history) in Modality
    reason = switching.reason(D, history)
    assert isinstance(reason, str) and reason


def test_reasons_name_their_kind():
    history = [EpisodeOutcome(D, True, 3, np.zeros((3, 15)), np.zeros((3, 4)))] * 2
    assert ManualSwitching().reason(D, history) == "manual"
    assert AdvantageSwitching(_advantage, min_states=2).reason(D, history) == \
        "advantage: mean A_H -1.000 over 6 human states (margin 0)"
    assert AdvantageSwitching(_advantage, window=4).reason(D, history).endswith("over 4 human states (margin 0)")
    assert "nan" in AdvantageSwitching(_advantage).reason(I, [EpisodeOutcome(I, False)])


def test_mean_se_hand_values():
    assert mean_se([1.0, 2.0, 3.0, 4.0]) == pytest.approx((2.5, math.sqrt(5 / 3) / 2))
    assert mean_se([76.25]) == (76.25, 0.0)  # one value: no spread
    assert mean_se(x for x in (2, 4)) == (3.0, 1.0)  # any iterable; std(ddof=1) = sqrt(2), / sqrt(2)
    m, se = mean_se(np.array([1, 1, 1]))
    assert (m, se) == (1.0, 0.0) and isinstance(m, float) and isinstance(se, float)
