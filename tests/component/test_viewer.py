"""The viser viewer: served on the port it reports, scene built from the MJCF, poses pushed at
most ~30 times a second from a real flown episode, trail reset per episode, port handling (component tier; the
frame player and the trail alone are tests/unit/test_viewer.py)."""

from __future__ import annotations

import time
import urllib.request

import msgspec
import numpy as np
import pytest
import viser
from viser import _messages
from websockets.sync.client import connect

from app.viewer import Viewer
from col_core.envs.quadrotor.landing import QuadrotorLandingEnv
from col_core.pilots import QuadrotorPilot
from tests.helpers import free_port, port_is_free, viser_messages


@pytest.fixture(scope="module")
def env():
    return QuadrotorLandingEnv()


@pytest.fixture
def viewer(env):
    v = Viewer(env.model, port=free_port()).start()
    yield v
    v.stop()


def _fly(env, viewer, seconds: float, seed: int = 0) -> None:
    """Fly the scripted pilot in real time (10.5 Hz), feeding each step's frames to the viewer."""
    pilot = QuadrotorPilot()
    obs, _ = env.reset(seed=seed, options={"start_xy": (2.0, -1.5)})
    pilot.reset()
    viewer.update_many(env.frames, new_episode=True)
    t0 = time.monotonic()
    for i in range(round(seconds * 10.5)):
        obs, _, terminated, truncated, _ = env.step(pilot.act(obs))
        viewer.update_many(env.frames)
        if terminated or truncated:
            break
        time.sleep(max(0.0, t0 + (i + 1) / 10.5 - time.monotonic()))


def _wait(predicate, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_serves_viser_client_on_the_port_it_reports(viewer):
    assert viewer.port == viewer.server.get_port()
    with urllib.request.urlopen(f"http://127.0.0.1:{viewer.port}/", timeout=5) as r:
        assert r.status == 200
        html = r.read().decode()
    assert "<html" in html.lower() and "viser" in html.lower()


def test_scene_has_ground_van_pad_drone_camera_view_and_trail(viewer, env):
    nodes = viewer.nodes
    for name in ("/ground", "/vehicle", "/vehicle/vehicle_body", "/vehicle/pad", "/x2", "/x2/down", "/trail"):
        assert name in nodes, name
    pad = nodes["/vehicle/pad"]
    assert isinstance(pad, viser.CylinderHandle)
    assert pad.radius == pytest.approx(0.5) and pad.height == pytest.approx(0.02)
    assert np.allclose(pad.position, (0, 0, 1.51))
    # The drone is one frame with its visual geoms as children (collision geoms are not drawn).
    assert viewer.drone_node is nodes["/x2"]
    drone_geoms = [n for n in nodes if n.startswith("/x2/vis_") and n.count("/") == 2]
    assert len(drone_geoms) == 9
    assert not any(n.startswith("/x2/rotor") for n in nodes)
    assert np.allclose(viewer.drone_node.position, env.model.body("x2").pos)
    assert not nodes["/trail"].visible  # nothing flown yet
    assert tuple(viewer.server.initial_camera.look_at) != (0.0, 0.0, 0.0)


def test_flown_episode_is_pushed_paced_and_ends_on_the_last_pose(viewer, env):
    pushes = viewer.stats()["pushes"]
    started = time.monotonic()
    _fly(env, viewer, seconds=2.2)
    stats = viewer.stats()
    elapsed = time.monotonic() - started
    # at most one push per tick of rate_hz and one trail redraw per 1 / trail_hz, however loaded the
    # machine (a slow one pushes less; the push rate and skipped poses are `col bench serve`'s)
    assert 1 <= stats["pushes"] - pushes <= elapsed * viewer.rate_hz + 2, (stats, elapsed)
    assert stats["frames_in"] >= 80
    last = env.frames[-1]
    assert _wait(lambda: viewer.stats()["backlog"] == 0)
    assert _wait(lambda: np.allclose(viewer.drone_node.position, last[:3], atol=1e-9))  # the last pose is shown
    assert np.allclose(viewer.drone_node.wxyz, last[3:], atol=1e-9)
    trail = viewer.nodes["/trail"]
    assert _wait(lambda: trail.visible)
    assert 10 <= stats["trail_points"] <= 600
    assert 1 <= stats["trail_pushes"] <= elapsed * viewer.trail_hz + 2  # redrawn a few times a second


def test_new_episode_clears_the_trail(viewer, env):
    _fly(env, viewer, seconds=0.8)
    assert _wait(lambda: viewer.nodes["/trail"].visible)
    env.reset(seed=1, options={"start_xy": (-2.0, 2.0)})
    viewer.update(env.frames[0][:3], env.frames[0][3:], new_episode=True)
    assert viewer.stats()["trail_points"] == 1
    assert _wait(lambda: not viewer.nodes["/trail"].visible)
    assert _wait(lambda: np.allclose(viewer.drone_node.position, env.frames[0][:3]))  # no animated jump


def test_a_traced_step_stamps_when_its_first_pose_is_pushed_and_an_untraced_one_does_not(viewer, env):
    assert viewer.stats()["drone_node"] == viewer.drone_node.name == "/x2"
    env.reset(seed=0)
    viewer.update_many(env.frames, new_episode=True)
    assert _wait(lambda: viewer.stats()["backlog"] == 0)
    env.step(np.zeros(4, np.float32))
    viewer.update_many(env.frames)  # not traced: no stamp
    assert _wait(lambda: viewer.stats()["backlog"] == 0)
    assert viewer.stats()["traced_push_time"] is None
    env.step(np.zeros(4, np.float32))
    before = time.time()
    viewer.update_many(env.frames, traced=True)
    assert _wait(lambda: viewer.stats()["traced_push_time"] is not None)
    stamped = viewer.stats()["traced_push_time"]
    assert before <= stamped <= time.time()
    assert _wait(lambda: viewer.stats()["backlog"] == 0)
    assert viewer.stats()["traced_push_time"] == stamped  # later pushes of the same step do not move it


def test_websocket_client_receives_the_drone_pose(viewer, env):
    with connect(f"ws://127.0.0.1:{viewer.port}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        # A browser counts as connected once it reports its camera.
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(-11.0, -7.0, 9.0), fov=1.0, near=0.01, far=1000.0,
            image_height=480, image_width=640, look_at=(0.0, 0.0, 3.5), up_direction=(0.0, 0.0, 1.0),
        )
        ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
        assert _wait(lambda: viewer.stats()["clients"] == 1)
        viewer.update((1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), new_episode=True)
        seen = set()
        end = time.monotonic() + 10.0
        while time.monotonic() < end and (1.0, 2.0, 3.0) not in seen:
            for m in viser_messages(ws.recv(timeout=3.0)):
                if m["type"] == "SetPositionMessage" and m.get("name") == "/x2":
                    seen.add(tuple(m["position"]))
        assert (1.0, 2.0, 3.0) in seen
    assert _wait(lambda: viewer.stats()["clients"] == 0)


def test_taken_port_moves_to_another_and_stop_frees_it(env):
    port = free_port()
    first = Viewer(env.model, port=port).start()
    second = Viewer(env.model, port=port)
    try:
        assert first.port == port
        second.start()
        assert second.port != port and second.port == second.server.get_port()
        with urllib.request.urlopen(f"http://127.0.0.1:{second.port}/", timeout=5) as r:
            assert r.status == 200
    finally:
        second.stop()
        first.stop()
    assert _wait(lambda: port_is_free(port)) and _wait(lambda: port_is_free(second.port))
    assert first.server is None and first.stats()["push_hz"] >= 0.0
    first.stop()  # idempotent
