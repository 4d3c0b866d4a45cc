"""The lander's take-over rule on hand-made observations: in danger, safe but not recovered,
recovered, the hysteresis gap between them, and its settings' validation."""

from __future__ import annotations

import numpy as np
import pytest

from col_core.pilots.base import TakeoverRule
from col_core.pilots.lunar import LunarTakeoverConfig, LunarTakeoverRule


def _obs(x=0.0, y=1.0, vx=0.0, vy=0.0, angle=0.0, rate=0.0, legs=(0.0, 0.0)) -> np.ndarray:
    return np.array([x, y, vx, vy, angle, rate, *legs], dtype=np.float32)


DANGER = {
    "tilted": _obs(angle=0.6),
    "spinning": _obs(angle=0.3, rate=1.0),  # 0.3 + 10 steps * 1.0 / 20 = 0.8 rad predicted
    "far off the pad": _obs(x=-0.7),
    "drifting away": _obs(x=0.4, vx=0.5),  # 0.4 + 50 steps * 0.01 * 0.5 = 0.65 predicted
    "falling, low": _obs(y=0.3, vy=-0.9),
    "free fall, high": _obs(y=0.9, vy=-1.3),
}


SAFE_NOT_RECOVERED = {  # neither: a person who took over keeps flying
    "hovering high, tilted 0.35": _obs(angle=0.35),
    "descending at the heuristic's pace": _obs(y=0.5, vy=-0.8),
    "beside the pad": _obs(x=0.45),
    "sliding": _obs(vx=0.4),
}


RECOVERED = {
    "hovering over the pad": _obs(y=0.8),
    "slow, slightly tilted, near the pad": _obs(x=0.2, y=0.5, vx=-0.2, vy=-0.25, angle=0.15),
    "landed, legs compressed": _obs(y=-0.01, legs=(1.0, 1.0)),
}


@pytest.mark.parametrize("name", DANGER)
def test_takeover_rule_in_danger(name):
    rule = LunarTakeoverRule()
    assert rule.in_danger(DANGER[name], step=0) and not rule.recovered(DANGER[name], step=0)


@pytest.mark.parametrize("name", SAFE_NOT_RECOVERED)
def test_takeover_rule_safe_but_not_recovered(name):
    rule = LunarTakeoverRule()
    obs = SAFE_NOT_RECOVERED[name]
    assert not rule.in_danger(obs, step=0) and not rule.recovered(obs, step=0)


@pytest.mark.parametrize("name", RECOVERED)
def test_takeover_rule_recovered(name):
    rule = LunarTakeoverRule()
    assert rule.recovered(RECOVERED[name], step=0) and not rule.in_danger(RECOVERED[name], step=0)


def test_takeover_rule_never_recovered_and_in_danger():
    # The hysteresis gap: handing back must never land in a state that grabs the stick again.
    rule = LunarTakeoverRule()
    assert isinstance(rule, TakeoverRule)
    rule.reset()
    rng = np.random.default_rng(0)
    scale = np.array([0.5, 0.8, 0.4, 0.6, 0.4, 0.6, 0.0, 0.0])
    obs = rng.normal(size=(5000, 8)) * scale + np.array([0, 0.6, 0, 0, 0, 0, 0, 0])
    recovered = [o for o in obs.astype(np.float32) if rule.recovered(o, step=0)]
    assert len(recovered) > 50  # the sample reaches the recovered set at all
    assert not any(rule.in_danger(o, step=0) for o in recovered)


@pytest.mark.parametrize(
    "bad",
    [
        {"recover_tilt": 0.5},
        {"recover_offset": 0.7},
        {"recover_speed": 0.5},
        {"brake_decel": 0.0},
        {"tilt_lookahead_steps": -1},
    ],
)
def test_takeover_config_rejects_overlapping_or_invalid_thresholds(bad):
    with pytest.raises(ValueError):
        LunarTakeoverConfig(**bad)
