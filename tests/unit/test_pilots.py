"""The scripted pilot, the random baseline and the simulated human on the quadrotor task."""

from __future__ import annotations

import numpy as np
import pytest

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.pilots import QuadrotorPilot, QuadrotorTakeoverRule, SimulatedHuman, quadrotor_human
from col_core.pilots.human import HumanConfig

EPISODES = 100


@pytest.fixture(scope="module")
def rates():
    """Success rates over 100 seeded episodes (seeds 0..99), measured once for the module."""
    gusty, calm = QuadrotorLandingEnv(gusts=True), QuadrotorLandingEnv(gusts=False)
    rng = np.random.default_rng(0)

    def random_policy(obs):
        return rng.uniform(-1, 1, 4).astype(np.float32)

    return {
        "pilot_gusts": evaluate(gusty, QuadrotorPilot(), EPISODES)["success_rate"],
        "pilot_calm": evaluate(calm, QuadrotorPilot(), EPISODES)["success_rate"],
        "random": evaluate(gusty, random_policy, EPISODES)["success_rate"],
        "human": evaluate(gusty, quadrotor_human(seed=0), EPISODES)["success_rate"],
    }


def test_scripted_pilot_lands_through_gusts(rates):
    assert rates["pilot_gusts"] >= 0.95


def test_scripted_pilot_lands_in_calm_air(rates):
    assert rates["pilot_calm"] >= 0.99


def test_random_policy_almost_never_lands(rates):
    assert rates["random"] <= 0.05


def test_simulated_human_is_worse_than_the_pilot_and_far_better_than_random(rates):
    assert rates["human"] < rates["pilot_gusts"]
    assert rates["human"] >= rates["random"] + 0.4


@pytest.mark.parametrize("n_actions", [2, 3])
def test_pilot_flies_the_reduced_variants(n_actions):
    env = QuadrotorLandingEnv(n_actions=n_actions)
    assert evaluate(env, QuadrotorPilot(n_actions=n_actions), 20, seed=500)["success_rate"] >= 0.9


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


def test_human_rescues_a_bad_agent_and_is_counted_only_while_in_control():
    env = QuadrotorLandingEnv()
    human = quadrotor_human(seed=3)
    landed, human_steps, total_steps = 0, 0, 0
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        human.reset()
        while True:
            bad_agent = np.array([0.8, 0.0, 0.0, -0.2], np.float32)  # drifts off to the right
            action, in_control = human.supervise(obs, bad_agent)
            human_steps += in_control
            total_steps += 1
            obs, r, term, trunc, info = env.step(action)
            if term or trunc:
                break
        landed += info["success"]
        assert human.takeovers >= 1
    assert landed >= 5
    assert 0 < human_steps < total_steps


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
    miss[6] = 0.8  # ... drifting 0.8 m/s: misses by 0.8 m
    assert rule.in_danger(miss, 10)
    assert rule.recovered(obs, 10) and not rule.recovered(far, 10)
