"""Remote labeling routes in-process (TestClient): the replay JSON against the stored steps, labels
(idempotent, validated, many labelers at once), the queue's order and who may call what."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import Settings, create_app
from app.routes.labels import scene
from app.store import Store, default_url
from col_core.envs.quadrotor.landing import QuadrotorLandingEnv
from tests.helpers import fly_episode


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """An app with auth on, users of each role (5 labelers), and 3 recorded episodes of their own run."""
    data = tmp_path_factory.mktemp("labels")
    tokens = {}
    with Store(default_url(data)) as store:
        for name, role in [("tess", "trainer"), ("vic", "viewer")] + [(f"lab{i}", "labeler") for i in range(5)]:
            tokens[name] = store.create_user(name=name, role=role)[1]
        run = store.create_run(name="recorded", env_id="test/Recorded-v0", config={})  # not the sim's env: the sim leaves it alone
        episodes = [fly_episode(store, run, i, seed=i, max_steps=40 + 10 * i) for i in range(3)]
    with TestClient(create_app(Settings(data_dir=data, viewer=False, worker=False, auth="on"))) as client:
        yield client, tokens, run, episodes


def h(tokens, name):
    return {"Authorization": f"Bearer {tokens[name]}"}


# ----------------------------------------------------------------------------- replay


def test_replay_is_the_stored_flight_in_world_coordinates(env):
    client, tokens, _, episodes = env
    store = client.app.state.col.store
    ep = episodes[1]
    r = client.get(f"/api/episodes/{ep}/replay", headers=h(tokens, "lab0"))
    assert r.status_code == 200
    rep = r.json()
    stored = store.steps(ep)
    n = len(stored)
    assert rep["n_steps"] == n == rep["episode"]["n_steps"] and rep["episode"]["id"] == ep
    assert rep["dt"] == pytest.approx(1 / 10.5)
    model = QuadrotorLandingEnv(gusts=False)
    pad = model.pad_centre
    assert rep["pad"]["centre"] == pytest.approx(pad.tolist()) and rep["pad"]["radius"] == 0.5
    van = {b["name"]: b for b in rep["van"]}
    assert van["vehicle_body"]["size"] == pytest.approx([4.0, 1.9, 1.1])  # full extents of the MJCF's half sizes
    assert van["vehicle_body"]["pos"] == pytest.approx([0.0, 0.0, 0.95])
    s = rep["steps"]
    assert set(s) == {"t", "pos", "euler", "controller", "reward"}
    assert all(len(v) == n for v in s.values())
    obs = np.stack([st.obs for st in stored]).astype(np.float64)
    assert s["t"] == [st.t for st in stored] == list(range(n))
    np.testing.assert_allclose(np.array(s["pos"]), obs[:, 0:3] + [pad[0], pad[1], 0.0], atol=1e-4)
    np.testing.assert_allclose(np.array(s["euler"]), obs[:, 3:6], atol=1e-4)
    assert [rep["controller_codes"][c] for c in s["controller"]] == [st.controller for st in stored]
    assert s["controller"][10:25] == [1] * 15 and s["controller"][:10] == [0] * 10
    np.testing.assert_allclose(s["reward"], [st.reward for st in stored], atol=1e-6)
    # compact: columns of numbers, no object per step
    assert all(isinstance(v, (int, float)) for v in s["t"] + s["controller"] + s["reward"])
    assert len(r.content) < 60 * n + 2000
    again = client.get(f"/api/episodes/{ep}/replay", headers=h(tokens, "tess"))  # from the cache, the same
    assert again.json() == rep and again.headers["content-type"] == "application/json"


def test_replay_of_an_unknown_or_running_episode(env):
    client, tokens, _, _ = env
    running = client.get("/api/state", headers=h(tokens, "tess")).json()["episode_id"]
    r = client.get(f"/api/episodes/{running}/replay", headers=h(tokens, "lab0"))
    assert r.status_code == 409 and "still being flown" in r.json()["detail"]
    assert client.get("/api/episodes/99999/replay", headers=h(tokens, "lab0")).status_code == 404
    assert client.get("/api/episodes/99999/labels", headers=h(tokens, "lab0")).status_code == 404


def test_the_scene_comes_from_the_model():
    sc = scene()
    assert [b["name"] for b in sc["van"]] == ["vehicle_body", "vehicle_cab"]
    assert sc["pad"]["centre"] == pytest.approx([0.0, 0.0, 1.52])


# ----------------------------------------------------------------------------- labels


def test_a_retried_label_is_stored_once(env):
    client, tokens, _, episodes = env
    store = client.app.state.col.store
    ep = episodes[0]
    body = {"label": "good", "t_start": 3, "t_end": 12, "client_id": "retry-test:1"}
    first = client.post(f"/api/episodes/{ep}/labels", json=body, headers=h(tokens, "lab1"))
    again = client.post(f"/api/episodes/{ep}/labels", json=body, headers=h(tokens, "lab1"))
    assert first.status_code == 201 and first.json()["created"] is True
    assert again.status_code == 200 and again.json() == {"id": first.json()["id"], "created": False}
    mine = [lab for lab in store.labels(ep) if lab.client_id == "retry-test:1"]
    assert len(mine) == 1
    lab = mine[0]
    assert (lab.user, lab.label, lab.t_start, lab.t_end, lab.source, lab.window_s) == (
        "lab1", "good", 3, 12, "replay", None)  # fmt: skip
    # the same key for another label is a conflict, not a second row
    other = client.post(f"/api/episodes/{ep}/labels", json={**body, "label": "bad"}, headers=h(tokens, "lab1"))
    assert other.status_code == 409
    # another user's key space is their own
    theirs = client.post(f"/api/episodes/{ep}/labels", json=body, headers=h(tokens, "lab2"))
    assert theirs.status_code == 201 and theirs.json()["id"] != first.json()["id"]
    got = client.get(f"/api/episodes/{ep}/labels", headers=h(tokens, "lab3")).json()
    assert {lab["user"] for lab in got["labels"]} >= {"lab1", "lab2"}
    assert got["agreement"]["good"] >= 2 and got["agreement"]["agreement"] is not None


@pytest.mark.parametrize("change", [
    {"t_start": 5, "t_end": 4}, {"t_end": 10_000}, {"t_start": -1}, {"t_start": 1.5}, {"t_end": "7"},
    {"label": "meh"}, {"client_id": ""}, {"client_id": "x" * 65}, {"client_id": "has space"}, {"client_id": None},
])  # fmt: skip
def test_bad_labels_are_refused(env, change):
    client, tokens, _, episodes = env
    store = client.app.state.col.store
    before = len(store.labels(episodes[2]))
    body = {"label": "bad", "t_start": 0, "t_end": 5, "client_id": "bad-test", **change}
    r = client.post(f"/api/episodes/{episodes[2]}/labels", json=body, headers=h(tokens, "lab4"))
    assert r.status_code == 422, r.text
    assert len(store.labels(episodes[2])) == before


def test_labels_of_unknown_or_running_episodes(env):
    client, tokens, _, _ = env
    body = {"label": "good", "t_start": 0, "t_end": 0, "client_id": "x"}
    assert client.post("/api/episodes/99999/labels", json=body, headers=h(tokens, "lab0")).status_code == 404
    running = client.get("/api/state", headers=h(tokens, "tess")).json()["episode_id"]
    assert client.post(f"/api/episodes/{running}/labels", json=body, headers=h(tokens, "lab0")).status_code == 409


def test_many_labelers_at_once_lose_and_duplicate_nothing(env):
    client, tokens, _, episodes = env
    store = client.app.state.col.store
    ep = episodes[2]
    names = [f"lab{i}" for i in range(5)]
    per_user, results, errors = 8, [], []
    barrier = threading.Barrier(len(names))

    def labeler(name):
        barrier.wait()
        for k in range(per_user):
            body = {"label": "good" if k % 2 else "bad", "t_start": k, "t_end": k + 3, "client_id": f"conc-{k}"}
            for _ in range(2):  # every request is sent twice, as a retry after a lost answer would
                try:
                    r = client.post(f"/api/episodes/{ep}/labels", json=body, headers=h(tokens, name))
                    results.append((name, k, r.status_code, r.json()["id"]))
                except Exception as e:  # noqa: BLE001 - reported below
                    errors.append(repr(e))

    threads = [threading.Thread(target=labeler, args=(n,)) for n in names]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    assert len(results) == 2 * per_user * len(names)
    assert {code for *_, code, _ in results} <= {200, 201}
    assert sum(code == 201 for *_, code, _ in results) == per_user * len(names)  # exactly one create per key
    ids = {}
    for name, k, _, label_id in results:
        assert ids.setdefault((name, k), label_id) == label_id  # both sends got the same row
    stored = [lab for lab in store.labels(ep) if lab.client_id.startswith("conc-")]
    assert len(stored) == per_user * len(names) == len({lab.id for lab in stored})
    assert {(lab.user, lab.client_id) for lab in stored} == {(n, f"conc-{k}") for n in names
                                                                   for k in range(per_user)}  # fmt: skip
    assert all(lab.source == "replay" for lab in stored)


# ----------------------------------------------------------------------------- queue


def test_the_queue_puts_unlabelled_and_disputed_episodes_first_and_drops_mine(tmp_path):
    with Store(default_url(tmp_path)) as store:
        users = [store.create_user(name=f"q{i}", role="labeler") for i in range(3)]
        run = store.create_run(name="recorded", env_id="test/Recorded-v0", config={})
        eps = [fly_episode(store, run, i, seed=i, max_steps=20) for i in range(3)]
    with TestClient(create_app(Settings(data_dir=tmp_path, viewer=False, worker=False, auth="on"))) as client:
        hdr = [{"Authorization": f"Bearer {tok}"} for _, tok in users]

        def queue(who):
            r = client.get(f"/api/label/queue?run_id={run}", headers=hdr[who])
            assert r.status_code == 200
            return [(row["id"], row["good"], row["bad"], row["agreement"]) for row in r.json()]

        def post(who, ep, label, cid):
            body = {"label": label, "t_start": 0, "t_end": 19, "client_id": cid}
            assert client.post(f"/api/episodes/{ep}/labels", json=body, headers=hdr[who]).status_code == 201

        assert [row[0] for row in queue(2)] == [eps[2], eps[1], eps[0]]  # none labelled: newest first
        post(0, eps[2], "good", "a")  # eps[2]: one vote (unanimous)
        post(0, eps[1], "good", "b")  # eps[1]: a 1-1 split (the most disputed)
        post(1, eps[1], "bad", "c")
        assert queue(2) == [(eps[0], 0, 0, None), (eps[1], 1, 1, 0.5), (eps[2], 1, 0, 1.0)]
        assert [row[0] for row in queue(0)] == [eps[0]]  # what q0 labelled has left q0's queue
        assert [row[0] for row in queue(1)] == [eps[0], eps[2]]
        assert len(client.get(f"/api/label/queue?run_id={run}&limit=1", headers=hdr[2]).json()) == 1
        assert client.get("/api/label/queue?limit=0", headers=hdr[2]).status_code == 422


# ----------------------------------------------------------------------------- roles


def test_roles(env):
    client, tokens, _, episodes = env
    ep = episodes[0]
    body = {"label": "good", "t_start": 0, "t_end": 1, "client_id": "role-test"}
    gets = ["/label", "/api/label/queue", f"/api/episodes/{ep}/replay", f"/api/episodes/{ep}/labels"]
    for name in ("lab0", "tess"):  # a labeler, and a trainer (who can do what a labeler can)
        for path in gets:
            r = client.get(path, headers=h(tokens, name))
            assert r.status_code == 200, (name, path)
        assert client.get("/label", headers=h(tokens, name)).text.count('id="replay"') == 1
        assert client.post(f"/api/episodes/{ep}/labels", json=body, headers=h(tokens, name)).status_code == 201
    r = client.post(f"/api/episodes/{ep}/labels", json=body, headers=h(tokens, "vic"))
    assert r.status_code == 403 and "labeler" in r.json()["detail"]
    for path in gets[1:]:
        assert client.get(path, headers=h(tokens, "vic")).status_code == 403
    page = client.get("/label", headers=h(tokens, "vic"))  # the sign-in form, saying this needs another role
    assert page.status_code == 403 and 'id="signin-form"' in page.text
    for path in gets:
        assert client.get(path).status_code == 401
    assert client.post(f"/api/episodes/{ep}/labels", json=body).status_code == 401


def test_auth_off_the_local_trainer_labels(tmp_path):
    with Store(default_url(tmp_path)) as store:
        ep = fly_episode(store, store.create_run(name="recorded", env_id="test/Recorded-v0", config={}), 0, max_steps=15)
    with TestClient(create_app(Settings(data_dir=tmp_path, viewer=False, worker=False))) as client:
        assert client.get("/label").status_code == 200
        assert [row["id"] for row in client.get("/api/label/queue").json()] == [ep]
        body = {"label": "bad", "t_start": 2, "t_end": 14, "client_id": "local-1"}
        r = client.post(f"/api/episodes/{ep}/labels", json=body)
        assert r.status_code == 201
        labs = client.get(f"/api/episodes/{ep}/labels").json()
        assert [(lab["user_id"], lab["user"], lab["source"]) for lab in labs["labels"]] == [(None, None, "replay")]
        assert labs["agreement"] == {"good": 0, "bad": 1, "agreement": 1.0}
        assert client.get("/api/label/queue").json() == []  # the local trainer labelled it


def test_a_live_label_under_a_replay_labels_key_is_refused_not_acknowledged_and_dropped(env):
    client, tokens, _, episodes = env
    store = client.app.state.col.store
    body = {"label": "good", "t_start": 0, "t_end": 5, "client_id": "shared-key-1"}
    assert client.post(f"/api/episodes/{episodes[0]}/labels", json=body, headers=h(tokens, "tess")).status_code == 201
    r = client.post("/api/sim/label", json={"label": "bad", "client_id": "shared-key-1"}, headers=h(tokens, "tess"))
    assert r.status_code == 409 and "replay label" in r.json()["detail"]
    with client.websocket_connect("/ws/control", headers={**h(tokens, "tess"), "origin": "http://testserver"}) as ws:
        ws.send_json({"type": "label", "label": "bad", "client_id": "shared-key-1"})
        reply = ws.receive_json()
        while reply["type"] not in ("error", "label_ack"):
            reply = ws.receive_json()
    assert reply["type"] == "error" and reply["client_id"] == "shared-key-1"
    # nothing reached the sim's recorder: the key still names the one replay label
    assert client.app.state.col.sim.stats()["dropped_writes"] == 0
    rows = [lab for lab in store.labels(episodes[0]) if lab.client_id == "shared-key-1"]
    assert len(rows) == 1 and rows[0].source == "replay" and rows[0].label == "good"
