"""Gust statistics (SPEC §3): start probability, durations and bounds, measured over many steps of
the gust model (their push on the drone is tests/component/test_gusts.py)."""

from __future__ import annotations

import numpy as np
import pytest

from col_core.envs.quadrotor.autopilot import V_HEAVE_MAX, V_LAT_MAX, V_LON_MAX
from col_core.envs.quadrotor.gusts import GustConfig, GustModel

DT = 1.0 / 10.5


def _simulate(steps=200_000, seed=0):
    model = GustModel(GustConfig(), DT, np.random.default_rng(seed))
    offsets = np.empty((steps, 3))
    starts = np.zeros(steps, bool)
    idle_before = np.zeros(steps, bool)
    for i in range(steps):
        idle_before[i] = not model.active
        offsets[i] = model.step()
        starts[i] = model.started
    return offsets, starts, idle_before


@pytest.fixture(scope="module")
def sim():
    return _simulate()


def test_start_probability_is_065_when_no_gust_is_active(sim):
    _, starts, idle = sim
    assert np.all(~starts | idle)  # never starts on top of an active gust
    rate = starts[idle].mean()
    n = idle.sum()
    assert abs(rate - 0.65) < 4 * np.sqrt(0.65 * 0.35 / n)


def test_durations_uniform_between_1_and_3_seconds(sim):
    _, starts, _ = sim
    idx = np.flatnonzero(starts)
    lengths = np.diff(idx)  # steps from one start to the next = gust steps + idle steps
    # A gust of d seconds covers ceil(d / DT) steps: 11..32 at 10.5 Hz.
    model = GustModel(GustConfig(), DT, np.random.default_rng(1))
    durations = []
    while len(durations) < 20_000:
        model.reset()
        model.step()
        if model.started:
            durations.append(model.duration)
    durations = np.array(durations)
    assert durations.min() >= 1.0 and durations.max() <= 3.0
    assert durations.mean() == pytest.approx(2.0, abs=0.02)
    assert np.percentile(durations, 25) == pytest.approx(1.5, abs=0.03)
    assert np.percentile(durations, 75) == pytest.approx(2.5, abs=0.03)
    assert lengths.min() >= 11 and np.percentile(lengths, 99) <= 32 + 10


def test_offsets_any_direction_bounded_by_half_the_commandable_velocity(sim):
    offsets, starts, _ = sim
    amp = np.array([0.5 * V_LON_MAX, 0.5 * V_LAT_MAX, 0.5 * V_HEAVE_MAX])
    gusts = offsets[starts]
    assert np.all(np.abs(offsets) <= amp + 1e-12)
    assert np.all(np.abs(gusts).max(axis=0) > 0.98 * amp)
    np.testing.assert_allclose(gusts.mean(axis=0), 0.0, atol=0.02)
    np.testing.assert_allclose(gusts.std(axis=0), amp / np.sqrt(3), rtol=0.03)
    # Every octant of directions occurs.
    octants = {tuple(s) for s in np.sign(gusts).astype(int)}
    assert len(octants) == 8


def test_offset_constant_during_a_gust(sim):
    offsets, starts, _ = sim
    idx = np.flatnonzero(starts)[:200]
    for i in idx:
        assert np.all(offsets[i + 1 : i + 11] == offsets[i])


def test_disabled_gusts_are_always_zero():
    model = GustModel(GustConfig(enabled=False), DT, np.random.default_rng(0))
    assert all(not model.step().any() for _ in range(1000))
