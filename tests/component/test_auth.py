"""Sign-in and roles with auth on (one in-process app for the file): every route of ``app.routes``
refuses a request without a token or with a revoked one, roles gate the sim commands and the input
websocket, failed sign-ins are rate-limited, and no token is ever stored or logged in clear.
Auth off on loopback (no sign-in) is what tests/component/test_server.py runs on; a real server
with auth on is tests/e2e/test_auth.py."""

from __future__ import annotations

import logging
import re

import fastapi.routing
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from sqlalchemy import column, create_engine, inspect, select, table
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.websockets import WebSocketDisconnect

from app import auth
from app.auth import FailureLimiter
from app.cli import main
from app.main import Settings, create_app
from app.routes import labels as label_routes
from app.routes import preferences as preference_routes
from app.store import Store, default_url

# Routes that answer without a sign-in: the API's own description, sign-in itself, the browser code.
DOCS = {"/openapi.json", "/docs"}  # /docs from our own files, no ReDoc (app/openapi.py)
PUBLIC_API = {"/api/auth/login", "/api/auth/logout"}
PUBLIC_MOUNTS = {"/static"}
PAGES = {"/", "/dashboard", "/label"}
# The remote labeling routes need the labeler role; the replay of episode 1, still being flown here, is a 409.
LABELER_ONLY = {re.sub(r"\{[^}]+\}", "1", r.path)
                for r in (*label_routes.router.routes, *preference_routes.router.routes)}
RUNNING = {"/api/episodes/1/replay"}
# The 3D view's proxy (routes/view.py): past the sign-in, a server without its viewer (as here)
# answers 404 (GET /view redirects to /view/ first). Its own tests: tests/component/test_view_proxy.py.
NO_VIEWER = {"/view", "/view/1"}


def expected_read(path: str) -> int:
    """What a signed-in reader gets from a GET of ``path`` here."""
    return 409 if path in RUNNING else 404 if path in NO_VIEWER else 200


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """The app with auth on and a user of each role (plus a revoked one), their tokens by role."""
    data = tmp_path_factory.mktemp("auth")
    tokens = {}
    with Store(default_url(data)) as store:
        for name, role in [("tess", "trainer"), ("lee", "labeler"), ("vic", "viewer"), ("rex", "trainer")]:
            tokens[role if name != "rex" else "revoked"] = store.create_user(name=name, role=role)[1]
        store.revoke_user(name="rex")
    settings = Settings(data_dir=data, viewer=False, worker=False, auth="on")
    with TestClient(create_app(settings)) as client:
        yield client, tokens, settings


@pytest.fixture
def client(env):
    c = env[0]
    c.app.state.auth.limiter = FailureLimiter(limit=10_000)  # the rate limit has a test of its own
    c.cookies.clear()
    yield c
    c.cookies.clear()


@pytest.fixture
def tokens(env):
    return env[1]


def bearer(token):
    return {"Authorization": f"Bearer {token}"}


def all_routes(app):
    """(route, full path, methods) of every route of ``app.routes``, those of included routers too
    (recent FastAPI keeps an included router as one entry of ``app.routes``)."""
    flatten = getattr(fastapi.routing, "iter_route_contexts", None)
    if flatten is None:
        return [(r, r.path, getattr(r, "methods", None)) for r in app.routes]
    return [(rc.original_route, rc.path, rc.methods) for rc in flatten(app.routes)]


def http_routes(app):
    """(method, path with ids filled in) of every HTTP route of the app that needs a sign-in."""
    out = []
    for r, path, methods in all_routes(app):
        if isinstance(r, APIRoute):
            if path in PUBLIC_API:
                continue
            out += [(m, re.sub(r"\{[^}]+\}", "1", path)) for m in sorted(methods - {"HEAD"})]
        elif isinstance(r, Route):
            assert path in DOCS, f"unexpected plain route {path}"
        elif isinstance(r, Mount):
            assert path in PUBLIC_MOUNTS, f"unexpected mount {path}"
        else:
            assert isinstance(r, WebSocketRoute), f"unexpected route {r!r}"
    assert len(out) >= 17 and ("GET", "/api/auth/me") in out
    return out


def call(client, method, path, headers=None):
    return client.request(method, path, headers=headers, json={} if method == "POST" else None)


def ws_refused(client, url="/ws/control", **kw) -> int:
    with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect(url, **kw) as ws:
        ws.receive_text()
    return exc.value.code


def ws_accepted(client, url="/ws/control", **kw) -> None:
    with client.websocket_connect(url, **kw) as ws:
        assert ws.receive_json()["type"] == "state"


# ----------------------------------------------------------------------------- every route


def test_every_route_refuses_a_request_without_a_token(client):
    for method, path in http_routes(client.app):
        r = call(client, method, path)
        assert r.status_code == 401, (method, path, r.status_code)
        if path in PAGES:
            assert r.headers["content-type"].startswith("text/html") and 'id="signin-form"' in r.text
        else:
            assert r.headers["www-authenticate"] == "Bearer"
    assert ws_refused(client) == 4401
    for path in DOCS:
        assert client.get(path).status_code == 200
    assert client.get("/static/style.css").status_code == 200


def test_every_route_refuses_a_revoked_or_unknown_token(client, tokens):
    for token in (tokens["revoked"], "not-a-token"):
        for method, path in http_routes(client.app):
            assert call(client, method, path, bearer(token)).status_code == 401, (method, path)
        assert ws_refused(client, headers=bearer(token)) == 4401
        assert ws_refused(client, f"/ws/control?token={token}") == 4401
    r = client.get("/", headers={"Cookie": f"{auth.COOKIE}={tokens['revoked']}"})
    assert r.status_code == 401 and auth.COOKIE in r.headers["set-cookie"]  # the dead cookie is cleared
    assert client.post("/api/auth/login", json={"token": tokens["revoked"]}).status_code == 401


def test_a_labeler_reads_but_never_commands_the_sim_nor_flies(client, tokens):
    routes = http_routes(client.app)
    sim = [(m, p) for m, p in routes if p.startswith("/api/sim/")]
    assert len(sim) == 8 and all(m == "POST" for m, _ in sim)
    for method, path in sim:
        r = call(client, method, path, bearer(tokens["labeler"]))
        assert r.status_code == 403 and "trainer" in r.json()["detail"], (method, path)
    for method, path in routes:
        if method == "GET":
            assert call(client, method, path, bearer(tokens["labeler"])).status_code == expected_read(path), path
    assert ws_refused(client, headers=bearer(tokens["labeler"])) == 4403
    assert ws_refused(client, f"/ws/control?token={tokens['labeler']}") == 4403


def test_a_viewer_reads_everything_and_changes_nothing(client, tokens):
    for method, path in http_routes(client.app):
        r = call(client, method, path, bearer(tokens["viewer"]))
        if path in LABELER_ONLY:
            assert r.status_code == 403, path
        elif method == "GET":
            assert r.status_code == expected_read(path), path
        elif path.startswith("/api/sim/"):
            assert r.status_code == 403, path
    r = client.get(f"/api/runs/{client.get('/api/state', headers=bearer(tokens['viewer'])).json()['run_id']}"
                   "/export.csv", headers=bearer(tokens["viewer"]))  # fmt: skip
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert ws_refused(client, headers=bearer(tokens["viewer"])) == 4403


def test_a_trainer_may_do_everything(client, tokens):
    h = bearer(tokens["trainer"])
    for method, path in http_routes(client.app):
        r = call(client, method, path, h)
        assert r.status_code not in (401, 403, 429) and r.status_code < 500, (method, path, r.status_code)
        if method == "GET":
            assert r.status_code == expected_read(path), path
    assert client.post("/api/sim/mode", json={"mode": "intervention"}, headers=h).json()["mode"] == "intervention"
    assert client.post("/api/sim/pause", headers=h).json()["paused"] is True
    assert client.post("/api/sim/resume", headers=h).json()["paused"] is False
    ws_accepted(client, headers=h)
    ws_accepted(client, f"/ws/control?token={tokens['trainer']}")


def test_sign_in_sets_a_strict_http_only_cookie_that_pages_and_the_websocket_accept(client, tokens):
    assert client.get("/api/auth/me").status_code == 401
    r = client.post("/api/auth/login", json={"token": tokens["trainer"]})
    assert r.status_code == 200 and r.json() == {"name": "tess", "role": "trainer", "auth": "on"}
    cookie = r.headers["set-cookie"]
    assert cookie.startswith(f"{auth.COOKIE}=") and "HttpOnly" in cookie and "SameSite=strict" in cookie
    assert "Path=/" in cookie
    page = client.get("/")
    assert page.status_code == 200 and 'id="signin-form"' not in page.text and 'id="view"' in page.text
    assert client.get("/dashboard").status_code == 200
    assert client.get("/api/auth/me").json()["name"] == "tess"
    assert client.post("/api/sim/pause").status_code == 200
    client.post("/api/sim/resume")
    ws_accepted(client)
    assert client.post("/api/auth/logout").status_code == 200
    assert client.get("/api/state").status_code == 401 and ws_refused(client) == 4401


def test_openapi_declares_the_security_schemes_on_every_route(client):
    spec = client.get("/openapi.json").json()
    assert set(spec["components"]["securitySchemes"]) == {"bearer", "cookie"}
    assert spec["components"]["securitySchemes"]["cookie"]["name"] == auth.COOKIE
    for route, path, methods in all_routes(client.app):
        if isinstance(route, APIRoute) and route.include_in_schema:
            for method in methods - {"HEAD"}:
                op = spec["paths"][re.sub(r":\w+}", "}", path)][method.lower()]  # {path:path} -> {path}
                assert path in PUBLIC_API or op.get("security"), (method, path)


# ----------------------------------------------------------------------------- failed sign-ins


def test_failed_sign_ins_are_rate_limited_per_address(client, tokens):
    client.app.state.auth.limiter = FailureLimiter(limit=10, window_s=60.0)
    for i in range(10):
        assert client.get("/api/state", headers=bearer(f"wrong-{i}")).status_code == 401
    r = client.get("/api/state", headers=bearer("wrong-again"))
    assert r.status_code == 429 and 1 <= int(r.headers["retry-after"]) <= 60
    assert client.post("/api/auth/login", json={"token": "wrong"}).status_code == 429
    assert ws_refused(client, headers=bearer("wrong")) == 4429
    # only further failures are refused: a good token passes (tests/test_hardening.py); none is unsigned
    assert client.get("/api/state", headers=bearer(tokens["trainer"])).status_code == 200
    assert client.get("/api/state").status_code == 401


# ----------------------------------------------------------------------------- tokens stay secret


def test_tokens_are_never_stored_nor_logged_in_clear(env, client, tokens, caplog):
    caplog.set_level(logging.DEBUG)
    settings = env[2]
    # a whole session: sign-in, pages, reads, commands, the websocket, refusals and sign-out
    client.post("/api/auth/login", json={"token": tokens["trainer"]})
    for method, path in http_routes(client.app):
        call(client, method, path)
    ws_accepted(client)
    client.post("/api/auth/logout")
    for role in ("labeler", "viewer", "revoked"):
        for method, path in http_routes(client.app)[:6]:
            call(client, method, path, bearer(tokens[role]))
        ws_refused(client, headers=bearer(tokens[role]))
    client.post("/api/auth/login", json={"token": tokens["revoked"]})

    # the database: every value of every column of every table (and the raw files)
    engine = create_engine(settings.db_url())
    with engine.connect() as conn:
        insp = inspect(conn)
        for name in insp.get_table_names():
            every_column = table(name, *[column(c["name"]) for c in insp.get_columns(name)])
            for row in conn.execute(select(every_column)):
                for value in row:
                    for token in tokens.values():
                        if isinstance(value, str):
                            assert token not in value, name
                        elif isinstance(value, bytes):
                            assert token.encode() not in value, name
    engine.dispose()
    db_file = settings.db_url().removeprefix("sqlite:///")
    for suffix in ("", "-wal"):
        try:
            raw = open(db_file + suffix, "rb").read()
        except FileNotFoundError:
            continue
        assert not any(t.encode() in raw for t in tokens.values())

    # the logs at DEBUG, ours and the libraries' (httpx's lines are the test client's, not the server's)
    server_side = [r for r in caplog.records if not r.name.startswith(("httpx", "httpcore"))]
    assert any(r.name == "col.auth" for r in server_side)  # the refusals were logged, without tokens
    for r in server_side:
        text = r.getMessage() + (r.exc_text or "")
        assert not any(t in text for t in tokens.values()), (r.name, text)


# ----------------------------------------------------------------------------- the col command


def test_col_users_add_prints_a_token_that_signs_in(env, client, capsys):
    url = env[2].db_url()
    assert main(["users", "add", "carol", "--role", "labeler", "--db", url]) == 0
    out = capsys.readouterr()
    token = out.out.strip().splitlines()[-1]
    assert len(token) == 43 and "carol (labeler)" in out.err
    assert client.get("/api/auth/me", headers=bearer(token)).json() == {"name": "carol", "role": "labeler",
                                                                        "auth": "on"}  # fmt: skip
    assert main(["users", "list", "--db", url]) == 0
    listing = capsys.readouterr().out
    assert "carol" in listing and token[:6] in listing and token not in listing
    assert main(["users", "add-token", "carol", "--db", url]) == 0
    second = capsys.readouterr().out.strip().splitlines()[-1]
    assert main(["users", "revoke-token", token[:6], "--db", url]) == 0
    assert client.get("/api/auth/me", headers=bearer(token)).status_code == 401
    assert client.get("/api/auth/me", headers=bearer(second)).status_code == 200
    assert main(["users", "revoke", "carol", "--db", url]) == 0
    assert client.get("/api/auth/me", headers=bearer(second)).status_code == 401
    with pytest.raises(SystemExit) as exc:
        main(["users", "add", "carol", "--role", "viewer", "--db", url])  # the name stays taken
    assert exc.value.code == 2


def test_auth_off_on_loopback_needs_no_sign_in(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, viewer=False, worker=False))) as c:
        assert c.get("/api/auth/me").json() == {"name": "local", "role": "trainer", "auth": "off"}
        assert c.get("/").status_code == 200 and c.post("/api/sim/pause").status_code == 200
        ws_accepted(c)
