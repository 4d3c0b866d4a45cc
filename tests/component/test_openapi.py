"""Issue 15, finding 11: the OpenAPI schema declares the answers the routes really give, the 422
bodies have the declared shape, and ``/docs`` loads nothing from another origin (``app/openapi.py``).

The schema is walked, and every operation is probed the ways a stranger, a viewer, a trainer, a
page of another site, a huge body and a bad token after the failure limit would call it: each
error answer seen must be declared, and each declared one must be seen.
"""

from __future__ import annotations

import re
import time

import jsonschema
import pytest
from fastapi.testclient import TestClient

from app.main import Settings, create_app
from app.security import MAX_BODY_BYTES
from app.store import Store, default_url
from tests.helpers import fly_episode

ERRORS = {400, 401, 403, 404, 409, 413, 429}
UNKNOWN = 999_999
TAKEN_KEY = "replay-key-1"
BODIES = {  # a valid body of each route that takes one
    "/api/auth/login": {"token": "not-a-token"},
    "/api/sim/new-run": {"name": "probe"},
    "/api/sim/mode": {"mode": "autonomous"},
    "/api/sim/switching": {"kind": "manual"},
    "/api/sim/request-rate": {"rate": 0.05},
    "/api/sim/label": {"label": "good", "client_id": "probe-1"},
    "/api/episodes/{episode_id}/labels": {"label": "good", "t_start": 0, "t_end": 0, "client_id": "probe-2"},
    "/api/preferences": {"a": {"episode_id": UNKNOWN, "t_start": 0, "t_end": 0},
                         "b": {"episode_id": UNKNOWN, "t_start": 1, "t_end": 1}, "answer": "a", "client_id": "probe-3"},
}


def preference_body(a: int, b: int, **extra) -> dict:
    return {**BODIES["/api/preferences"], "a": {"episode_id": a, "t_start": 0, "t_end": 0},
            "b": {"episode_id": b, "t_start": 1, "t_end": 1}, **extra}


def operations(schema: dict):
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            yield path, method.upper(), op


def fill(path: str, ident: int) -> str:
    return re.sub(r"\{[a-z_]+\}", str(ident), path)


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def signed(tmp_path_factory):
    """The app with sign-in on, flying on its own; a trainer's and a viewer's token."""
    data = tmp_path_factory.mktemp("openapi")
    with Store(default_url(data)) as store:
        users = {role: store.create_user(name=role, role=role) for role in ("trainer", "viewer")}
        tokens = {role: token for role, (_, token) in users.items()}
        # a replay label whose key a live label may not reuse (the live label route's 409)
        episode = fly_episode(store, store.create_run(name="recorded", env_id="test/Recorded-v0", config={}), 0, max_steps=20)
        store.add_label(episode_id=episode, user_id=users["trainer"][0], label="good", t_start=0, t_end=5, source="replay", client_id=TAKEN_KEY)
    settings = Settings(data_dir=data, viewer=False, worker=False, auth="on", mode="autonomous")
    with TestClient(create_app(settings)) as c:
        yield c, tokens


def call(client: TestClient, method: str, path: str, url: str, headers: dict, body=None, raw: bytes | None = None):
    if raw is not None:
        return client.request(method, url, content=raw, headers={"Content-Type": "application/json", **headers})
    body = BODIES.get(path) if body is None else body
    return client.request(method, url, json=body, headers=headers)


def probes(client: TestClient, tokens: dict, path: str, method: str) -> set[int]:
    """The answers one operation gives to the callers a server meets."""
    trainer, viewer = bearer(tokens["trainer"]), bearer(tokens["viewer"])
    running = client.get("/api/state", headers=trainer).json()["episode_id"]
    calls = [
        ({"Host": "evil.example", **trainer}, UNKNOWN, None),  # DNS rebinding
        ({}, UNKNOWN, None),  # a stranger
        (viewer, UNKNOWN, None),
        (trainer, UNKNOWN, None),  # unknown ids
        (trainer, running, None),  # the episode being flown
        ({"Origin": "http://evil.example", **trainer}, UNKNOWN, None),  # a page of another site
        (trainer, UNKNOWN, b"x" * (MAX_BODY_BYTES + 1)),
    ]
    seen = set()
    for headers, ident, raw in calls:
        seen.add(call(client, method, path, fill(path, ident), headers, raw=raw).status_code)
    if path == "/api/sim/label":  # a live label under a replay label's key
        seen.add(call(client, method, path, path, trainer, body={"label": "good", "client_id": TAKEN_KEY}).status_code)
    if (path, method) == ("/api/preferences", "POST"):  # a clip of the episode being flown
        seen.add(call(client, method, path, path, trainer, body=preference_body(running, running)).status_code)
    return seen


def test_every_route_declares_the_error_answers_it_really_gives(signed):
    client, tokens = signed
    schema = client.get("/openapi.json").json()
    ops = list(operations(schema))
    assert len(ops) >= 25
    seen = {(path, method): probes(client, tokens, path, method) for path, method, _ in ops}
    for _ in range(12):  # over the failure limit: a bad token is now a 429 everywhere
        client.get("/api/state", headers=bearer("bad-token"))
    for path, method, _ in ops:
        seen[path, method].add(call(client, method, path, fill(path, UNKNOWN), bearer("bad-token")).status_code)
    wrong = {}
    for path, method, op in ops:
        declared = {int(c) for c in op["responses"]} & ERRORS
        if declared != seen[path, method] & ERRORS:
            wrong[method, path] = {"declared": sorted(declared), "seen": sorted(seen[path, method] & ERRORS)}
    assert not wrong, wrong
    assert set().union(*seen.values()) >= ERRORS  # every kind of refusal was really met
    assert seen["/api/episodes/{episode_id}/replay", "GET"] >= {404, 409}


def test_error_answers_have_the_declared_body(signed):
    client, tokens = signed
    schema = client.get("/openapi.json").json()
    declared = schema["paths"]["/api/runs/{run_id}"]["get"]["responses"]["404"]["content"]["application/json"]
    r = client.get(f"/api/runs/{UNKNOWN}", headers=bearer(tokens["trainer"]))
    assert r.status_code == 404
    jsonschema.validate(r.json(), {**declared["schema"], "components": schema["components"]})


def refusals(client: TestClient, episode_id: int):
    """Requests every one of which is a 422: malformed ids, queries and bodies on every route that
    takes them, and the values the routes refuse themselves."""
    schema = client.get("/openapi.json").json()
    for path, method, op in operations(schema):
        if re.search(r"\{\w+_id\}", path):  # store ids (the view's file path is free text)
            yield path, method, client.request(method, fill(path, "x"), json=BODIES.get(path))
            yield path, method, client.request(method, fill(path, 2**63), json=BODIES.get(path))
        if "requestBody" in op:
            yield path, method, client.request(method, fill(path, episode_id), json=[1])
    labels = "/api/episodes/{episode_id}/labels"
    bad = [
        ("/api/sim/label", {"label": "good", "client_id": "no spaces"}),
        ("/api/sim/label", {"label": "meh", "client_id": "a"}),
        ("/api/sim/switching", {"kind": "advantage"}),  # the sim refuses it: not started with it
        ("/api/sim/mode", {"mode": "flying"}),
        ("/api/sim/new-run", {"name": "n" * 201}),
        (labels, {**BODIES[labels], "client_id": "x" * 65}),
        (labels, {**BODIES[labels], "t_start": 3, "t_end": 1}),  # the route's own range check
        (labels, {**BODIES[labels], "t_end": 10**6}),
        ("/api/preferences", preference_body(episode_id, episode_id, answer="maybe")),
        ("/api/preferences", preference_body(episode_id, episode_id, client_id="no spaces")),
        ("/api/preferences", {**preference_body(episode_id, episode_id), "b": {"episode_id": episode_id, "t_start": 0,
                                                                               "t_end": 10**6}}),  # the route's check
        ("/api/preferences", {**preference_body(episode_id, episode_id), "b": {"episode_id": episode_id, "t_start": 0,
                                                                               "t_end": 0}}),  # A is B
    ]
    for path, body in bad:
        yield path, "POST", client.post(fill(path, episode_id), json=body)
    for url in ("/api/runs/1/metrics?after=x", "/api/label/queue?limit=0", f"/api/label/queue?run_id={2**40}",
                "/api/preferences/next?run_id=x", "/api/preferences?limit=0", f"/api/preferences?run_id={2**40}"):
        yield url.split("?")[0].replace("/1/", "/{run_id}/"), "GET", client.get(url)


def test_422_bodies_match_the_declared_schema(tmp_path):
    """Before: three routes (the live label, a replay label, the switching function) answered
    ``{"detail": "<text>"}`` where the schema declares ``{"detail": [{loc, msg, type}]}``."""
    with TestClient(create_app(Settings(data_dir=tmp_path, viewer=False, worker=False, mode="autonomous"))) as c:
        time.sleep(0.5)
        c.post("/api/sim/reset")  # one ended episode to label
        run_id = c.get("/api/state").json()["run_id"]
        episode_id = next(e["id"] for e in c.get(f"/api/runs/{run_id}/episodes").json() if e["ended_at"])
        schema = c.get("/openapi.json").json()
        checked = set()
        for path, method, r in refusals(c, episode_id):
            assert r.status_code == 422, (method, path, r.status_code, r.text)
            declared = schema["paths"][path][method.lower()]["responses"]["422"]["content"]["application/json"]
            jsonschema.validate(r.json(), {**declared["schema"], "components": schema["components"]})
            checked.add((path, method))
    with_422 = {(p, m) for p, m, op in operations(schema) if "422" in op["responses"]}
    assert with_422 <= checked, with_422 - checked


def test_docs_page_loads_only_our_own_files(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, viewer=False, worker=False))) as c:
        r = c.get("/docs")
        assert r.status_code == 200 and "SwaggerUIBundle" in r.text
        urls = re.findall(r"""(?:src|href)=["']([^"']+)""", r.text) + re.findall(r"url: '([^']+)'", r.text)
        assert len(urls) >= 4 and all(u.startswith("/") and not u.startswith("//") for u in urls), urls
        for u in urls:
            assert c.get(u).status_code == 200, u
        csp = r.headers["content-security-policy"]
        assert "script-src 'self' 'sha256-" in csp and "frame-ancestors 'none'" in csp
        assert c.get("/redoc").status_code == 404  # ReDoc exists only from a CDN: off
