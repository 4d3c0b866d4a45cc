"""The scripted pilot, the random baseline and the simulated human flying the quadrotor task:
success rates over seeded episodes, the reduced variants, and a rescue of a bad agent."""

from __future__ import annotations

import numpy as np
import pytest

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.pilots import QuadrotorPilot, quadrotor_human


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


def _takeover_fires(rule, pilot, env, seed: int) -> bool:
    """Whether ``rule`` watching ``pilot`` fly one seeded episode would take over at some step."""
    obs, _ = env.reset(seed=seed)
    pilot.reset(seed)
    rule.reset()
    fired, step = False, 0
    while True:
        fired = fired or rule.in_danger(obs, step)
        obs, _, terminated, truncated, _ = env.step(pilot.act(obs))
        step += 1
        if terminated or truncated:
            return fired


def test_the_take_over_rule_lets_a_pilot_that_lands_in_gusts_fly():
    """In gusts the scripted pilot lands every time; a person who grabs the stick on those
    flights is not judging failure. The instantaneous rule did on nearly all of them."""
    from col_core.pilots import QuadrotorTakeoverConfig, QuadrotorTakeoverRule

    env = QuadrotorLandingEnv(gusts=True)
    seeds = range(20_000, 20_006)
    perceived = [_takeover_fires(QuadrotorTakeoverRule(), QuadrotorPilot(), env, s) for s in seeds]
    instantaneous = [_takeover_fires(QuadrotorTakeoverRule(QuadrotorTakeoverConfig.instantaneous()),
                                     QuadrotorPilot(), env, s) for s in seeds]
    assert sum(perceived) <= 1, perceived
    assert sum(instantaneous) >= 5, instantaneous
