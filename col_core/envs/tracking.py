"""Ground-target tracking from a strap-down camera (the seed's chapter "Case study: deep
reinforcement learning on intelligent motion video guidance for unmanned air system ground target
tracking", SPEC §8): ``col/TargetTracking-v0`` (static target), ``col/TargetTrackingLinear-v0``
(constant velocity) and ``col/TargetTrackingRandom-v0`` (random motion).

From the seed (section "Policy Gradient Deep Reinforcement Learning Controller"):
- the AV-8B Harrier linear longitudinal model (Eq. long_model: states u, w, q, theta, x, z;
  inputs elevator, throttle, nozzle) and lateral-directional model (Eq. latd_model: states v, p,
  r, phi, psi, y; inputs aileron, rudder), matrices copied digit for digit below; the rudder is
  removed "to reduce complexity of the model" (its column is kept in ``B_LATD`` and fed 0);
- trim (Table trim_params): M 0.009, U1 10 ft/s, H1 100 ft, elevator 1.82 deg, nozzle 88 deg,
  throttle 89.5 deg: a nearly hovering Harrier. The states and inputs of the linear model are
  perturbations from this trim;
- the camera (Table camera_specs): 1024 x 768 pixels, HFOV 90 deg, VFOV 30 deg, pan -90 deg and
  tilt -20 deg with respect to the aircraft frame;
- the state (Eq. states: target pixel position X_T, Y_T, then u, w, q, theta, x, z, v, p, r, phi,
  psi, y; the seed prints v twice, the second is y), the actions (Eq. actions without the rudder)
  and the reward (Eq. rewards): ``(1 - sqrt(X_T^2 + Y_T^2) / sqrt(X_max^2 + Y_max^2))^2`` with
  pixel coordinates from the image centre (X_max 512, Y_max 384);
- the episode: the aircraft starts at a random position with the target in the image frame; it
  ends when the target leaves the frame, when the aircraft leaves its safety limits, or after the
  simulated minute.

Not in the seed, chosen here (docs/case_studies.md):
- ``A_LATD`` is printed with 5 columns for 6 states: the columns are v, p, r, phi, psi (the y
  column is zero: position does not feed back). Its entries say so: -10.252 = Y_r - U1,
  32.171 = g, 0.0122 = tan(theta1) in phi' = p + tan(theta1) r, and y' = v.
- Trim pitch theta1 = atan(0.0122) = 0.70 deg, the value both matrices imply (also
  -0.3936 = -g sin(theta1) in ``A_LON``'s w' row).
- Inputs are perturbations in radians (``X_dn`` = -32.667 ft/s^2 per radian of nozzle is thrust
  ~ weight times the nozzle angle, which fixes the unit); each is limited to +-10 deg about trim
  and the policy's action in [-1, 1] is that fraction of 10 deg.
- Control and integration: 5 Hz (0.2 s; 300 steps in the minute), the inputs held between steps
  and the linear model integrated exactly for the held input (zero-order hold:
  ``x' = e^{A dt} x + (int_0^dt e^{A s} ds) B u``), so the step size costs no accuracy. The modes
  are slow (the fastest eigenvalue of either matrix is under 0.2 /s), so 5 Hz is ample.
- Position: the linear model's x, y, z are perturbations of the trim trajectory, which flies
  north at U1; the aircraft is at (U1 t + x, y, -H1 + z) in north-east-down feet.
- The camera's pan/tilt are a yaw then a pitch of the camera frame from the body frame (pan
  -90: out of the left wing; tilt -20: 20 deg below the wing line); square-pixel optics cannot
  give 90 x 30 deg on a 4:3 sensor, so each axis has its own focal length (512 / tan 45 deg and
  384 / tan 15 deg pixels).
- Safety limits: |phi| and |theta1 + theta| <= 30 deg, height above ground >= 20 ft.
- Starts: every state perturbation uniform in a small box (``START_BOX``), the target on the
  ground where a pixel drawn uniformly from the central half of the image looks.
- Targets: linear motion at a speed uniform in [2, 8] ft/s in a uniform direction; random motion
  an Ornstein-Uhlenbeck velocity (time constant 10 s, stationary speed spread 4.5 ft/s per axis).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

# ----------------------------------------------------------------------------- the seed's model
A_LON = np.array([
    [-0.0693, -0.0006, -0.132, -32.171, 0, 0],
    [0.0199, 0.0005, 10.1644, -0.3936, 0, 0],
    [0, 0, -0.0409, 0.0373, 0, 0],
    [0, 0, 1, 0, 0, 0],
    [1, 0, 0, 0, 0, 0],
    [0, 1, 0, 0, 0, 0],
], dtype=np.float64)
"""Eq. long_model: d/dt [u, w, q, theta, x, z] (ft/s, ft/s, rad/s, rad, ft, ft)."""
B_LON = np.array([
    [3.816, 0.0237, -32.667],
    [4.255, -1.008, -0.724],
    [-4.648, -0.0094, -0.0679],
    [0, 0, 0], [0, 0, 0], [0, 0, 0],
], dtype=np.float64)
"""Eq. long_model's inputs: elevator, throttle, nozzle (rad)."""
A_LATD = np.array([
    [0, 0.131, -10.252, 32.171, 0, 0],
    [0, -0.105, 0.0264, 0, 0, 0],
    [0, -0.0027, -0.0489, 0, 0, 0],
    [0, 1, 0.0122, 0, 0, 0],
    [0, 0, 1, 0, 0, 0],
    [1, 0, 0, 0, 0, 0],
], dtype=np.float64)
"""Eq. latd_model: d/dt [v, p, r, phi, psi, y]; the seed's 5 printed columns plus y's zero column."""
B_LATD = np.array([
    [-1.0263, 4.972],
    [13.735, 0.454],
    [0.959, -1.347],
    [0, 0], [0, 0], [0, 0],
], dtype=np.float64)
"""Eq. latd_model's inputs: aileron, rudder (rad); the rudder is removed (fed 0)."""
TRIM = {"mach": 0.009, "U1_ft_s": 10.0, "H1_ft": 100.0, "elevator_deg": 1.82, "nozzle_deg": 88.0,
        "throttle_deg": 89.5}
"""Table trim_params."""
THETA1 = float(np.arctan(0.0122))
"""Trim pitch (rad) implied by both matrices (module docstring)."""
CAMERA = {"width": 1024, "height": 768, "hfov_deg": 90.0, "vfov_deg": 30.0, "pan_deg": -90.0, "tilt_deg": -20.0}
"""Table camera_specs."""

# ----------------------------------------------------------------------------- our choices
CONTROL_HZ = 5.0
EPISODE_S = 60.0
MAX_DEFLECTION = np.deg2rad(10.0)
"""Each input's limit about trim (rad); action 1 = this deflection."""
MAX_ANGLE = np.deg2rad(30.0)
MIN_HEIGHT_FT = 20.0
START_BOX = {"u": 1.0, "w": 0.5, "q": 0.01, "theta": 0.02, "x": 20.0, "z": 5.0,
             "v": 0.5, "p": 0.01, "r": 0.01, "phi": 0.02, "psi": 0.05, "y": 20.0}
"""Half-widths of the uniform start perturbations (ft, ft/s, rad, rad/s)."""
LINEAR_SPEED = (2.0, 8.0)
OU_TAU_S, OU_SIGMA = 10.0, 2.0
"""Random target: dv = -v / tau dt + sigma dW (ft/s, per axis; stationary std sigma sqrt(tau / 2))."""
OBS_LIMIT = 1e6
MOTIONS = ("static", "linear", "random")
STATE_NAMES = ("u", "w", "q", "theta", "x", "z", "v", "p", "r", "phi", "psi", "y")
ACTION_NAMES = ("elevator", "throttle", "nozzle", "aileron")


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of ``x' = A x + B u`` for ``u`` held over ``dt``: ``(e^{A dt}, int e^{A s} ds B)``.

    Van Loan's block trick: the exponential of ``[[A, B], [0, 0]] dt`` holds both.
    """
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    e = torch.linalg.matrix_exp(torch.from_numpy(block * dt)).numpy()
    return e[:n, :n], e[:n, n:]


def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body -> north-east-down rotation of the 3-2-1 Euler angles (yaw psi, pitch theta, roll phi)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return rz @ ry @ rx


class StrapDownCamera:
    """Pinhole camera fixed to the body: pan (yaw) then tilt (pitch) from the body axes.

    Camera axes: x the optical axis, y image right, z image down. Pixels are measured from the
    image centre (right and down positive), one focal length per axis (module docstring).
    """

    def __init__(self, width=CAMERA["width"], height=CAMERA["height"], hfov_deg=CAMERA["hfov_deg"],
                 vfov_deg=CAMERA["vfov_deg"], pan_deg=CAMERA["pan_deg"], tilt_deg=CAMERA["tilt_deg"]):
        self.half = np.array([width / 2.0, height / 2.0])
        self.focal = self.half / np.tan(np.deg2rad([hfov_deg / 2.0, vfov_deg / 2.0]))
        self.body_from_camera = rotation(0.0, np.deg2rad(tilt_deg), np.deg2rad(pan_deg))

    @property
    def p_max(self) -> float:
        """Distance of an image corner from the centre (the reward's normaliser), 640 px."""
        return float(np.hypot(*self.half))

    def project(self, target_ned, aircraft_ned, euler) -> tuple[np.ndarray, bool]:
        """Pixel position of a point and whether it is in the frame (in front and inside the edges).

        Behind the camera (or on its focal plane) there is no image point: the pixel returned is
        then the far corner (2 x the half-size, signed by the lateral offsets), never NaN.
        """
        d_ned = np.asarray(target_ned, np.float64) - np.asarray(aircraft_ned, np.float64)
        d_cam = self.body_from_camera.T @ (rotation(*euler).T @ d_ned)
        if d_cam[0] <= 1e-9:
            return 2.0 * self.half * np.where(d_cam[1:] < 0, -1.0, 1.0), False
        px = self.focal * d_cam[1:] / d_cam[0]
        inside = bool(np.all(np.abs(px) <= self.half))
        return np.clip(px, -2.0 * self.half, 2.0 * self.half), inside

    def ground_point(self, pixel, aircraft_ned, euler) -> np.ndarray:
        """Where on the ground (down = 0) the ray through ``pixel`` lands (the inverse of ``project``)."""
        ray_cam = np.array([1.0, *(np.asarray(pixel, np.float64) / self.focal)])
        ray = rotation(*euler) @ (self.body_from_camera @ ray_cam)
        if ray[2] <= 0:
            raise ValueError("that pixel looks at or above the horizon")
        s = -aircraft_ned[2] / ray[2]
        return np.asarray(aircraft_ned, np.float64) + s * ray

    def reward(self, pixel) -> float:
        """The seed's Eq. rewards: ``(1 - |p| / |p_max|)^2``."""
        return float((1.0 - np.hypot(*pixel) / self.p_max) ** 2)


class TargetTrackingEnv(gym.Env):
    """The Harrier's linear model, the strap-down camera and a ground target (``motion``)."""

    metadata = {"render_modes": [], "render_fps": CONTROL_HZ}

    def __init__(self, motion: str = "static", control_hz: float = CONTROL_HZ):
        if motion not in MOTIONS:
            raise ValueError(f"motion must be one of {MOTIONS}")
        if control_hz <= 0:
            raise ValueError("control_hz must be > 0")
        self.motion, self.dt = motion, 1.0 / control_hz
        self.max_steps = int(round(EPISODE_S * control_hz))
        self.ad_lon, self.bd_lon = zoh(A_LON, B_LON, self.dt)
        self.ad_lat, self.bd_lat = zoh(A_LATD, B_LATD, self.dt)
        self.camera = StrapDownCamera()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(len(ACTION_NAMES),), dtype=np.float32)
        # [X_T, Y_T] in pixels, then the 12 aircraft states (Eq. states' order)
        # (finite bounds, for the env checker: the pixels are within twice the half-size, and no
        # state of a minute inside the safety limits comes near OBS_LIMIT)
        self.observation_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT, shape=(2 + len(STATE_NAMES),), dtype=np.float32)
        self.lon, self.lat = np.zeros(6), np.zeros(6)
        self.target, self.target_vel = np.zeros(3), np.zeros(3)
        self.steps = 0

    # ------------------------------------------------------------------ accessors
    @property
    def time_s(self) -> float:
        return self.steps * self.dt

    def aircraft_ned(self) -> np.ndarray:
        """(north, east, down) in ft: the trim trajectory plus the perturbations x, y, z."""
        return np.array([TRIM["U1_ft_s"] * self.time_s + self.lon[4], self.lat[5], -TRIM["H1_ft"] + self.lon[5]])

    def euler(self) -> tuple[float, float, float]:
        """(phi, theta1 + theta, psi)."""
        return float(self.lat[3]), THETA1 + float(self.lon[3]), float(self.lat[4])

    def pixel(self) -> tuple[np.ndarray, bool]:
        return self.camera.project(self.target, self.aircraft_ned(), self.euler())

    def _obs(self, pixel: np.ndarray) -> np.ndarray:
        return np.clip(np.concatenate([pixel, self.lon, self.lat]), -OBS_LIMIT, OBS_LIMIT).astype(np.float32)

    def _safe(self) -> bool:
        phi, theta, _ = self.euler()
        return abs(phi) <= MAX_ANGLE and abs(theta) <= MAX_ANGLE and -self.aircraft_ned()[2] >= MIN_HEIGHT_FT

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        box = np.array([START_BOX[k] for k in STATE_NAMES])
        start = self.np_random.uniform(-box, box)
        self.lon, self.lat, self.steps = start[:6].copy(), start[6:].copy(), 0
        pixel0 = self.np_random.uniform(-0.5, 0.5, size=2) * self.camera.half  # the central half
        self.target = self.camera.ground_point(pixel0, self.aircraft_ned(), self.euler())
        self.target_vel = np.zeros(3)
        if self.motion == "linear":
            speed, heading = self.np_random.uniform(*LINEAR_SPEED), self.np_random.uniform(0, 2 * np.pi)
            self.target_vel = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
        elif self.motion == "random":
            self.target_vel[:2] = self.np_random.normal(0.0, OU_SIGMA * np.sqrt(OU_TAU_S / 2), size=2)
        pixel, _ = self.pixel()
        return self._obs(pixel), {"in_frame": True, "target_ned": self.target.copy()}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(len(ACTION_NAMES)), -1.0, 1.0) * MAX_DEFLECTION
        self.lon = self.ad_lon @ self.lon + self.bd_lon @ a[:3]
        self.lat = self.ad_lat @ self.lat + self.bd_lat @ np.array([a[3], 0.0])  # rudder removed
        self._move_target()
        self.steps += 1
        pixel, in_frame = self.pixel()
        safe = bool(self._safe())
        reward = self.camera.reward(pixel) if in_frame else 0.0
        terminated = not (in_frame and safe)
        truncated = not terminated and self.steps >= self.max_steps
        in_frame_s = self.time_s if in_frame else self.time_s - self.dt
        # fraction_in_frame: the bench's measure, the share of the minute the target was seen
        info = {"in_frame": in_frame, "safe": safe, "time_in_frame_s": in_frame_s,
                "fraction_in_frame": in_frame_s / EPISODE_S, "success": bool(truncated),
                "target_ned": self.target.copy()}
        return self._obs(pixel), reward, terminated, truncated, info

    def _move_target(self) -> None:
        if self.motion == "random":  # Euler-Maruyama step of the OU velocity
            noise = self.np_random.normal(0.0, OU_SIGMA * np.sqrt(self.dt), size=2)
            self.target_vel[:2] += -self.target_vel[:2] / OU_TAU_S * self.dt + noise
        self.target = self.target + self.target_vel * self.dt
