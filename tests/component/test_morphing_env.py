"""The morphing wing's SMA plant (``col_core/envs/morphing.py``): Joule heating with the lag's
time constant, Liang-Rogers hysteresis (heating and cooling branches differ, minor loops start
where the reversal left xi), the deflection's bounds, the reward's sign and the episode."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import col_core  # noqa: F401
from col_core.envs.morphing import (DEFLECTION_MAX_DEG, EPISODE_STEPS, R_E, R_TH, T_AMB, TAU_S, LiangRogers,
                                    MorphingWingEnv, thermal_step)


def test_heating_rises_with_the_lags_time_constant():
    steady_rise = 8.0 ** 2 / R_E * R_TH  # 100 K at 8 V
    t = T_AMB
    for _ in range(int(TAU_S)):  # one time constant in 1 s steps
        t = thermal_step(t, 8.0)
    assert t - T_AMB == pytest.approx(steady_rise * (1 - math.exp(-1)), rel=1e-9)
    assert thermal_step(T_AMB, 0.0) == T_AMB  # no voltage, no heating
    assert thermal_step(80.0, 0.0) < 80.0  # and a hot wire cools


def test_heating_and_cooling_branches_differ():
    sma = LiangRogers()
    heating = {t: sma.update(t) for t in range(20, 81)}
    cooling = {t: sma.update(t) for t in range(80, 9, -1)}
    # at 35 deg C heating has not started the M -> A transformation, cooling has finished none of A -> M
    assert heating[35] == 1.0 and cooling[35] == 0.0
    assert heating[50] < 1.0 and cooling[50] == 0.0 and cooling[25] > 0.0
    widest = max(abs(heating[t] - cooling[t]) for t in range(20, 81))
    assert widest == 1.0 and heating[20] == cooling[20] == 1.0  # a closed major loop


def test_a_partial_heating_reverses_into_a_minor_loop_without_a_jump():
    sma = LiangRogers()
    for t in np.arange(20, 48.0, 0.5):
        sma.update(t)
    partial = sma.xi
    assert 0.0 < partial < 1.0
    assert sma.update(47.5) == pytest.approx(partial)  # cooling a little above Ms: no change yet
    for t in np.arange(47.5, 9.0, -0.5):
        sma.update(t)
    assert sma.xi == 1.0


def test_deflection_stays_in_bounds_under_random_voltages():
    env = MorphingWingEnv()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    deflections = []
    for _ in range(400):
        *_, info = env.step(rng.uniform(-1, 1, size=1).astype(np.float32))
        deflections.append(info["deflection_deg"])
    assert 0.0 <= min(deflections) and max(deflections) <= DEFLECTION_MAX_DEG and np.ptp(deflections) > 1.0


def test_reward_is_highest_on_the_setpoint_at_no_voltage_and_the_episode_is_200_steps():
    env = gym.make("col/MorphingWing-v0")
    env.reset(seed=1)
    u = env.unwrapped
    u.setpoint = u.deflection() / DEFLECTION_MAX_DEG
    _, on, *_ = env.step(np.array([-1.0], np.float32))  # 0 V: stays put below As
    u.setpoint = (u.setpoint + 0.5) % 1.0
    _, off, *_ = env.step(np.array([-1.0], np.float32))
    assert on == pytest.approx(1.0) and off < on  # the negated exponent rewards tracking
    steps, truncated = 2, False
    while not truncated:
        truncated = env.step(np.array([0.0], np.float32))[3]
        steps += 1
    assert steps == EPISODE_STEPS
