"""Fault tests against a real ``col serve``: kill -9 of the server and of the worker."""

import json
import os
import signal
import time

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.bench.serverproc import Server
from app.store import Store


def pump_input(url: str, seconds: float, takeover=False):
    """Send neutral-ish sticks at 30 Hz for ``seconds`` (a person holding a gamepad)."""
    with connect(url.replace("http", "ws") + "/ws/control") as ws:
        t_end = time.time() + seconds
        seq = 0
        while time.time() < t_end:
            ws.send(json.dumps({"type": "input", "seq": seq, "axes": [0.1, 0.0, 0.0, -0.2],
                                "takeover": takeover, "source": "gamepad", "age_ms": 0}))
            seq += 1
            time.sleep(1 / 30)


@pytest.mark.slow
def test_kill_9_of_the_server_loses_no_committed_step(tmp_path):
    srv = Server(tmp_path, "--no-viewer", "--no-worker", "--no-gusts").start()
    try:
        pump_input(srv.url, 3.0)  # 3 s of flying: at least one 2-s flush
        state = srv.get("/api/state")
        episode_id = state["episode_id"]
        assert state["controller"] == "human" or state["step"] > 0
        reader = Store(srv.db)
        deadline = time.time() + 30  # the flush is written off the loop thread
        while not (committed := len(reader.steps(episode_id))) and time.time() < deadline:
            time.sleep(0.1)
        reader.close()
        assert committed > 0
        srv.kill()
    finally:
        srv.stop()
    srv2 = Server(tmp_path, "--no-viewer", "--no-worker", "--no-gusts").start()
    try:
        assert srv2.get("/api/stats")["interrupted_at_start"] == 1
        run_id = srv2.get("/api/state")["run_id"]
        eps = {e["id"]: e for e in srv2.get(f"/api/runs/{run_id}/episodes")}
        ep = eps[episode_id]
        assert ep["outcome"] == "interrupted"
        assert ep["n_steps"] >= committed and ep["human_steps"] > 0
    finally:
        srv2.stop()


@pytest.mark.slow
def test_kill_9_of_the_worker_restarts_it_and_the_sim_never_stalls(tmp_path):
    srv = Server(tmp_path, "--no-viewer", "--no-gusts").start()
    try:
        srv.wait(lambda s: s["worker"]["alive"], 30)
        pump_input(srv.url, 3.0)
        s = srv.wait(lambda s: s["policy_version"] is not None, 30)
        v1 = s["policy_version"]
        pid = s["worker"]["pid"]
        ticks_at_kill = srv.get("/api/stats")["ticks"]
        os.kill(pid, signal.SIGKILL)
        s = srv.wait(lambda s: s["worker"]["restarts"] == 1 and s["worker"]["alive"]
                     and s["worker"]["pid"] != pid, 20)
        ticks_at_restart = _stepped_past(srv, ticks_at_kill)  # the sim flew on while the worker was down
        # more human data: the restarted worker resumes and publishes a newer version
        pump_input(srv.url, 2.5)
        s = srv.wait(lambda s: s["policy_version"] is not None and s["policy_version"] > v1, 40)
        # ... and while it restarted and learnt (its real-time rate under load is measured by
        # `col bench serve`, not asserted here)
        _stepped_past(srv, ticks_at_restart)
    finally:
        srv.stop()


def test_malformed_frames_on_a_real_server_are_refused_and_the_sim_keeps_stepping(tmp_path):
    srv = Server(tmp_path, "--no-viewer", "--no-worker").start()
    ws_url = srv.url.replace("http", "ws") + "/ws/control"
    try:
        ticks0 = srv.get("/api/stats")["ticks"]
        with connect(ws_url) as ws:
            for bad in ("not json", '{"type": "input", "axes": [NaN, 0, 0, 0]}',
                        '{"type": "input", "axes": [0, 0, 0], "takeover": 1}', b"\xff\x00binary"):
                ws.send(bad)
                while json.loads(ws.recv(timeout=5))["type"] != "error":
                    pass
        # 1 MB: uvicorn's frame limit (MAX_MESSAGE_BYTES) closes the connection before we parse it
        with connect(ws_url, max_size=None) as ws:
            ws.send("x" * (1 << 20))
            with pytest.raises(ConnectionClosed):
                for _ in range(100):
                    ws.recv(timeout=5)
        # a flood: more than 200 messages in a second closes the connection
        with connect(ws_url) as ws:
            with pytest.raises(ConnectionClosed):
                for i in range(2000):
                    ws.send(json.dumps({"type": "input", "seq": i, "axes": [0, 0, 0, 0], "takeover": False,
                                        "source": "gamepad", "age_ms": 0}))
                for _ in range(1000):
                    ws.recv(timeout=5)
        ticks = _stepped_past(srv, ticks0)  # through the bad frames and the floods
        _stepped_past(srv, ticks)  # and after them
        st = srv.get("/api/stats")
        assert st["input_refused"] >= 4
        assert srv.proc.poll() is None  # still serving
        srv.get("/api/state")
    finally:
        srv.stop()


def _stepped_past(srv: Server, ticks: int, timeout: float = 30.0) -> int:
    """The sim's tick count once it has gone past ``ticks`` (a behaviour, not a speed: a stalled or
    dead loop never does, a slow machine only takes longer); AssertionError after ``timeout`` s."""
    return srv.wait(lambda st: st["ticks"] > ticks, timeout, path="/api/stats")["ticks"]
