"""The ground-target tracking env (``col_core/envs/tracking.py``): the seed's matrices, the
zero-order-hold step against a hand-integrated one, the camera on hand-placed points (centre,
edges, behind), the reward, the target motions and the episode's ends."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import col_core  # noqa: F401
from col_core.envs.tracking import (A_LATD, A_LON, B_LATD, B_LON, EPISODE_S, MAX_DEFLECTION, THETA1,
                                    StrapDownCamera, TargetTrackingEnv, zoh)

LEVEL = (0.0, 0.0, 0.0)  # a level aircraft heading north
AT_100FT = np.array([0.0, 0.0, -100.0])


def test_matrices_are_the_seeds():
    assert A_LON.shape == (6, 6) and B_LON.shape == (6, 3) and A_LATD.shape == (6, 6) and B_LATD.shape == (6, 2)
    assert (A_LON[0, 3], A_LON[1, 2], A_LON[2, 3], B_LON[0, 2], B_LON[2, 0]) == (-32.171, 10.1644, 0.0373, -32.667, -4.648)
    assert (A_LATD[0, 2], A_LATD[0, 3], A_LATD[3, 2], B_LATD[1, 0], B_LATD[2, 1]) == (-10.252, 32.171, 0.0122, 13.735, -1.347)
    assert np.all(A_LATD[:, 5] == 0) and A_LATD[5, 0] == 1 and A_LON[4, 0] == 1 and A_LON[5, 1] == 1
    assert math.degrees(THETA1) == pytest.approx(0.6989, abs=1e-3)


def _rk4(a, b, x, u, dt, n=400):
    """Hand integration: n classical Runge-Kutta steps of x' = A x + B u with u held."""
    h = dt / n
    f = lambda s: a @ s + b @ u  # noqa: E731
    for _ in range(n):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)  # noqa: E702
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_one_env_step_matches_a_hand_integrated_step():
    env = TargetTrackingEnv("static")
    env.reset(seed=3)
    lon0, lat0 = env.lon.copy(), env.lat.copy()
    action = np.array([0.3, -0.5, 0.2, -0.7], np.float32)
    env.step(action)
    u = action.astype(np.float64) * MAX_DEFLECTION
    assert np.allclose(env.lon, _rk4(A_LON, B_LON, lon0, u[:3], env.dt), atol=1e-9)
    assert np.allclose(env.lat, _rk4(A_LATD, B_LATD, lat0, np.array([u[3], 0.0]), env.dt), atol=1e-9)


def test_first_order_terms_of_a_tiny_step_are_the_matrices():
    # over 1 ms from theta = 0.01 rad alone, u' = -32.171 theta: u = -3.2171e-4 ft/s
    ad, bd = zoh(A_LON, B_LON, 1e-3)
    x = ad @ np.array([0, 0, 0, 0.01, 0, 0]) + bd @ np.array([0.0, 0.0, 0.01])  # and 0.01 rad of nozzle
    assert x[0] == pytest.approx(1e-3 * (-32.171 * 0.01 - 32.667 * 0.01), rel=1e-3)


def test_camera_centre_edges_and_behind():
    cam = StrapDownCamera()
    # the optical axis: 20 deg below the left wing's line, so the ground point 100 / tan(20 deg) west
    west = 100.0 / math.tan(math.radians(20.0))
    px, inside = cam.project([0.0, -west, 0.0], AT_100FT, LEVEL)
    assert inside and np.allclose(px, [0.0, 0.0], atol=1e-9)
    # 45 deg from the axis towards the nose is the right edge (image right = the nose's side)
    axis = np.array([0.0, -math.cos(math.radians(20.0)), math.sin(math.radians(20.0))])
    right = np.array([1.0, 0.0, 0.0])
    for sign, edge in ((1, 512.0), (-1, -512.0)):
        px, _ = cam.project(AT_100FT + 100 * (axis + sign * right), AT_100FT, LEVEL)
        assert px[0] == pytest.approx(edge) and abs(px[1]) < 1e-9
        assert cam.project(AT_100FT + 100 * (axis + sign * 0.99 * right), AT_100FT, LEVEL)[1]
        assert not cam.project(AT_100FT + 100 * (axis + sign * 1.01 * right), AT_100FT, LEVEL)[1]
    # 15 deg below and above the axis: the bottom and top edges (5 and 35 deg below the horizon)
    for dep, edge in ((35.0, 384.0), (5.0, -384.0)):
        ground = [0.0, -100.0 / math.tan(math.radians(dep)), 0.0]
        px, _ = cam.project(ground, AT_100FT, LEVEL)
        assert px[1] == pytest.approx(edge) and abs(px[0]) < 1e-9
    # a point out of the right wing is behind the camera: out of frame, pixel finite
    px, inside = cam.project([0.0, 200.0, 0.0], AT_100FT, LEVEL)
    assert not inside and np.all(np.isfinite(px))
    # straight below is 70 deg off the axis, beyond the 15 deg half-VFOV
    assert not cam.project([0.0, 0.0, 0.0], AT_100FT, LEVEL)[1]


def test_ground_point_inverts_project_under_any_attitude():
    cam = StrapDownCamera()
    euler = (0.1, 0.05, -0.3)
    for pixel in ([0.0, 0.0], [300.0, -200.0], [-500.0, 380.0]):
        g = cam.ground_point(pixel, AT_100FT, euler)
        assert g[2] == pytest.approx(0.0) and np.allclose(cam.project(g, AT_100FT, euler)[0], pixel, atol=1e-6)


def test_reward_is_one_at_the_centre_and_zero_at_a_corner():
    cam = StrapDownCamera()
    assert cam.p_max == 640.0 and cam.reward([0, 0]) == 1.0 and cam.reward([512, -384]) == pytest.approx(0.0)
    assert cam.reward([320, 0]) == pytest.approx(0.25)


def test_target_motions():
    speeds = {}
    for motion in ("static", "linear", "random"):
        env = TargetTrackingEnv(motion)
        env.reset(seed=5)
        track = [env.target.copy()]
        for _ in range(5):
            env.step(np.zeros(4, np.float32))
            track.append(env.target.copy())
        steps = np.diff(np.array(track), axis=0) / env.dt
        assert np.all(np.array(track)[:, 2] == 0.0)  # on the ground
        speeds[motion] = steps
    assert np.all(speeds["static"] == 0)
    assert np.allclose(speeds["linear"], speeds["linear"][0]) and 2.0 <= np.linalg.norm(speeds["linear"][0]) <= 8.0
    assert not np.allclose(speeds["random"], speeds["random"][0])


def test_episode_starts_in_frame_and_ends_when_the_target_leaves_it():
    env = gym.make("col/TargetTracking-v0")
    obs, info = env.reset(seed=0)
    assert info["in_frame"] and np.all(np.abs(obs[:2]) <= [256, 192])
    # full nozzle aft: the aircraft accelerates forward, the static target slides out of the frame
    for n in range(1, 301):
        obs, reward, terminated, truncated, info = env.step(np.array([0, 0, -1, 0], np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated and n < 300
    assert not (info["in_frame"] and info["safe"]) and (info["in_frame"] or reward == 0.0)
    assert info["fraction_in_frame"] == pytest.approx(info["time_in_frame_s"] / EPISODE_S)


def test_the_minute_truncates_with_the_target_in_frame():
    env = TargetTrackingEnv("static")
    env.reset(seed=0)
    env.steps = env.max_steps - 1  # the last step of the minute
    _, reward, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    assert truncated and not terminated and info["success"] and info["fraction_in_frame"] == 1.0 and 0 < reward <= 1


def test_unsafe_attitude_terminates():
    env = TargetTrackingEnv("static")
    env.reset(seed=0)
    env.lat[3] = math.radians(31.0)  # beyond the 30 deg bank limit
    _, _, terminated, _, info = env.step(np.zeros(4, np.float32))
    assert terminated and not info["safe"]
