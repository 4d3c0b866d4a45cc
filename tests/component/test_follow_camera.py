"""The 3D view follows the drone (keeping the person's orbit), can be told not to, and colours
the trail by who flew."""

from __future__ import annotations

import time

import msgspec
import numpy as np
import pytest
import viser
from viser import _messages
from websockets.sync.client import connect

from app.viewer import TRAIL_COLORS, Trail, Viewer, follow
from col_core.envs.quadrotor.landing import QuadrotorLandingEnv
from tests.helpers import free_port, viser_messages

pytestmark = pytest.mark.timeout(60)


def test_follow_carries_the_view_along_and_keeps_its_orbit():
    pos, look = follow((-11.0, -7.0, 9.0), (0.0, 0.0, 3.5), (2.0, 1.0, 8.0))
    np.testing.assert_allclose(look, (2.0, 1.0, 8.0))
    np.testing.assert_allclose(pos - look, np.subtract((-11.0, -7.0, 9.0), (0.0, 0.0, 3.5)))


def test_the_trail_takes_the_colour_of_who_flew():
    t = Trail(spacing=0.0)
    for i, who in enumerate(["agent", "agent", "human", "human"]):
        t.add(float(i), 0.0, 1.0, TRAIL_COLORS[who])
    c = t.colors()
    assert c.shape == (3, 2, 3) and c.dtype == np.uint8
    assert tuple(c[0, 0]) == TRAIL_COLORS["agent"] and tuple(c[2, 1]) == TRAIL_COLORS["human"]


def _camera_moves(ws, seconds: float) -> list[tuple[float, ...]]:
    """Look-at points the server sent to this browser."""
    seen, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            raw = ws.recv(timeout=0.2)
        except TimeoutError:
            continue
        for m in viser_messages(raw):
            if m.get("type") == "SetCameraLookAtMessage":
                seen.append(tuple(m["look_at"]))
    return seen


def test_the_view_follows_the_drone_until_told_not_to():
    env = QuadrotorLandingEnv()
    v = Viewer(env.model, port=free_port()).start()
    try:
        with connect(f"ws://127.0.0.1:{v.port}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
            camera = _messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0), position=(-11.0, -7.0, 9.0), fov=1.0, near=0.01, far=1000.0,
                image_height=480, image_width=640, look_at=(0.0, 0.0, 3.5), up_direction=(0.0, 0.0, 1.0))
            ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            end = time.monotonic() + 3.0
            while v.stats()["clients"] < 1 and time.monotonic() < end:
                time.sleep(0.02)
            v.update((3.0, -2.0, 12.0), (1.0, 0.0, 0.0, 0.0), new_episode=True)
            moves = _camera_moves(ws, 1.5)
            assert moves and np.allclose(moves[-1], (3.0, -2.0, 12.0)), moves
            v.follow = False  # the panel's checkbox: the fixed view again
            v.update((5.0, 5.0, 5.0), (1.0, 0.0, 0.0, 0.0), new_episode=True)
            assert not any(np.allclose(m, (5.0, 5.0, 5.0)) for m in _camera_moves(ws, 1.0))
    finally:
        v.stop()
