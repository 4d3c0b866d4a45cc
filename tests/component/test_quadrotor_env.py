"""Component tests of col/QuadrotorLanding-v0 and its variants (their rules; the env checker, finite
observations and seeded determinism are test_envs.py's, for every registered id)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import col_core  # noqa: F401  (registers the envs)
from col_core.envs.quadrotor import QuadrotorLandingConfig, QuadrotorLandingEnv
from col_core.envs.quadrotor.autopilot import V_HEAVE_MAX, V_LAT_MAX, V_LON_MAX, YAW_RATE_MAX
from col_core.envs.quadrotor.gusts import GustConfig
from col_core.envs.quadrotor.landing import MAX_STEPS, OBS_NAMES, PAD_RADIUS

IDS = {"col/QuadrotorLanding-v0": 4, "col/QuadrotorLanding3Action-v0": 3, "col/QuadrotorLanding2Action-v0": 2}


@pytest.mark.parametrize("env_id", IDS)
def test_centred_sticks_pay_nothing_before_the_end_and_report_the_landing_info(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=3)
    assert obs.shape == (len(OBS_NAMES),)
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert reward == 0.0 and not terminated and not truncated
    assert {"success", "r_rel", "touchdown_speed", "gust"} <= set(info)


def test_start_is_random_xy_at_fixed_height_over_pad():
    env = QuadrotorLandingEnv()
    starts = np.array([env.reset(seed=s)[0][:3] for s in range(50)])
    assert np.ptp(starts[:, 2]) == 0.0
    assert np.isclose(starts[0, 2], env.pad_centre[2] + env.config.start_height)
    assert np.all(np.abs(starts[:, :2]) <= env.config.start_xy_range)
    assert np.std(starts[:, 0]) > 1.0 and np.std(starts[:, 1]) > 1.0


def _hold(env, action, steps):
    obs, _ = env.reset(seed=0, options={"start_xy": (0.0, 0.0)})
    for _ in range(steps):
        obs, *_ = env.step(np.asarray(action, np.float32))
    return obs


@pytest.mark.parametrize(
    "axis, stick, index, expected",
    [
        (0, 0.8, 7, -0.8 * V_LAT_MAX),  # roll right -> world -y at heading 0
        (0, -0.6, 7, 0.6 * V_LAT_MAX),
        (1, 0.8, 6, 0.8 * V_LON_MAX),  # pitch forward -> world +x
        (1, -0.6, 6, -0.6 * V_LON_MAX),
        (3, 0.5, 8, 0.5 * V_HEAVE_MAX),  # throttle up -> climb
        (3, -0.8, 8, -0.8 * V_HEAVE_MAX),
        (2, 0.6, 11, -0.6 * YAW_RATE_MAX),  # yaw right -> clockwise (negative z rate)
    ],
)
def test_autopilot_step_response_holds_documented_velocity(axis, stick, index, expected):
    env = QuadrotorLandingEnv(gusts=False)
    action = np.zeros(4)
    action[axis] = stick
    obs = _hold(env, action, 32)  # about 3 s
    assert obs[index] == pytest.approx(expected, rel=0.05, abs=0.02)
    others = [i for i in (6, 7, 8, 11) if i != index]
    assert np.all(np.abs(obs[others]) < 0.05)
    assert max(abs(obs[3]), abs(obs[4])) < 0.05  # level again once the speed is reached


def test_hover_with_centred_sticks_stays_put():
    env = QuadrotorLandingEnv(gusts=False)
    start, _ = env.reset(seed=0)
    obs = _hold(env, np.zeros(4), 50)
    np.testing.assert_allclose(obs[:3], [0.0, 0.0, start[2]], atol=0.02)


def test_two_action_variant_descends_at_constant_rate_and_yaw_zero():
    env = QuadrotorLandingEnv(gusts=False, n_actions=2)
    env.reset(seed=0)
    for _ in range(40):
        obs, *_ = env.step(np.zeros(2, np.float32))
    assert obs[8] == pytest.approx(-0.5 * V_HEAVE_MAX, rel=0.05)
    assert abs(obs[5]) < 1e-3


def test_reward_zero_until_the_last_step_then_one_over_one_plus_r_squared():
    env = QuadrotorLandingEnv(gusts=False)
    obs, _ = env.reset(seed=0, options={"start_xy": (6.0, 0.0)})
    rewards = []
    while True:  # fall straight down next to the vehicle: lands on the ground
        obs, r, term, trunc, info = env.step(np.array([0, 0, 0, -1], np.float32))
        rewards.append(r)
        if term or trunc:
            break
    assert term and not trunc and info["contact"] == "ground"
    assert all(r == 0.0 for r in rewards[:-1])
    assert rewards[-1] == pytest.approx(1.0 / (1.0 + info["r_rel"] ** 2))
    assert not info["success"]
    assert info["r_rel"] == pytest.approx(math.hypot(6.0, 1.52), abs=0.1)
    assert info["touchdown_speed"] == pytest.approx(1.0, abs=0.15)


def test_landing_on_the_pad_centre_is_a_success():
    env = QuadrotorLandingEnv(gusts=False)
    env.reset(seed=0, options={"start_xy": (0.0, 0.0)})
    while True:
        obs, r, term, trunc, info = env.step(np.array([0, 0, 0, -1], np.float32))
        if term or trunc:
            break
    assert term and info["contact"] == "pad" and info["success"]
    assert r == pytest.approx(1.0 / (1.0 + info["r_rel"] ** 2)) and r > 0.99


def test_landing_on_the_roof_off_the_pad_fails():
    env = QuadrotorLandingEnv(gusts=False)
    env.reset(seed=0, options={"start_xy": (1.2, 0.0)})
    while True:
        *_, term, trunc, info = env.step(np.array([0, 0, 0, -1], np.float32))
        if term or trunc:
            break
    assert info["contact"] == "vehicle" and not info["success"]
    assert info["r_horizontal"] > PAD_RADIUS


def test_time_limit_truncates_and_pays_the_reward():
    env = QuadrotorLandingEnv(QuadrotorLandingConfig(max_steps=7, gusts=GustConfig(enabled=False)))
    env.reset(seed=0)
    for i in range(7):
        *_, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert trunc and not term and info["contact"] is None and not info["success"]
    assert r == pytest.approx(1.0 / (1.0 + info["r_rel"] ** 2))
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4, np.float32))
    assert QuadrotorLandingConfig().max_steps == MAX_STEPS == 500


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, 0], "abcd", [[0, 0], [0, 0, 1]]])
def test_bad_actions_are_refused_with_a_clear_error(bad):
    env = QuadrotorLandingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(bad)
    env.step(np.zeros(4, np.float32))  # still usable afterwards


def test_out_of_range_actions_are_clipped():
    a, b = QuadrotorLandingEnv(gusts=False), QuadrotorLandingEnv(gusts=False)
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    for _ in range(5):
        oa, *_ = a.step(np.array([5, -3, 2, -9], np.float32))
        ob, *_ = b.step(np.array([1, -1, 1, -1], np.float32))
    np.testing.assert_array_equal(oa, ob)


def test_viewer_gets_body_poses_and_inner_frames_without_rendering():
    env = QuadrotorLandingEnv()
    env.reset(seed=0)
    env.step(np.array([0.5, 0.5, 0, 0], np.float32))
    poses = env.body_poses()
    assert set(poses) == {"vehicle", "x2"}
    pos, quat = poses["x2"]
    np.testing.assert_allclose(pos, env.drone_position())
    assert np.isclose(np.linalg.norm(quat), 1.0)
    assert len(env.frames) == env.config.inner_updates
    assert all(len(f) == 7 for f in env.frames)
    # The frames move along the trajectory (not one pose repeated).
    assert len({f[:3] for f in env.frames}) == len(env.frames)


def test_config_rejects_nonsense():
    with pytest.raises(ValueError):
        QuadrotorLandingConfig(n_actions=5)
    with pytest.raises(ValueError):
        QuadrotorLandingConfig(inner_updates=5)
    with pytest.raises(ValueError):
        GustConfig(start_prob=1.5)


def test_mixer_produces_the_requested_thrust_and_torques():
    """The autopilot's unmixing is the exact inverse of the model's rotor geometry."""
    env = QuadrotorLandingEnv()
    ap = env.autopilot
    unmix = np.array(ap._unmix)
    wrench = np.array([14.0, 0.05, -0.03, 0.01])  # collective N, roll, pitch, yaw torque N m
    forces = unmix @ wrench
    com = env.model.body_ipos[env.model.body("x2").id]
    total = np.zeros(4)
    for j in range(env.model.nu):
        act = env.model.actuator(j)
        x, y, _ = env.model.site_pos[act.trnid[0]] - com
        total += forces[j] * np.array([1.0, y, -x, act.gear[5]])
    np.testing.assert_allclose(total, wrench, atol=1e-9)
    assert ap.hover_thrust == pytest.approx(1.325 * 9.81 / 4)
