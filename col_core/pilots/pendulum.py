"""A near-optimal Pendulum-v1 demonstrator (GCL's Pendulum benchmark, ``col bench onpolicy gcl``)."""

from __future__ import annotations

import math

import numpy as np


class PendulumSwingUp:
    """Pendulum-v1 (theta = 0 upright; ``thdot' = thdot + (3 g / 2 l sin th + 3 u / m l^2) dt``, g 10).

    Away from the top: pump energy, ``u = k (E* - E) thdot`` clipped to +-2, with
    ``E = thdot^2 / 6 + g / 2l (cos th - 1)`` (zero at rest upright). Within ``capture`` rad of the
    top: the linearised stabiliser ``u = -(kp th + kd thdot)``.
    """

    def __init__(self, k_energy: float = 2.0, kp: float = 12.0, kd: float = 2.5, capture: float = 0.6):
        self.k_energy, self.kp, self.kd, self.capture = k_energy, kp, kd, capture

    def act(self, obs) -> np.ndarray:
        c, s, thdot = (float(x) for x in np.asarray(obs).reshape(-1))
        th = math.atan2(s, c)
        if abs(th) < self.capture:
            u = -(self.kp * th + self.kd * thdot)
        else:
            energy = thdot ** 2 / 6.0 + 5.0 * (c - 1.0)
            u = self.k_energy * (0.0 - energy) * thdot
            if abs(thdot) < 1e-3:
                u = 1.0
        return np.array([max(-2.0, min(2.0, u))], dtype=np.float32)

    __call__ = act
