"""Scripted pilot and take-over rule for ``col/QuadrotorAvoidance-v0`` (CyberSteer, SPEC §6).

The pilot steers from the **depth image alone** (the newest of the three stacked frames), as a
person looking at the screen would; it reads nothing of the simulator's state, so the
simulated human (``SimulatedHuman``: reaction delay, unsteady hands) can fly it unchanged.

What it does each step:
1. **Obstacle points**: for each of the 64 image columns, the largest depth over a band of rows
   just above the horizon (``band``). The trees and walls are vertical, so in a tree's column
   the whole band reads the tree; the ground never enters the band in level flight, and when
   the drone rolls it enters one side of the band only, whose largest depth stays far. Each
   column's reading becomes a point ahead (x forward, y right), using the camera's pinhole
   geometry (which a pilot knows: it is the screen).
2. **Candidate lateral speeds** (``n_candidates`` from full left to full right): for each, the
   lateral path the vehicle would fly (a first-order lag of time constant ``tau`` from its
   current lateral speed, which the pilot tracks from its own commands) is compared with the
   points within ``horizon`` seconds; its score is the smallest miss distance, capped at
   ``clearance`` (more room than that is not worth steering for).
3. It picks the best score; ties (within ``tie``) go to the smallest stick, then to the one
   closest to its last command (a person does not zig-zag without a reason).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from col_core.envs.quadrotor.avoidance import (
    CONTROL_HZ,
    HFOV_DEG,
    IMAGE_H,
    IMAGE_W,
    AvoidanceConfig,
)

_DEFAULTS = AvoidanceConfig()


@dataclass(frozen=True)
class AvoidancePilotConfig:
    """How the scripted avoidance pilot flies (metres, seconds)."""

    band: tuple[int, int] = (10, 18)
    """Image rows [first, last) read for obstacles: elevations 0 to about 14 degrees."""
    horizon: float = 3.5
    """How far ahead it plans, s."""
    clearance: float = 2.0
    """Miss distance beyond which a path counts as clear, m."""
    tie: float = 0.05
    """Scores within this of the best count as equally good, m."""
    tau: float = 0.7
    """Time constant of the lateral speed's response to the stick, s (the velocity loop's 0.4 s
    plus the roll-up and the tilt limit: slower than the loop alone)."""
    n_candidates: int = 21
    """Lateral speeds considered, evenly from full left to full right."""
    forward_speed: float = _DEFAULTS.forward_speed
    """The task's forward speed (the pilot knows how fast it flies)."""
    v_lat_max: float = _DEFAULTS.v_lat_max
    """Lateral speed at full stick."""
    max_depth: float = _DEFAULTS.max_depth
    """Depth that a pixel value of 1 stands for, m."""

    def __post_init__(self) -> None:
        if not 0 <= self.band[0] < self.band[1] <= IMAGE_H:
            raise ValueError(f"band must be rows [first, last) within 0..{IMAGE_H}")
        if min(self.horizon, self.clearance, self.tau, self.forward_speed, self.v_lat_max, self.max_depth) <= 0:
            raise ValueError("horizon, clearance, tau, speeds and max_depth must be > 0")
        if self.n_candidates < 3 or self.tie < 0:
            raise ValueError("n_candidates >= 3 and tie >= 0 required")


def _column_slopes() -> np.ndarray:
    """Right offset per metre of depth of each column's centre ray (the pinhole geometry)."""
    f = (IMAGE_W / 2.0) / math.tan(math.radians(HFOV_DEG) / 2.0)
    return (np.arange(IMAGE_W) + 0.5 - IMAGE_W / 2.0) / f


_SLOPES = _column_slopes()


def obstacle_points(obs: np.ndarray, band=(10, 18), max_depth: float = _DEFAULTS.max_depth,
                    far: float = 0.98) -> tuple[np.ndarray, np.ndarray]:
    """(ahead, right) positions in metres of the obstacle seen in each column of the newest
    frame; columns reading ``far`` or more (nothing in range) are left out."""
    frame = np.asarray(obs, dtype=np.float32)
    frame = frame[-1] if frame.ndim == 3 else frame
    depth = frame[band[0] : band[1]].max(axis=0)
    seen = depth < far
    ahead = depth[seen].astype(np.float64) * max_depth
    return ahead, ahead * _SLOPES[seen]


class AvoidancePilot:
    """Steers through the forest from the depth image (see the module docstring)."""

    def __init__(self, config: AvoidancePilotConfig | None = None):
        self.config = c = config or AvoidancePilotConfig()
        self._sticks = np.linspace(-1.0, 1.0, c.n_candidates)
        self._beta = 1.0 - math.exp(-1.0 / (CONTROL_HZ * c.tau))
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._v_lat = 0.0  # estimated lateral speed, m/s, right positive
        self._last = 0.0

    def act(self, obs: np.ndarray, prev_action: np.ndarray | None = None) -> np.ndarray:
        c = self.config
        prev = self._last if prev_action is None else float(np.asarray(prev_action).reshape(-1)[0])
        self._v_lat += self._beta * (prev * c.v_lat_max - self._v_lat)
        ahead, right = obstacle_points(obs, c.band, c.max_depth)
        score = self._scores(ahead, right)
        good = score >= score.max() - c.tie
        # Among the (near-)best: smallest stick, then closest to the last command.
        cost = np.abs(self._sticks) + 0.5 * np.abs(self._sticks - self._last) + 10.0 * ~good
        stick = float(self._sticks[int(np.argmin(cost))])
        self._last = stick
        return np.array([stick], dtype=np.float32)

    def _scores(self, ahead: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Smallest miss distance (capped at ``clearance``) of each candidate's path."""
        c = self.config
        t = ahead / c.forward_speed
        near = t <= c.horizon
        if not near.any():
            return np.full(len(self._sticks), c.clearance)
        t, right = t[near], right[near]
        w = self._sticks[:, None] * c.v_lat_max  # candidate lateral speeds [K, 1]
        lag = c.tau * (1.0 - np.exp(-t / c.tau))[None, :]
        path = w * t[None, :] + (self._v_lat - w) * lag  # lateral position at each point's time
        miss = np.abs(right[None, :] - path).min(axis=1)
        return np.minimum(miss, c.clearance)


@dataclass(frozen=True)
class AvoidanceTakeoverConfig:
    """When the person watching the agent grabs the stick (m): an obstacle in the drone's lane."""

    danger_ahead: float = 5.0
    """Takes over when something lies in the lane closer than this (1 s at 5 m/s)..."""
    danger_lane: float = 0.8
    """...within this lateral distance of the drone's centre line."""
    clear_ahead: float = 8.0
    """Counts as recovered when the lane is clear up to this distance..."""
    clear_lane: float = 1.0
    """...within this lateral distance."""
    band: tuple[int, int] = (10, 18)
    max_depth: float = _DEFAULTS.max_depth

    def __post_init__(self) -> None:
        if not (0 < self.danger_ahead <= self.clear_ahead and 0 < self.danger_lane <= self.clear_lane):
            raise ValueError("need 0 < danger_ahead <= clear_ahead and 0 < danger_lane <= clear_lane")


class AvoidanceTakeoverRule:
    """``TakeoverRule`` of the avoidance task, from the depth image alone."""

    def __init__(self, config: AvoidanceTakeoverConfig | None = None):
        self.config = config or AvoidanceTakeoverConfig()

    def reset(self) -> None:
        pass

    def _blocked(self, obs, ahead_max: float, lane: float) -> bool:
        c = self.config
        ahead, right = obstacle_points(obs, c.band, c.max_depth)
        return bool(np.any((ahead < ahead_max) & (np.abs(right) < lane)))

    def in_danger(self, obs: np.ndarray, step: int) -> bool:
        return self._blocked(obs, self.config.danger_ahead, self.config.danger_lane)

    def recovered(self, obs: np.ndarray, step: int) -> bool:
        return not self._blocked(obs, self.config.clear_ahead, self.config.clear_lane)
