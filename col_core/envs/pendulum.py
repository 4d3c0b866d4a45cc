"""Pendulum variants of the seed's DDPG validation (morphing-wing chapter, "Validation of the
Learning Algorithm"): gymnasium's ``Pendulum-v1`` with twice the mass, twice the length, or half
the gravity, learnt with the same hyper-parameters (SPEC §8).

The variants are ``PendulumEnv`` itself with its own physical parameters changed: ``g`` is a
keyword of ``PendulumEnv.__init__``; ``m`` and ``l`` are attributes that ``PendulumEnv.step`` reads
(``thdot' = thdot + (3 g / (2 l) sin th + 3 u / (m l^2)) dt``, dt 0.05 s, |thdot| <= 8, |u| <= 2),
so the subclass sets them after the parent's constructor. Nothing else changes: the reward is
Pendulum's own ``-(th^2 + 0.1 thdot^2 + 0.001 u^2)`` (the seed's Eq. cost_ddpg), the torque limit
stays 2 N m and the episode 200 steps (10 s, the seed's "upswing within 10 seconds").

One difference from ``Pendulum-v1``, for the env checker and the tanh actors: the action is the
torque divided by its maximum, in [-1, 1] (``Pendulum-v1``'s box is [-2, 2], which the checker
warns about). A benchmark that compares with ``Pendulum-v1`` wraps it in
``gymnasium.wrappers.RescaleAction(env, -1, 1)``, which is the same mapping.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.pendulum import PendulumEnv

# (mass factor, length factor, gravity factor) of each variant: the seed's Fig. val_ddpg (b)-(d).
VARIANTS = {
    "col/PendulumHeavy-v0": {"mass": 2.0},
    "col/PendulumLong-v0": {"length": 2.0},
    "col/PendulumLowGravity-v0": {"g": 5.0},
}
MAX_EPISODE_STEPS = 200  # Pendulum-v1's time limit (10 s at dt 0.05)


class PendulumVariantEnv(PendulumEnv):
    """``PendulumEnv`` with mass ``mass`` (kg), rod length ``length`` (m) and gravity ``g`` (m/s^2);
    the action is the torque over its 2 N m maximum."""

    def __init__(self, render_mode: str | None = None, mass: float = 1.0, length: float = 1.0, g: float = 10.0):
        if min(mass, length, g) <= 0:
            raise ValueError("mass, length and g must be > 0")
        super().__init__(render_mode=render_mode, g=g)
        self.m, self.l = float(mass), float(length)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One 0.05 s step of ``PendulumEnv`` with torque ``2 * clip(action, -1, 1)``."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(1), -1.0, 1.0)
        obs, reward, terminated, truncated, info = super().step(a * self.max_torque)
        return obs, float(reward), terminated, truncated, {**info, "torque": float(a[0] * self.max_torque)}
