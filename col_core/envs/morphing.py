"""``col/MorphingWing-v0``: a trailing edge bent by a shape-memory-alloy wire, built from physics.

The seed's morphing-wing chapter controls a wing section whose trailing edge an SMA wire in a
PDMS matrix deflects, the voltage on the wire being the control (at most 8 V), from a set-point
and the measured deflection, in 200-step episodes at about one step a second ("every 200 time
steps, or about 200 seconds"), with the reward of Eq. reward_funciton. Its wind-tunnel data are
not available (SPEC §8), so this plant is a textbook model, every constant chosen here:

- Joule heating and a first-order thermal lag (a lumped wire):
  ``C dT/dt = V^2 / R_E - (T - T_AMB) / R_TH``; time constant ``TAU_S = R_TH C`` (15 s), steady
  rise ``V^2 R_TH / R_E`` (100 K at 8 V). The voltage is held over each 1 s step and the linear
  ODE is integrated exactly. R_E, R_TH, C are ours (a composite actuator's lumped values giving
  a lag of the order the seed's ~200 s episodes need), not measured.
- Liang & Rogers' (1990) cosine transformation kinetics of the martensite fraction xi, with the
  NiTi constants they (and Brinson 1993) use: Mf 9, Ms 18.4, As 34.5, Af 49 deg C, stress
  coefficients C_M 8 and C_A 13.8 MPa / deg C, under a constant bias stress of 100 MPa (the PDMS
  matrix's pre-load; ours), which shifts the martensite temperatures by 12.5 K and the austenite
  ones by 7.2 K. Heating (M -> A) and cooling (A -> M) follow different branches, each started
  from the fraction where the last reversal left it: the hysteresis.
- The deflection is proportional to the recovered strain, ``DEFLECTION_MAX_DEG * (1 - xi)``
  (10 deg at full austenite; the matrix as a linear return spring).

Observation: [deflection, set-point] over ``DEFLECTION_MAX_DEG`` and (T - T_AMB) / 100 K; the
seed's controller reads the deflection and the set-point, the temperature is the second state
its learned model predicts. Action in [-1, 1] -> voltage ``4 (a + 1)`` in [0, 8] V. Reward per
step ``exp(-(x* - x)^2 - u / 8)`` with x in units of the full deflection and u the voltage: the
seed prints ``e^{(x* - x)^2 - u/8}``, whose exponent grows with the error, which would reward
missing the set-point; we read its sign as a typo and negate the error term.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# ----------------------------------------------------------------------------- constants
T_AMB = 20.0  # deg C
V_MAX = 8.0  # V (the seed's normaliser)
R_E = 20.0  # ohm: wire and leads
R_TH = 31.25  # K / W: 8 V -> 3.2 W -> 100 K above ambient
TAU_S = 15.0  # s: R_TH * C
C_TH = TAU_S / R_TH  # J / K
MF, MS, AS, AF = 9.0, 18.4, 34.5, 49.0  # deg C, Liang & Rogers (1990)
C_M, C_A = 8.0, 13.8  # MPa / deg C
BIAS_STRESS = 100.0  # MPa (ours)
DEFLECTION_MAX_DEG = 10.0
DT_S = 1.0
EPISODE_STEPS = 200


class LiangRogers:
    """The martensite fraction xi(T) under a constant stress: Liang & Rogers' cosine branches.

    ``update(T)`` moves xi along the heating branch when T rose since the last call, along the
    cooling branch when it fell; each branch is scaled from the fraction at the last reversal, so
    a partial cycle makes a minor loop and xi never jumps.
    """

    def __init__(self, stress: float = BIAS_STRESS, xi: float = 1.0, temperature: float = T_AMB):
        self.a_s, self.a_f = AS + stress / C_A, AF + stress / C_A
        self.m_s, self.m_f = MS + stress / C_M, MF + stress / C_M
        self.xi, self.temperature = float(xi), float(temperature)
        self.heating = True
        self.xi_start = self.xi  # xi where the present branch began

    def _heating_branch(self, t: float) -> float:
        if t <= self.a_s:
            return self.xi_start
        if t >= self.a_f:
            return 0.0
        return self.xi_start / 2.0 * (np.cos(np.pi / (self.a_f - self.a_s) * (t - self.a_s)) + 1.0)

    def _cooling_branch(self, t: float) -> float:
        if t >= self.m_s:
            return self.xi_start
        if t <= self.m_f:
            return 1.0
        x0 = self.xi_start
        return (1.0 - x0) / 2.0 * np.cos(np.pi / (self.m_s - self.m_f) * (t - self.m_f)) + (1.0 + x0) / 2.0

    def update(self, temperature: float) -> float:
        """xi after the wire's temperature moved to ``temperature``."""
        t = float(temperature)
        if t != self.temperature:
            rising = t > self.temperature
            if rising != self.heating:  # a reversal: the new branch starts from here
                self.heating, self.xi_start = rising, self.xi
            branch = self._heating_branch(t) if rising else self._cooling_branch(t)
            # a branch only transforms one way: heating lowers xi, cooling raises it
            self.xi = min(self.xi, branch) if rising else max(self.xi, branch)
            self.temperature = t
        return self.xi


def thermal_step(temperature: float, voltage: float, dt: float = DT_S) -> float:
    """The wire's temperature after ``dt`` at a held ``voltage`` (the exact solution of the lag)."""
    steady = T_AMB + voltage ** 2 / R_E * R_TH
    return steady + (temperature - steady) * np.exp(-dt / TAU_S)


class MorphingWingEnv(gym.Env):
    """The SMA-actuated trailing edge tracking a random set-point for 200 one-second steps."""

    metadata = {"render_modes": []}

    def __init__(self, substeps: int = 10):
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.substeps = substeps
        """Thermal / transformation sub-steps per 1 s step (xi follows T's path, not just its ends)."""
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(np.array([0.0, 0.0, -1.0], np.float32), np.array([1.0, 1.0, 2.0], np.float32))
        self.sma = LiangRogers()
        self.setpoint, self.steps = 0.0, 0

    def deflection(self) -> float:
        """Trailing-edge deflection (deg)."""
        return DEFLECTION_MAX_DEG * (1.0 - self.sma.xi)

    def _obs(self) -> np.ndarray:
        return np.array([self.deflection() / DEFLECTION_MAX_DEG, self.setpoint,
                         np.clip((self.sma.temperature - T_AMB) / 100.0, -1.0, 2.0)], np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        # a random start: heated to a random temperature from cold, then possibly cooled part way
        self.sma = LiangRogers()
        peak = self.np_random.uniform(T_AMB, 70.0)
        self.sma.update(peak)
        self.sma.update(self.np_random.uniform(T_AMB, peak))
        self.setpoint, self.steps = float(self.np_random.uniform(0.0, 1.0)), 0
        return self._obs(), {"deflection_deg": self.deflection()}

    def step(self, action):
        a = float(np.clip(np.asarray(action, dtype=np.float64).reshape(1)[0], -1.0, 1.0))
        voltage = V_MAX / 2.0 * (a + 1.0)
        for _ in range(self.substeps):
            self.sma.update(thermal_step(self.sma.temperature, voltage, DT_S / self.substeps))
        self.steps += 1
        error = self.setpoint - self.deflection() / DEFLECTION_MAX_DEG
        reward = float(np.exp(-error ** 2 - voltage / V_MAX))
        truncated = self.steps >= EPISODE_STEPS
        info = {"deflection_deg": self.deflection(), "temperature_c": self.sma.temperature, "voltage": voltage,
                "error": error, "xi": self.sma.xi}
        return self._obs(), reward, False, truncated, info
