"""The simulated human's and the take-over rule's pure parts on the quadrotor task: reaction delay,
unsteady hands, take-over with hysteresis, the rule on hand-made observations (the pilots flying
the task are tests/component/test_pilots.py)."""

from __future__ import annotations

import numpy as np

from col_core.pilots import QuadrotorTakeoverConfig, QuadrotorTakeoverRule, SimulatedHuman
from col_core.pilots.human import HumanConfig


class _EchoPilot:
    """Returns the first four observation values: makes the human's delay visible."""

    def reset(self, seed=None):
        pass

    def act(self, obs, prev_action=None):
        return np.asarray(obs[:4], np.float32)


def _quiet(**kw):
    return HumanConfig(noise_std=0.0, tremor_std=0.0, **kw)


def test_human_reacts_to_what_it_saw_reaction_delay_ago():
    human = SimulatedHuman(_EchoPilot(), 4, _quiet(reaction_delay=0.3))
    assert human.config.delay_steps == 3
    obs = [np.full(15, i / 100, np.float32) for i in range(10)]
    actions = [human.act(o) for o in obs]
    for t in range(3, 10):
        np.testing.assert_allclose(actions[t], obs[t - 3][:4])
    np.testing.assert_allclose(actions[0], obs[0][:4])  # before 0.3 s it has only seen the first frame


def test_human_hands_are_unsteady_but_not_wild():
    human = SimulatedHuman(_EchoPilot(), 4, HumanConfig(reaction_delay=0.0), seed=0)
    err = np.array([human.act(np.zeros(15, np.float32)) for _ in range(5000)])
    assert 0.05 < err.std() < 0.15
    lag1 = np.corrcoef(err[1:, 0], err[:-1, 0])[0, 1]
    assert lag1 > 0.6  # a slowly wandering hand, not white noise
    assert np.all(np.abs(err) <= 1.0)


class _ThresholdRule:
    def reset(self):
        pass

    def in_danger(self, obs, step):
        return obs[0] > 1.0

    def recovered(self, obs, step):
        return obs[0] < 0.5


def test_takeover_follows_the_rule_with_delay_and_handback_hysteresis():
    human = SimulatedHuman(_EchoPilot(), 4, _quiet(reaction_delay=0.2, handback_hold=0.3), _ThresholdRule())
    xs = [0.0] * 5 + [2.0] * 5 + [0.0] * 12
    control = []
    for x in xs:
        obs = np.zeros(15, np.float32)
        obs[0] = x
        action, in_control = human.supervise(obs, np.full(4, -0.5, np.float32))
        control.append(in_control)
        if not in_control:
            np.testing.assert_allclose(action, -0.5)  # the agent's proposal is executed
    # Danger appears at step 5 and is seen 2 steps later; recovery appears at step 10, is seen
    # at 12, and the person lets go on its third consecutive recovered look (step 14).
    assert control == [False] * 7 + [True] * 7 + [False] * 8
    assert human.takeovers == 1


def test_takeover_rule_on_hand_made_observations():
    rule = QuadrotorTakeoverRule()
    obs = np.zeros(15, np.float32)
    obs[2] = 1.52 + 5.0  # 5 m above the pad, right over it, still
    assert not rule.in_danger(obs, 10)
    start_corner = obs.copy()
    start_corner[:2] = 3.0  # the farthest start: watch, do not grab yet
    assert not rule.in_danger(start_corner, 10)
    far = obs.copy()
    far[0] = 5.5
    assert rule.in_danger(far, 10)
    leaving = start_corner.copy()
    leaving[6:8] = 0.6  # moving away from the pad at 0.85 m/s
    assert rule.in_danger(leaving, 10)
    approaching = start_corner.copy()
    approaching[6:8] = -0.6
    assert not rule.in_danger(approaching, 10)
    late = obs.copy()
    assert rule.in_danger(late, 450)
    miss = obs.copy()
    miss[2] = 1.52 + 1.0
    miss[8] = -1.0  # 1 s to touchdown ...
    miss[6] = 1.5  # ... drifting 1.5 m/s: misses by 1.5 m
    rule.reset()  # a new episode: the perceived velocity starts from what is seen first
    assert rule.in_danger(miss, 10)
    near_miss = miss.copy()
    near_miss[6] = 0.8  # misses by 0.8 m: outside the pad, but not the clear miss a person grabs for
    rule.reset()
    assert not rule.in_danger(near_miss, 10)
    assert rule.recovered(obs, 10) and not rule.recovered(far, 10)


def _descending(vx: float, height: float = 1.0, vz: float = -1.0) -> np.ndarray:
    obs = np.zeros(15, np.float32)
    obs[2], obs[6], obs[8] = 1.52 + height, vx, vz
    return obs


def test_takeover_rule_judges_the_perceived_velocity_not_a_gusts_jolt():
    rule = QuadrotorTakeoverRule()
    for step in range(10):  # a steady descent straight onto the pad
        assert not rule.in_danger(_descending(0.0), step)
    # One step's jolt to 2 m/s sideways (a gust): extrapolated as is it would miss by 2 m, but
    # low-passed over 1 s it is 0.1 x 2 = 0.2 m/s, a 0.2 m miss: no take-over.
    assert not rule.in_danger(_descending(2.0), 10)
    # The same drift held for 2 s is perceived (1 - e^-2 = 86 %, 1.7 m/s): take-over.
    assert any(rule.in_danger(_descending(2.0), step) for step in range(11, 32))
    # The same call twice in one control step updates the perception once.
    rule.reset()
    rule.in_danger(_descending(0.0), 0)
    assert not rule.in_danger(_descending(2.0), 0) and not rule.recovered(_descending(2.0), 0)
    # The rule before calibration extrapolates the jolt itself.
    old = QuadrotorTakeoverRule(QuadrotorTakeoverConfig.instantaneous())
    old.in_danger(_descending(0.0), 0)
    assert old.in_danger(_descending(2.0), 1)


def test_takeover_rule_predicts_only_a_touchdown_close_ahead():
    slow = _descending(0.5, height=3.0, vz=-0.3)  # touchdown 10 s ahead, 5 m off: too far to judge
    assert not QuadrotorTakeoverRule().in_danger(slow, 0)
    assert QuadrotorTakeoverRule(QuadrotorTakeoverConfig.instantaneous()).in_danger(slow, 0)
    soon = _descending(0.6, height=1.5, vz=-1.0)  # 1.5 s ahead, 0.9 + ... = 0.9 m off: a near miss
    assert not QuadrotorTakeoverRule().in_danger(soon, 0)
    assert QuadrotorTakeoverRule().in_danger(_descending(0.8, height=1.5, vz=-1.0), 0)  # 1.2 m off


def test_takeover_config_rejects_a_negative_time_constant_or_horizon():
    import pytest

    with pytest.raises(ValueError, match="perceived_tau"):
        QuadrotorTakeoverConfig(perceived_tau=-1.0)
    with pytest.raises(ValueError, match="predict_within"):
        QuadrotorTakeoverConfig(predict_within=0.0)
