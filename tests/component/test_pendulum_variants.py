"""The seed's pendulum variants (``col_core/envs/pendulum.py``): each changes exactly the
physical parameter it names, and one step from a hand-placed state matches the step computed by
hand from Pendulum's equation ``thdot' = thdot + (3 g / (2 l) sin th + 3 u / (m l^2)) dt``."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import RescaleAction

import col_core  # noqa: F401
from col_core.envs.pendulum import VARIANTS

# (m, l, g) each id must simulate
PARAMS = {"Pendulum-v1": (1.0, 1.0, 10.0), "col/PendulumHeavy-v0": (2.0, 1.0, 10.0),
          "col/PendulumLong-v0": (1.0, 2.0, 10.0), "col/PendulumLowGravity-v0": (1.0, 1.0, 5.0)}
TH, THDOT, ACTION = 0.7, -1.3, 0.4  # a hand-placed state and a normalised action (torque 0.8 N m)


def _hand_step(m: float, l: float, g: float) -> tuple[float, float, float]:
    """(th', thdot', reward) by hand for (TH, THDOT) and torque 2 * ACTION."""
    u, dt = 2.0 * ACTION, 0.05
    thdot = THDOT + (3 * g / (2 * l) * math.sin(TH) + 3 * u / (m * l * l)) * dt
    thdot = max(-8.0, min(8.0, thdot))
    return TH + thdot * dt, thdot, -(TH ** 2 + 0.1 * THDOT ** 2 + 0.001 * u ** 2)


def _step(env_id: str) -> tuple[float, float, float]:
    env = gym.make(env_id)
    if env_id == "Pendulum-v1":  # the same normalised action as the variants'
        env = RescaleAction(env, np.float32(-1.0), np.float32(1.0))
    env.reset(seed=0)
    env.unwrapped.state = np.array([TH, THDOT])
    obs, reward, *_ = env.step(np.array([ACTION], np.float32))
    th, thdot = env.unwrapped.state
    assert np.allclose(obs, [math.cos(th), math.sin(th), thdot], atol=1e-6)
    return float(th), float(thdot), float(reward)


def test_every_variant_is_listed():
    assert set(VARIANTS) | {"Pendulum-v1"} == set(PARAMS)


@pytest.mark.parametrize("env_id", list(PARAMS))
def test_one_step_matches_the_hand_computed_step(env_id):
    m, l, g = PARAMS[env_id]
    u = gym.make(env_id).unwrapped
    assert (u.m, u.l, u.g) == (m, l, g)
    assert _step(env_id) == pytest.approx(_hand_step(m, l, g), abs=1e-6)


@pytest.mark.parametrize("env_id", list(VARIANTS))
def test_each_variant_steps_differently_from_pendulum_v1(env_id):
    base, variant = _step("Pendulum-v1"), _step(env_id)
    # same reward (it is a function of the state before the step) but another velocity
    assert variant[2] == pytest.approx(base[2]) and abs(variant[1] - base[1]) > 1e-3
    m, l, g = PARAMS[env_id]
    # the angular acceleration the physics predicts for the change, e.g. half gravity: half the
    # gravity term; double mass: half the torque term
    dt, u = 0.05, 2.0 * ACTION
    expected = ((3 * g / (2 * l) - 15.0) * math.sin(TH) + (3 / (m * l * l) - 3.0) * u) * dt
    assert variant[1] - base[1] == pytest.approx(expected, abs=1e-6)


def test_torque_is_clipped_to_two_newton_metres_and_episode_is_200_steps():
    env = gym.make("col/PendulumHeavy-v0")
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.array([5.0], np.float32))
    assert info["torque"] == 2.0
    steps, truncated = 1, False  # the clipped step above
    while not truncated:
        truncated = env.step(np.zeros(1, np.float32))[3]
        steps += 1
    assert steps == 200


def test_bad_parameters_are_refused():
    from col_core.envs.pendulum import PendulumVariantEnv

    with pytest.raises(ValueError):
        PendulumVariantEnv(mass=0.0)
