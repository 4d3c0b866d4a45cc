"""The pad's pinhole projection: hand-computed cases and agreement with the MJCF camera."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.envs.quadrotor.camera import PAD_NOT_VISIBLE, Intrinsics, project_pad
from col_core.envs.quadrotor.landing import PAD_RADIUS

F = 160.0  # 320 px wide, 90 degree horizontal field of view


def test_intrinsics():
    intr = Intrinsics()
    assert intr.focal == pytest.approx(F)
    assert intr.fovy_deg == pytest.approx(math.degrees(2 * math.atan(120 / 160)))
    with pytest.raises(ValueError):
        Intrinsics(hfov_deg=180)


def test_pad_straight_below_is_centred():
    u, v, r = project_pad((0.0, 0.0, -8.0), 0.5)
    assert (u, v) == (160.0, 120.0)
    assert r == pytest.approx(F * 0.5 / 8.0)  # 10 px


def test_pad_behind_the_nose_appears_low_in_the_image():
    # Drone 2 m ahead (+x) of the pad, 8 m up: the pad is behind it, image top is the nose.
    u, v, r = project_pad((-2.0, 0.0, -8.0), 0.5)
    assert u == pytest.approx(160.0)
    assert v == pytest.approx(120.0 + F * 2.0 / 8.0)
    assert r == pytest.approx(10.0)


def test_pad_to_the_right_appears_right():
    # Drone 1 m to the left (+y) of the pad: the pad lies to its right (-y in the body frame).
    u, v, _ = project_pad((0.0, -1.0, -4.0), 0.5)
    assert u == pytest.approx(160.0 + F * 1.0 / 4.0)
    assert v == pytest.approx(120.0)


@pytest.mark.parametrize("rel", [(-10.0, 0.0, -8.0), (0.0, 9.0, -8.0), (0.0, 0.0, 3.0), (0.0, 0.0, 0.0)])
def test_out_of_view_gives_the_sentinel(rel):
    assert project_pad(rel, 0.5) == PAD_NOT_VISIBLE == (-1.0, -1.0, 0.0)


def test_edge_of_image_is_inside_then_outside():
    # u = 160 + 160 * x / 8; x = 7.99 gives u < 320 (visible), x = 8 gives u = 320 (not).
    assert project_pad((0.0, -7.99, -8.0), 0.5)[2] > 0
    assert project_pad((0.0, -8.0, -8.0), 0.5) == PAD_NOT_VISIBLE


def _mujoco_projection(env: QuadrotorLandingEnv):
    """Project the pad centre with MuJoCo's own camera pose (x right, y up, looking along -z)."""
    m, d = env.model, env.data
    mujoco.mj_forward(m, d)
    cam = m.camera("down").id
    rot = d.cam_xmat[cam].reshape(3, 3)
    p = rot.T @ (env.pad_centre - d.cam_xpos[cam])
    depth = -p[2]
    fy = (240 / 2) / math.tan(math.radians(m.cam_fovy[cam]) / 2)
    return 160 + fy * p[0] / depth, 120 - fy * p[1] / depth, fy * PAD_RADIUS / depth


def test_observation_agrees_with_the_mjcf_camera_in_tilted_poses():
    env = QuadrotorLandingEnv(gusts=False)
    rng = np.random.default_rng(0)
    q = env._qadr
    checked = 0
    for _ in range(200):
        env.reset(seed=0)
        env.data.qpos[q : q + 3] = (*rng.uniform(-3, 3, 2), rng.uniform(3, 10))
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, rng.uniform(-0.4, 0.4, 3), "XYZ")
        env.data.qpos[q + 3 : q + 7] = quat
        obs = env._observation()
        u, v, r = _mujoco_projection(env)
        if 0 <= u < 320 and 0 <= v < 240:
            np.testing.assert_allclose(obs[12:], [u, v, r], rtol=1e-4, atol=1e-3)
            checked += 1
        else:
            assert tuple(obs[12:]) == PAD_NOT_VISIBLE
    assert checked > 100
