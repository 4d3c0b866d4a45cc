"""``col/QuadrotorLanding-v0``: land a quadrotor on a pad on top of a static ground vehicle.

The task of the seed's demonstrations + interventions chapter and of the CoL actor-critic
chapter (SPEC §3), rebuilt on MuJoCo. See docs/quadrotor.md for every constant and rule.

Per control step (10.5 Hz): the stick axes become reference velocities (``autopilot``), the gust
model adds its offset (``gusts``), then the autopilot runs ``inner_updates`` times, each
followed by ``mj_step(nstep=physics_per_inner)`` with the rotor thrusts held. Contacts are
checked after each inner update, so a touchdown ends the step within a few milliseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources

import gymnasium as gym
import mujoco
import numpy as np

from col_core.envs.quadrotor.autopilot import (
    Autopilot,
    AutopilotGains,
    control_timing,
    heading_to_world,
    quat_to_euler,
    sticks_to_reference,
)
from col_core.envs.quadrotor.camera import project_pad
from col_core.envs.quadrotor.gusts import GustConfig, GustModel

CONTROL_HZ = 10.5
PHYSICS_PER_CONTROL = 24  # 1/252 s timestep in the MJCF
MAX_STEPS = 500
PAD_RADIUS = 0.5  # m, the pad disc in the MJCF
SUCCESS_RADIUS = 0.5  # m, horizontal distance from the pad centre at touchdown (the seed's rule)
START_HEIGHT = 8.0  # m above the pad's top surface
START_XY_RANGE = 3.0  # m, start x and y each uniform in [-range, range] around the pad centre
DESCENT_THROTTLE = -0.5  # throttle held by the 2-action variant (0.5 m/s descent)

OBS_NAMES = (
    "x", "y", "z",  # position, m; x, y relative to the pad centre, z above the ground
    "roll", "pitch", "yaw",  # rad
    "vx", "vy", "vz",  # world-frame linear velocity, m/s
    "p", "q", "r",  # body-frame angular velocity, rad/s
    "pad_u", "pad_v", "pad_radius",  # pixels in the 320x240 downward camera; (-1, -1, 0) = not seen
)
ACTION_NAMES = ("roll", "pitch", "yaw", "throttle")
OBS_DIM, ACT_DIM = len(OBS_NAMES), len(ACTION_NAMES)  # the task's sizes, exported once (the store, sim, worker)

#: Observation bounds. Generous physical limits (an episode cannot fly further than ~110 m in
#: 500 steps); values are clipped to them so that every observation is inside the space.
PAD_RADIUS_MAX_PX = 400.0  # the apparent radius saturates here (the pad fills the view)
OBS_LOW = np.array(
    [-200, -200, -5, -math.pi, -math.pi / 2, -math.pi, -50, -50, -50, -100, -100, -100, -1, -1, 0],
    dtype=np.float32,
)
OBS_HIGH = np.array(
    [200, 200, 200, math.pi, math.pi / 2, math.pi, 50, 50, 50, 100, 100, 100, 320, 240, PAD_RADIUS_MAX_PX],
    dtype=np.float32,
)


@dataclass(frozen=True)
class QuadrotorLandingConfig:
    """Everything that defines one variant of the landing task."""

    n_actions: int = 4
    """4: roll, pitch, yaw, throttle; 3: roll, pitch, throttle (yaw 0); 2: roll, pitch
    (yaw 0, throttle held at ``DESCENT_THROTTLE``)."""
    gusts: GustConfig = field(default_factory=GustConfig)
    """The seed's gust model; ``GustConfig(enabled=False)`` for calm air."""
    start_height: float = START_HEIGHT
    """Start height above the pad's top surface, m."""
    start_xy_range: float = START_XY_RANGE
    """Start x and y are each uniform in [-range, range] around the pad centre, m."""
    max_steps: int = MAX_STEPS
    """Episode length limit in control steps (truncation)."""
    inner_updates: int = 4
    """Autopilot updates per control step (42 Hz); must divide ``PHYSICS_PER_CONTROL``."""
    gains: AutopilotGains = field(default_factory=AutopilotGains)
    """Autopilot gains."""

    def __post_init__(self) -> None:
        if self.n_actions not in (2, 3, 4):
            raise ValueError("n_actions must be 2, 3 or 4")
        if self.inner_updates <= 0 or PHYSICS_PER_CONTROL % self.inner_updates:
            raise ValueError(f"inner_updates must divide {PHYSICS_PER_CONTROL}")
        if self.start_height <= 0.5 or self.start_xy_range < 0 or self.max_steps <= 0:
            raise ValueError("start_height > 0.5, start_xy_range >= 0 and max_steps > 0 required")


def _load_model() -> mujoco.MjModel:
    xml = resources.files("col_core.envs.quadrotor").joinpath("assets/quadrotor.xml")
    with resources.as_file(xml) as path:
        return mujoco.MjModel.from_xml_path(str(path))


class QuadrotorLandingEnv(gym.Env):
    """The quadrotor landing task (sparse reward ``1 / (1 + r_rel^2)`` at the last step)."""

    metadata = {"render_modes": [], "render_fps": CONTROL_HZ}

    def __init__(self, config: QuadrotorLandingConfig | None = None, **overrides):
        if config is None:
            gust_flag = overrides.pop("gusts", True)
            if isinstance(gust_flag, bool):
                overrides["gusts"] = GustConfig(enabled=gust_flag)
            else:
                overrides["gusts"] = gust_flag
            config = QuadrotorLandingConfig(**overrides)
        elif overrides:
            raise TypeError("pass either a config or keyword overrides, not both")
        self.config = config
        self.model = _load_model()
        self.data = mujoco.MjData(self.model)
        self.autopilot = Autopilot(self.model, gains=config.gains)
        self.dt, self._phys_per_inner = control_timing(self.model, CONTROL_HZ, PHYSICS_PER_CONTROL,
                                                       config.inner_updates)
        self._x2 = self.model.body("x2").id
        self._qadr = self.model.jnt_qposadr[self.model.body_jntadr[self._x2]]
        self._vadr = self.model.jnt_dofadr[self.model.body_jntadr[self._x2]]
        self.pad_centre = np.array(self.model.site("pad_centre").pos, dtype=np.float64)
        self._pad_xyz = tuple(self.pad_centre.tolist())
        self._geom_kind = self._classify_geoms()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (config.n_actions,), np.float32)
        self.observation_space = gym.spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
        self._gust = GustModel(config.gusts, self.dt, np.random.default_rng(0))
        self.frames: list[tuple[float, ...]] = []
        self._steps = 0
        self._done = True

    # ---------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        rng = self.np_random
        r = self.config.start_xy_range
        x, y = (float(v) for v in rng.uniform(-r, r, size=2))
        if options and "start_xy" in options:
            x, y = (float(v) for v in options["start_xy"])
        q = self._qadr
        self.data.qpos[q : q + 3] = (x, y, self.pad_centre[2] + self.config.start_height)
        self.data.qpos[q + 3 : q + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.ctrl[:] = self.autopilot.hover_thrust
        mujoco.mj_forward(self.model, self.data)
        self._gust = GustModel(self.config.gusts, self.dt, np.random.default_rng(rng.integers(2**63)))
        self._steps = 0
        self._done = False
        self.frames = [self._drone_pose()]  # drone (x, y, z, qw, qx, qy, qz) at each inner update
        return self._observation(), self._info(contact=None, speed=None)

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        roll, pitch, yaw, throttle = self._full_action(action)
        v_lat, v_lon, yaw_rate, v_z = sticks_to_reference(roll, pitch, yaw, throttle)
        gust = self._gust.step()
        m, d, q, v = self.model, self.data, self._qadr, self._vadr
        qpos, qvel, ctrl, thrusts = d.qpos, d.qvel, d.ctrl, self.autopilot.thrusts
        gx, gy, gz = gust.tolist()
        contact, speed = None, None
        frames = self.frames = []
        for _ in range(self.config.inner_updates):
            qp = qpos[q : q + 7].tolist()
            qv = qvel[v : v + 6].tolist()
            euler = quat_to_euler(qp[3], qp[4], qp[5], qp[6])
            vx, vy = heading_to_world(v_lat, v_lon, euler[2])
            ctrl[:] = thrusts(euler, qv, vx + gx, vy + gy, v_z + gz, yaw_rate)
            mujoco.mj_step(m, d, self._phys_per_inner)
            frames.append(tuple(qpos[q : q + 7].tolist()))
            if d.ncon:
                contact = self._contact_kind()
                if contact is not None:
                    speed = math.sqrt(qv[0] ** 2 + qv[1] ** 2 + qv[2] ** 2)
                    break
        self._steps += 1
        terminated = contact is not None
        truncated = not terminated and self._steps >= self.config.max_steps
        self._done = terminated or truncated
        info = self._info(contact, speed)
        reward = 1.0 / (1.0 + info["r_rel"] ** 2) if self._done else 0.0
        info["gust"] = gust.copy()
        return self._observation(), reward, terminated, truncated, info

    # ---------------------------------------------------------------- accessors
    @property
    def step_count(self) -> int:
        return self._steps

    def drone_position(self) -> np.ndarray:
        return self.data.qpos[self._qadr : self._qadr + 3].copy()

    def body_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World pose (position, quaternion w x y z) of every body, for a viewer."""
        q = self._qadr
        out = {}
        for b in range(1, self.model.nbody):
            name = self.model.body(b).name
            if b == self._x2:
                out[name] = (self.data.qpos[q : q + 3].copy(), self.data.qpos[q + 3 : q + 7].copy())
            else:
                out[name] = (self.model.body_pos[b].copy(), self.model.body_quat[b].copy())
        return out

    # ---------------------------------------------------------------- internals
    def _full_action(self, action):
        try:
            a = np.asarray(action, dtype=np.float64).reshape(-1).tolist()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must be {self.config.n_actions} numbers: {exc}") from None
        if len(a) != self.config.n_actions:
            raise ValueError(f"action must have {self.config.n_actions} values, got shape {np.shape(action)}")
        if not all(math.isfinite(x) for x in a):
            raise ValueError("action contains NaN or infinity")
        a = [-1.0 if x < -1.0 else 1.0 if x > 1.0 else x for x in a]
        if self.config.n_actions == 4:
            return a
        if self.config.n_actions == 3:
            return a[0], a[1], 0.0, a[2]
        return a[0], a[1], 0.0, DESCENT_THROTTLE

    def _drone_pose(self) -> tuple[float, ...]:
        return tuple(self.data.qpos[self._qadr : self._qadr + 7].tolist())

    def _classify_geoms(self) -> list[str | None]:
        kinds: list[str | None] = []
        ground = self.model.geom("ground").id
        pad = self.model.geom("pad").id
        vehicle = self.model.body("vehicle").id
        for g in range(self.model.ngeom):
            if g == ground:
                kinds.append("ground")
            elif g == pad:
                kinds.append("pad")
            elif self.model.geom_bodyid[g] == vehicle:
                kinds.append("vehicle")
            else:
                kinds.append(None)
        return kinds

    def _contact_kind(self) -> str | None:
        """What the drone touches: 'pad' wins over 'vehicle' over 'ground'; None if nothing."""
        found = set()
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            for g in (c.geom1, c.geom2):
                kind = self._geom_kind[g]
                if kind is not None:
                    found.add(kind)
        for kind in ("pad", "vehicle", "ground"):
            if kind in found:
                return kind
        return None

    def _observation(self) -> np.ndarray:
        q, v = self._qadr, self._vadr
        x, y, z, qw, qx, qy, qz = self.data.qpos[q : q + 7].tolist()
        roll, pitch, yaw = quat_to_euler(qw, qx, qy, qz)
        px, py, pz = self._pad_xyz
        u, v_px, r_px = project_pad(_world_to_body(qw, qx, qy, qz, (px - x, py - y, pz - z)), PAD_RADIUS)
        obs = [x - px, y - py, z, roll, pitch, yaw]
        obs += self.data.qvel[v : v + 6].tolist()
        obs += [u, v_px, r_px]
        return np.clip(np.asarray(obs, dtype=np.float32), OBS_LOW, OBS_HIGH)

    def _info(self, contact: str | None, speed: float | None) -> dict:
        """Outcome so far. ``touchdown_speed`` (m/s, just before first contact) and ``contact``
        ('pad', 'vehicle', 'ground') are None while airborne."""
        x, y, z = self.data.qpos[self._qadr : self._qadr + 3].tolist()
        px, py, pz = self._pad_xyz
        horizontal = math.hypot(x - px, y - py)
        success = contact in ("pad", "vehicle") and horizontal <= SUCCESS_RADIUS
        return {
            "success": bool(success),
            "r_rel": math.sqrt(horizontal * horizontal + (z - pz) ** 2),
            "r_horizontal": horizontal,
            "touchdown_speed": speed,
            "contact": contact,
            "step": self._steps,
        }


def _world_to_body(w: float, x: float, y: float, z: float, vec):
    """Rotate a world vector into the body frame of unit quaternion (w, x, y, z): R^T v."""
    vx, vy, vz = vec
    r00 = 1 - 2 * (y * y + z * z); r01 = 2 * (x * y - w * z); r02 = 2 * (x * z + w * y)  # noqa: E702
    r10 = 2 * (x * y + w * z); r11 = 1 - 2 * (x * x + z * z); r12 = 2 * (y * z - w * x)  # noqa: E702
    r20 = 2 * (x * z - w * y); r21 = 2 * (y * z + w * x); r22 = 1 - 2 * (x * x + y * y)  # noqa: E702
    return (
        r00 * vx + r10 * vy + r20 * vz,
        r01 * vx + r11 * vy + r21 * vz,
        r02 * vx + r12 * vy + r22 * vz,
    )
