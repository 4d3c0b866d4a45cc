"""The seed's wind-gust model (SPEC §3, AAMAS-20 chapter).

"Wind is modeled as noise applied directly to the actions commanded by the agent and follows
a temporal-based discrete wind gust model with 65% probability of encountering a wind gust at
each time step. The gust duration is uniformly sampled to last between one to three real time
seconds and can be imparted in any direction, with maximum velocity of half of what can be
commanded by the agent along each axis."

Our reading: at each control step with no gust active, a gust starts with probability
``start_prob``; it lasts ``U(min_duration, max_duration)`` seconds of simulated time, during
which a constant velocity offset is added to the autopilot's world-frame velocity references.
The offset's components are drawn independently, ``U(-amp_i, amp_i)`` on each axis (x, y, z),
with ``amp_i`` half the maximum commandable velocity on that axis: any direction, bounded per
axis. Heading rate is not disturbed (wind moves the vehicle, it does not spin it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from col_core.envs.quadrotor.autopilot import V_HEAVE_MAX, V_LAT_MAX, V_LON_MAX


@dataclass(frozen=True)
class GustConfig:
    """Parameters of the gust model."""

    enabled: bool = True
    """Switch gusts off entirely (the offset is then always zero)."""
    start_prob: float = 0.65
    """Probability that a gust starts at a control step when none is active."""
    min_duration: float = 1.0
    """Shortest gust, seconds of simulated time."""
    max_duration: float = 3.0
    """Longest gust, seconds of simulated time."""
    amplitude: tuple[float, float, float] = (0.5 * V_LON_MAX, 0.5 * V_LAT_MAX, 0.5 * V_HEAVE_MAX)
    """Largest offset per world axis (x, y, z), m/s: half the maximum commandable velocity."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.start_prob <= 1.0:
            raise ValueError("GustConfig.start_prob must be in [0, 1]")
        if not 0.0 < self.min_duration <= self.max_duration:
            raise ValueError("GustConfig needs 0 < min_duration <= max_duration")
        if len(self.amplitude) != 3 or any(a < 0 for a in self.amplitude):
            raise ValueError("GustConfig.amplitude must be three non-negative numbers")


class GustModel:
    """Stateful gust generator advanced once per control step."""

    def __init__(self, config: GustConfig, dt: float, rng: np.random.Generator):
        if dt <= 0:
            raise ValueError("dt must be > 0")
        self.config = config
        self.dt = dt
        self.rng = rng
        self._amp = np.asarray(config.amplitude, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        self.offset = np.zeros(3)
        self.remaining = 0.0
        self.duration = 0.0
        self.started = False

    @property
    def active(self) -> bool:
        return self.remaining > 0.0

    def step(self) -> np.ndarray:
        """Advance one control step; return the velocity offset (world x, y, z) to apply."""
        self.started = False
        if not self.config.enabled:
            return self.offset
        if self.remaining <= 0.0:
            self.offset = np.zeros(3)
            if self.rng.random() < self.config.start_prob:
                self.duration = self.rng.uniform(self.config.min_duration, self.config.max_duration)
                self.remaining = self.duration
                self.offset = self.rng.uniform(-self._amp, self._amp)
                self.started = True
        if self.remaining > 0.0:
            self.remaining -= self.dt
            return self.offset
        return np.zeros(3)
