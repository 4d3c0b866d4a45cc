"""The sequential test that judges a new version against the kept one, on hand scores."""

import numpy as np
import pytest

from col_core.learn.selection import KEPT, REJECTED, SequentialTest, error_rates, landing_scores


def test_it_decides_only_at_block_ends_and_clear_differences():
    t = SequentialTest(block=5, max_episodes=20, z=1.645, min_sd=0.1)
    champion = [0.9, 0.8, 0.95, 0.85, 0.9]
    assert t.decide([0.1] * 4, champion) is None  # not a whole block yet
    assert t.decide([0.1] * 5, champion) == REJECTED  # d = -0.78, se = 0.063
    assert t.decide([0.9] * 5, [0.1] * 5) == KEPT
    # a small difference: more episodes, until the sign decides at max_episodes
    close = [0.86, 0.85, 0.88, 0.85, 0.86]  # mean 0.86 against 0.88: d = -0.02, se = 0.063
    assert t.decide(close, champion) is None
    assert t.decide(close * 3, champion) is None
    assert t.decide(close * 4, champion) == REJECTED  # at max_episodes the sign decides
    assert t.decide([0.9] * 20, champion) == KEPT


def test_hand_difference_and_standard_error():
    t = SequentialTest(min_sd=0.0)
    d, se = t.difference([1.0, 0.0], [0.5, 0.5, 0.5])
    assert d == pytest.approx(0.0)
    assert se == pytest.approx(np.sqrt(0.5 / 2))  # sample variance 0.5, the champion's 0
    d, se = SequentialTest(min_sd=0.1, tolerance=0.02).difference([0.5] * 4, [0.6] * 4)
    assert d == pytest.approx(-0.08) and se == pytest.approx(np.sqrt(2 * 0.01 / 4))


def test_no_record_keeps_and_bad_settings_are_refused():
    assert SequentialTest().decide([0.2] * 5, []) == KEPT
    for bad in ({"block": 0}, {"max_episodes": 3}, {"z": -1}, {"tolerance": float("nan")}):
        with pytest.raises(ValueError):
            SequentialTest(**bad)


def test_the_sequential_test_keeps_the_worse_version_less_often_than_one_block():
    worse, better = landing_scores(0.5), landing_scores(0.9)
    one_block = error_rates(SequentialTest(block=5, max_episodes=5, z=0.0), worse, better, trials=400, seed=1)
    sequential = error_rates(SequentialTest(), worse, better, trials=400, seed=1)
    assert sequential["keeps_worse"] < one_block["keeps_worse"]
    assert sequential["episodes_keeps_worse"] > 5.0  # it paid with more episodes
