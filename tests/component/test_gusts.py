"""Gusts in the landing env: they push a hovering drone, calm air does not."""

from __future__ import annotations

import numpy as np

from col_core.envs.quadrotor import QuadrotorLandingEnv


def test_gusts_push_a_hovering_drone_and_calm_air_does_not():
    drift = {}
    for gusts in (True, False):
        env = QuadrotorLandingEnv(gusts=gusts)
        obs0, _ = env.reset(seed=5)
        seen = []
        for _ in range(100):
            obs, *_, info = env.step(np.zeros(4, np.float32))
            seen.append(info["gust"])
        drift[gusts] = np.linalg.norm(obs[:3] - obs0[:3])
        if not gusts:
            assert not np.any(seen)
    assert drift[True] > 0.5 and drift[False] < 0.05
