"""Scripted quadrotor pilot and take-over rule for ``col/QuadrotorLanding-v0`` and its variants.

The pilot flies like a careful person would: it steers towards the point above the pad while
descending, stops about ``commit_height`` above the pad until it is centred and slow, then
commits to a brisk final descent. It leans into the wind: it estimates the drift (the gust's velocity
offset) and subtracts it from its next command, as a person pushes the stick against a gust.
Two estimators: ``"response"`` (default) knows how the vehicle answers the stick (the
autopilot's first-order velocity response) and inverts it, which isolates the gust from the
vehicle's own lag; ``"lag"`` only low-pass filters "velocity seen minus velocity asked for",
which mixes the two and is what a less experienced person does.

Everything it uses is in the observation (position relative to the pad, height, velocities,
heading); it reads nothing of the simulator's hidden state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from col_core.envs.quadrotor.autopilot import AutopilotGains, V_HEAVE_MAX, V_LAT_MAX, V_LON_MAX
from col_core.envs.quadrotor.landing import CONTROL_HZ, DESCENT_THROTTLE

#: Height of the pad's top surface above the ground (the vehicle's roof), m. A pilot knows it
#: from looking at the vehicle; it is the MJCF's ``pad_centre`` site height.
PAD_TOP = 1.52

OBS_X, OBS_Y, OBS_Z, OBS_YAW, OBS_VX, OBS_VY, OBS_VZ = 0, 1, 2, 5, 6, 7, 8


@dataclass(frozen=True)
class QuadrotorPilotConfig:
    """How the scripted pilot flies."""

    k_pos: float = 0.9
    """Desired horizontal speed per metre of offset from the pad centre, 1/s."""
    v_max: float = 1.2
    """Largest horizontal speed it asks for, m/s."""
    commit_height: float = 0.8
    """Height above the pad where it waits to be centred before the final descent, m."""
    commit_radius: float = 0.25
    """Horizontal offset under which it commits to the final descent, m."""
    commit_speed: float = 0.4
    """Horizontal speed under which it commits to the final descent, m/s."""
    cruise_descent: float = 1.0
    """Descent speed high above the pad, m/s."""
    final_descent: float = 1.0
    """Descent speed of the committed final approach, m/s."""
    gust_compensation: float = 1.0
    """Fraction of the estimated drift it leans against (0 = none)."""
    gust_filter_tau: float = 0.35
    """Time constant of its drift estimate, s."""
    drift_model: str = "response"
    """How it estimates the drift: "response" (inverts the vehicle's velocity response) or "lag"."""
    k_yaw: float = 1.5
    """Yaw stick per radian of heading error (it keeps the nose at heading 0)."""

    def __post_init__(self) -> None:
        for name in ("k_pos", "v_max", "commit_height", "commit_radius", "commit_speed",
                     "cruise_descent", "final_descent", "gust_filter_tau"):
            if not getattr(self, name) > 0:
                raise ValueError(f"QuadrotorPilotConfig.{name} must be > 0")
        if not 0.0 <= self.gust_compensation <= 1.5:
            raise ValueError("gust_compensation must be in [0, 1.5]")
        if self.drift_model not in ("response", "lag"):
            raise ValueError('drift_model must be "response" or "lag"')


class QuadrotorPilot:
    """Scripted landing pilot. ``n_actions`` selects the 4-, 3- or 2-axis variant's action."""

    def __init__(self, config: QuadrotorPilotConfig | None = None, n_actions: int = 4):
        if n_actions not in (2, 3, 4):
            raise ValueError("n_actions must be 2, 3 or 4")
        self.config = config or QuadrotorPilotConfig()
        self.n_actions = n_actions
        self._alpha = 1.0 - math.exp(-1.0 / (CONTROL_HZ * self.config.gust_filter_tau))
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._drift = [0.0, 0.0, 0.0]
        self._prev_vel: tuple | None = None
        self._prev_cmd: tuple | None = None
        self._last_action = np.zeros(self.n_actions, dtype=np.float32)
        self._committed = False

    def act(self, obs: np.ndarray, prev_action: np.ndarray | None = None) -> np.ndarray:
        c = self.config
        o = np.asarray(obs, dtype=np.float64)
        prev = self._last_action if prev_action is None else np.asarray(prev_action, dtype=np.float64)
        x, y, z, yaw = o[OBS_X], o[OBS_Y], o[OBS_Z], o[OBS_YAW]
        vel = (o[OBS_VX], o[OBS_VY], o[OBS_VZ])
        self._update_drift(vel, self._commanded_velocity(prev, yaw))
        height = z - PAD_TOP
        dist = math.hypot(x, y)
        speed = math.hypot(vel[0], vel[1])
        scale = min(1.0, c.v_max / max(c.k_pos * dist, 1e-9))
        vx_des, vy_des = -c.k_pos * x * scale, -c.k_pos * y * scale
        if height > c.commit_height + 0.3:
            self._committed = False
        if not self._committed and height <= c.commit_height + 0.05:
            self._committed = dist < c.commit_radius and speed < c.commit_speed
        if self._committed:
            vz_des = -c.final_descent
        elif height > c.commit_height:
            # Descend while converging; slow down when far off so the pad stays reachable.
            vz_des = -c.cruise_descent * max(0.2, 1.0 - dist / 3.0)
            vz_des = max(vz_des, -(height - c.commit_height) * 1.5 - 0.1)
        else:
            vz_des = 1.0 * (c.commit_height - height)
        k = c.gust_compensation
        cmd = (vx_des - k * self._drift[0], vy_des - k * self._drift[1], vz_des - k * self._drift[2])
        action = self._to_sticks(cmd, yaw)
        self._last_action = action
        return action

    # ------------------------------------------------------------------ helpers
    def _commanded_velocity(self, action: np.ndarray, yaw: float):
        """World velocity that ``action`` asked the autopilot for (inverse of the stick map)."""
        roll, pitch, throttle = _axes(action, self.n_actions)
        v_lat, v_lon = roll * V_LAT_MAX, pitch * V_LON_MAX
        cy, sy = math.cos(yaw), math.sin(yaw)
        return cy * v_lon + sy * v_lat, sy * v_lon - cy * v_lat, throttle * V_HEAVE_MAX

    def _update_drift(self, vel, commanded) -> None:
        a = self._alpha
        if self.config.drift_model == "lag":
            for i in range(3):
                self._drift[i] += a * ((vel[i] - commanded[i]) - self._drift[i])
            return
        # v' = v + beta (c + g - v) per control step  =>  g = (v' - v) / beta + v - c.
        if self._prev_vel is not None:
            for i in range(3):
                pv = self._prev_vel[i]
                gust = (vel[i] - pv) / _RESPONSE_BETA[i] + pv - self._prev_cmd[i]
                self._drift[i] += a * (gust - self._drift[i])
        self._prev_vel, self._prev_cmd = vel, commanded

    def _to_sticks(self, cmd, yaw: float) -> np.ndarray:
        vx, vy, vz = cmd
        cy, sy = math.cos(yaw), math.sin(yaw)
        v_lon = cy * vx + sy * vy
        v_lat = sy * vx - cy * vy  # right of the heading
        roll = _clip1(v_lat / V_LAT_MAX)
        pitch = _clip1(v_lon / V_LON_MAX)
        throttle = _clip1(vz / V_HEAVE_MAX)
        yaw_stick = _clip1(self.config.k_yaw * _wrap(yaw))
        if self.n_actions == 4:
            out = (roll, pitch, yaw_stick, throttle)
        elif self.n_actions == 3:
            out = (roll, pitch, throttle)
        else:
            out = (roll, pitch)
        return np.asarray(out, dtype=np.float32)


_GAINS = AutopilotGains()
#: Per-control-step response of the autopilot's velocity loops (x, y, z): 1 - exp(-k / rate).
_RESPONSE_BETA = tuple(
    1.0 - math.exp(-k / CONTROL_HZ) for k in (_GAINS.k_vel_xy, _GAINS.k_vel_xy, _GAINS.k_vel_z)
)


def _axes(action, n_actions: int):
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if n_actions == 4:
        return float(a[0]), float(a[1]), float(a[3])
    if n_actions == 3:
        return float(a[0]), float(a[1]), float(a[2])
    return float(a[0]), float(a[1]), DESCENT_THROTTLE


def _clip1(v: float) -> float:
    return 1.0 if v > 1.0 else -1.0 if v < -1.0 else v


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class QuadrotorTakeoverConfig:
    """Thresholds of the person watching the agent fly (metres, m/s, control steps)."""

    max_offset: float = 5.0
    """Takes over when the drone strays further than this from above the pad (starts lie
    within 4.25 m, so a start alone never triggers it)."""
    away_offset: float = 1.5
    """Beyond this offset, takes over when the drone moves away from the pad..."""
    away_speed: float = 0.6
    """...faster than this, m/s."""
    predicted_miss: float = 1.0
    """Takes over when the extrapolated touchdown point misses the pad centre by more, m (the
    pad's success radius is 0.5 m: a person takes over for a clear miss, not a near one)."""
    predict_below: float = 4.0
    """Only extrapolates the touchdown point below this height above the pad."""
    predict_within: float = 2.0
    """...and only when touchdown is at most this far ahead, s (a person judges where the
    drone will land shortly before it does, not from a slow descent seconds away)."""
    perceived_tau: float = 1.0
    """The velocities the touchdown prediction uses are what a person perceives from the video:
    the observed ones low-passed with this time constant, s (0: the instantaneous ones). Gusts
    jolt the instantaneous velocity; extrapolated, a jolt reads as a miss."""
    max_descent: float = 1.8
    """Takes over when descending faster than this."""
    max_tilt: float = 0.6
    """Takes over beyond this roll or pitch, rad."""
    ceiling: float = 12.0
    """Takes over above this height above the pad (flying away)."""
    late_step: int = 380
    """Takes over when the episode is this old and still airborne (running out of time)."""
    recovered_offset: float = 0.3
    """Hands back only within this offset from above the pad..."""
    recovered_speed: float = 0.3
    """...and below this horizontal speed..."""
    recovered_height: float = 1.5
    """...and this high above the pad (below it, the person lands it themselves)."""

    def __post_init__(self) -> None:
        if self.recovered_offset >= self.max_offset:
            raise ValueError("recovered_offset must be below max_offset (hysteresis)")
        if not (self.perceived_tau >= 0 and self.predict_within > 0):
            raise ValueError("perceived_tau must be >= 0 and predict_within > 0")

    @classmethod
    def instantaneous(cls) -> QuadrotorTakeoverConfig:
        """The rule before the gust calibration (instantaneous velocities, any horizon, 0.45 m
        miss): in gusts it takes over on nearly every flight, landing or not (docs/learning.md,
        "The simulated person's take-over rule in gusts"). For reproducing older tables."""
        return cls(predicted_miss=0.45, predict_within=math.inf, perceived_tau=0.0)


class QuadrotorTakeoverRule:
    """Judges from the observation and time whether the agent is heading for failure."""

    def __init__(self, config: QuadrotorTakeoverConfig | None = None):
        self.config = config or QuadrotorTakeoverConfig()
        tau = self.config.perceived_tau
        self._alpha = 1.0 - math.exp(-1.0 / (CONTROL_HZ * tau)) if tau > 0 else 1.0
        self.reset()

    def reset(self) -> None:
        self._velocity: np.ndarray | None = None
        self._seen_step: int | None = None

    def _perceive(self, o: np.ndarray, step: int) -> np.ndarray:
        """The perceived velocity (vx, vy, vz): the observed one low-passed over the steps seen
        (once per control step, whichever of ``in_danger`` / ``recovered`` is asked)."""
        v = o[[OBS_VX, OBS_VY, OBS_VZ]]
        if self._velocity is None:
            self._velocity = v.copy()
        elif step != self._seen_step:
            self._velocity = self._velocity + self._alpha * (v - self._velocity)
        self._seen_step = step
        return self._velocity

    def in_danger(self, obs: np.ndarray, step: int) -> bool:
        c = self.config
        o = np.asarray(obs, dtype=np.float64)
        vx, vy, vz = self._perceive(o, step)
        height = o[OBS_Z] - PAD_TOP
        dist = math.hypot(o[OBS_X], o[OBS_Y])
        if dist > c.max_offset or height > c.ceiling or step >= c.late_step:
            return True
        if dist > c.away_offset and (o[OBS_X] * o[OBS_VX] + o[OBS_Y] * o[OBS_VY]) / dist > c.away_speed:
            return True
        if max(abs(o[3]), abs(o[4])) > c.max_tilt or -o[OBS_VZ] > c.max_descent:
            return True
        if height < c.predict_below and vz < -0.05:
            t = max(height, 0.0) / -vz
            if t <= c.predict_within:
                return math.hypot(o[OBS_X] + vx * t, o[OBS_Y] + vy * t) > c.predicted_miss
        return False

    def recovered(self, obs: np.ndarray, step: int) -> bool:
        c = self.config
        o = np.asarray(obs, dtype=np.float64)
        self._perceive(o, step)
        height = o[OBS_Z] - PAD_TOP
        return (
            math.hypot(o[OBS_X], o[OBS_Y]) < c.recovered_offset
            and math.hypot(o[OBS_VX], o[OBS_VY]) < c.recovered_speed
            and height > c.recovered_height
            and step < c.late_step
        )
