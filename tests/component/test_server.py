"""The FastAPI app in-process: routes, the input websocket and its refusals."""

import json
import time

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.main import Settings, create_app


@pytest.fixture
def client(tmp_path):
    settings = Settings(data_dir=tmp_path, viewer=False, worker=False)
    with TestClient(create_app(settings)) as c:
        yield c


def inp(**kw):
    m = {"type": "input", "seq": 1, "axes": [0.0, 0.0, 0.0, 0.3], "takeover": False, "source": "keyboard",
         "age_ms": 0}
    m.update(kw)
    return json.dumps(m)


def wait_state(client, pred, timeout=10.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        s = client.get("/api/state").json()
        if pred(s):
            return s
        time.sleep(0.05)
    raise AssertionError(f"state never matched: {s}")


def test_openapi_describes_every_http_route(client):
    spec = client.get("/openapi.json").json()
    paths = set(spec["paths"])
    for route in client.app.routes:
        path = getattr(route, "path", "")
        if path.startswith("/api") or path in ("/", "/dashboard"):
            assert path in paths, path
    assert {"/api/sim/mode", "/api/runs/{run_id}/export.csv", "/api/state"} <= paths


def test_state_and_commands(client):
    s = client.get("/api/state").json()
    assert s["type"] == "state" and s["mode"] == "demonstration" and s["run_id"] >= 1
    # one observation history per run: recorded in its config, flown by the sim, shown by the pages
    assert s["history"] == s["policy_history"] == 1 and s["policy_error"] is None
    assert client.get("/api/config").json()["history"] == 1
    assert client.get(f"/api/runs/{s['run_id']}").json()["config"]["history"] == 1
    assert client.post("/api/sim/pause").json()["paused"] is True
    assert client.post("/api/sim/resume").json()["paused"] is False
    assert client.post("/api/sim/mode", json={"mode": "intervention"}).json()["mode"] == "intervention"
    assert client.post("/api/sim/mode", json={"mode": "flying"}).status_code == 422
    assert client.post("/api/sim/switching", json={"kind": "budget"}).json()["switching"] == "budget"
    old = s["run_id"]
    assert client.post("/api/sim/new-run", json={"name": "second"}).json()["run_id"] == old + 1
    runs = client.get("/api/runs").json()
    assert [r["name"] for r in runs][-1] == "second"
    assert client.get("/api/runs/999").status_code == 404
    assert client.get("/api/runs/999/episodes").status_code == 404


def test_input_over_the_websocket_takes_control(client):
    with client.websocket_connect("/ws/control") as ws:
        for i in range(15):
            ws.send_text(inp(seq=i))
            time.sleep(0.03)
        s = wait_state(client, lambda s: s["controller"] == "human")
        assert s["input_source"] == "keyboard" and s["input_fresh"]
        ws.send_text(json.dumps({"type": "ping", "t": 5}))
        got = [json.loads(ws.receive_text()) for _ in range(30)]
        assert any(m["type"] == "pong" and m["t"] == 5 for m in got)
        assert any(m["type"] == "state" for m in got)
    # page gone: after the dead-man the agent flies
    wait_state(client, lambda s: s["controller"] == "agent")


def test_step_stream_announces_each_state_with_the_proposal(client):
    assert client.post("/api/sim/mode", json={"mode": "rl"}).json()["mode"] == "rl"
    with client.websocket_connect("/ws/control") as ws:
        ws.send_text(json.dumps({"type": "subscribe", "steps": True}))
        obs = []
        while len(obs) < 12:
            m = json.loads(ws.receive_text())
            if m["type"] == "obs":
                obs.append(m)
        assert all(len(m["obs"]) == 15 and len(m["proposal"]) == 4 and m["mode"] == "rl" for m in obs)
        ts = [(m["episode"], m["t"]) for m in obs]
        assert all(b == (a[0], a[1] + 1) or b[1] == 0 for a, b in zip(ts, ts[1:]))  # one per step, in order
        ws.send_text(json.dumps({"type": "subscribe", "steps": "yes"}))
        while (m := json.loads(ws.receive_text()))["type"] != "error":
            pass
        assert "steps" in m["error"]
    switches = client.get(f"/api/runs/{client.get('/api/state').json()['run_id']}/switches").json()
    assert [(s["from_mode"], s["to_mode"], s["reason"]) for s in switches] == [("demonstration", "rl", "manual")]


@pytest.mark.parametrize("bad", [  # a frame over 1024 bytes closes the connection: tests/test_hardening.py
    "not json", inp(axes=[0, 0, 0]), inp(axes=["a", 0, 0, 0]), inp(takeover="yes"),
    '{"type": "input", "seq": 1, "axes": [NaN, 0, 0, 0], "takeover": false}',
])
def test_malformed_messages_are_refused_and_the_connection_survives(client, bad):
    with client.websocket_connect("/ws/control") as ws:
        ws.send_text(bad)
        for _ in range(40):
            m = json.loads(ws.receive_text())
            if m["type"] == "error":
                break
        else:
            raise AssertionError("no error message")
        ws.send_text(json.dumps({"type": "ping", "t": 1}))
        for _ in range(40):
            if json.loads(ws.receive_text())["type"] == "pong":
                break
        else:
            raise AssertionError("connection did not survive a bad message")
    assert client.get("/api/stats").json()["input_refused"] >= 1


def test_a_flood_closes_the_connection_and_the_sim_keeps_stepping(client):
    with client.websocket_connect("/ws/control") as ws:
        for i in range(400):
            ws.send_text(inp(seq=i))
        with pytest.raises(WebSocketDisconnect) as closed:  # a flooding connection is closed
            for _ in range(200):
                ws.receive_text()
        assert closed.value.code == 1008
    # the sim goes on stepping (its rate under a flood is measured by `col bench serve`)
    ticks = lambda: client.get("/api/stats").json()["ticks"]
    after = ticks()
    deadline = time.time() + 30
    while ticks() <= after + 5 and time.time() < deadline:
        time.sleep(0.05)
    assert ticks() > after + 5, "the sim stopped stepping after the flood"


def test_episodes_and_csv_export(client):
    client.post("/api/sim/reset")
    time.sleep(0.3)
    client.post("/api/sim/reset")
    run_id = client.get("/api/state").json()["run_id"]
    eps = client.get(f"/api/runs/{run_id}/episodes").json()
    assert eps and eps[0]["outcome"] == "aborted"
    r = client.get(f"/api/runs/{run_id}/export.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    lines = r.text.strip().splitlines()
    assert "controller" in lines[0] and len(lines) - 1 == sum(e["n_steps"] for e in eps)
    assert client.get(f"/api/runs/{run_id}/metrics").json() == []
    assert client.get(f"/api/runs/{run_id}/checkpoints").json() == []


def test_live_labels_over_http_and_the_websocket_are_stored_once(client):
    client.post("/api/sim/mode", json={"mode": "evaluation"})
    wait_state(client, lambda s: s["mode"] == "evaluation" and s["step"] >= 3)  # a few agent steps
    r = client.post("/api/sim/label", json={"label": "good", "client_id": "p1"})
    assert r.status_code == 200
    assert client.post("/api/sim/label", json={"label": "good", "client_id": "p1"}).status_code == 200
    assert client.post("/api/sim/label", json={"label": "meh", "client_id": "p2"}).status_code == 422
    assert client.post("/api/sim/label", json={"label": "bad", "client_id": "x" * 65}).status_code == 422
    with client.websocket_connect("/ws/control") as ws:
        ws.send_text(json.dumps({"type": "label", "label": "bad", "client_id": "p3"}))
        for _ in range(40):
            if json.loads(ws.receive_text())["type"] == "label_ack":
                break
        else:
            raise AssertionError("no label_ack")
    s = client.get("/api/state").json()
    store = client.app.state.col.store
    client.app.state.col.sim.writer.flush()
    labels = store.labels(s["episode_id"])
    assert sorted(lab.client_id for lab in labels) == ["p1", "p3"]
