"""The security review's findings, each with a test that failed before its fix (``app/security.py``,
``app/auth.py``, ``app/control.py``): request bodies are limited before any route runs; Host and
Origin are checked (DNS rebinding, cross-site requests and websockets); failed sign-ins never lock
out a valid token; a revoked token's open websocket is closed; ids beyond the store's range are a
422; huge numbers in a websocket frame get the documented error reply; one websocket frame limit; run
names are bounded; every response carries the security headers. In-process (TestClient) and on
real servers (``app.bench.serverproc``, loopback only). What a browser does is tests/e2e/test_browser_origin.py.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import socket
import time
import urllib.error
import urllib.request

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from app.auth import Authenticator, FailureLimiter
from app.bench.serverproc import Server
from app.cli import main
from app.control import MAX_MESSAGE_BYTES, InputError, parse_message
from app.main import ASSETS, Settings, create_app
from app.store import Store, default_url
from app.store.rows import TokenUser
from tests.helpers import signed_server as start_signed_server

LIMIT = 16 * 1024  # docs/api.md: the request body limit
EVIL = "http://evil.example"
HUGE = "1" + "0" * 400  # a 401-digit integer, as JSON text


def inp(**kw) -> str:
    m = {"type": "input", "seq": 1, "axes": [0.0, 0.0, 0.0, 0.0], "takeover": False, "source": "keyboard",
         "age_ms": 0}  # fmt: skip
    m.update(kw)
    return json.dumps(m)


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    """The app as `col serve` runs it by default: loopback, sign-in off."""
    settings = Settings(data_dir=tmp_path_factory.mktemp("open"), viewer=False, worker=False)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


@pytest.fixture(scope="module")
def signed(tmp_path_factory):
    """The app with sign-in on; its tokens by user name (all trainers)."""
    data = tmp_path_factory.mktemp("signed")
    with Store(default_url(data)) as store:
        tokens = {name: store.create_user(name=name, role="trainer")[1] for name in ("tess", "rita", "toby")}
    with TestClient(create_app(Settings(data_dir=data, viewer=False, worker=False, auth="on"))) as c:
        yield c, tokens


def ws_messages_until_close(ws, seconds: float) -> tuple[int | None, float]:
    """Read a TestClient websocket until the server closes it: (close code, seconds it took)."""
    t0 = time.monotonic()
    try:
        for _ in range(int(seconds * 50) + 50):  # the state comes at 10 Hz
            ws.receive_text()
            if time.monotonic() - t0 > seconds:
                return None, time.monotonic() - t0
    except WebSocketDisconnect as exc:
        return exc.code, time.monotonic() - t0
    return None, time.monotonic() - t0


def next_of(ws, kind: str) -> dict:
    """The next message of ``kind`` on a TestClient websocket (state messages come between)."""
    for _ in range(60):
        if (m := json.loads(ws.receive_text()))["type"] == kind:
            return m
    raise AssertionError(f"no {kind} message")


def error_then_pong(ws) -> dict:
    """The error reply to the frame just sent, then proof that the connection still answers a ping."""
    error = next_of(ws, "error")
    ws.send_text(json.dumps({"type": "ping", "t": 7}))
    next_of(ws, "pong")
    return error


# ----------------------------------------------------------------------------- 1. request bodies


def test_a_body_over_the_limit_is_refused_before_the_route_runs(client):
    from app import security

    assert security.MAX_BODY_BYTES == LIMIT
    client.post("/api/sim/resume")
    runs = len(client.get("/api/runs").json())
    big = json.dumps({"name": "x" * LIMIT}).encode()
    for path in ("/api/sim/new-run", "/api/sim/pause", "/api/auth/login"):
        r = client.post(path, content=big, headers={"Content-Type": "application/json"})
        assert r.status_code == 413 and r.json() == {"detail": f"request body larger than {LIMIT} bytes"}, path

    def chunks():  # no Content-Length: Transfer-Encoding chunked
        for _ in range(4):
            yield b"x" * (LIMIT // 2)

    r = client.post("/api/sim/pause", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    assert len(client.get("/api/runs").json()) == runs and client.get("/api/state").json()["paused"] is False
    # the largest legitimate bodies fit: a 200-character name, every character escaped
    assert len(json.dumps({"name": "\u00e9" * 200})) < LIMIT
    assert client.post("/api/sim/new-run", json={"name": "\u00e9" * 200}).status_code == 200


async def _probe(body_messages, limit=100):
    """Run ``BodyLimit`` over a fake app: (app called?, what it received, what was sent, reads)."""
    from app.security import BodyLimit

    called, got, sent, reads = [], [], [], [0]
    pending = list(body_messages)

    async def receive():
        reads[0] += 1
        return pending.pop(0) if pending else {"type": "http.disconnect"}

    async def send(message):
        sent.append(message)

    async def app(scope, receive, send):
        called.append(True)
        got.append(await receive())

    scope = {"type": "http", "method": "POST", "path": "/", "headers": []}
    await BodyLimit(app, max_bytes=limit)(scope, receive, send)
    return bool(called), got, sent, reads[0]


def test_the_body_limit_stops_reading_at_the_limit_and_never_calls_the_app():
    import asyncio

    stream = [{"type": "http.request", "body": b"x" * 40, "more_body": True} for _ in range(1000)]
    called, _, sent, reads = asyncio.run(_probe(stream))
    assert not called and sent[0]["status"] == 413 and reads == 3  # 120 bytes > 100: the rest is never read
    called, got, _, _ = asyncio.run(_probe(stream[:2] + [{"type": "http.request", "body": b"y"}]))
    assert called and got == [{"type": "http.request", "body": b"x" * 80 + b"y", "more_body": False}]


def _raw_request(port: int, head: str, body_parts=(), timeout=10.0) -> str:
    """Send a hand-made HTTP request to 127.0.0.1:port; the status line of the answer."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(head.encode())
        try:
            for part in body_parts:
                sock.sendall(part)
        except OSError:  # the server answered and closed while we sent: fine
            pass
        data = b""
        while b"\r\n" not in data:
            chunk = sock.recv(4096)
            if not chunk:
                break
            data += chunk
    return data.split(b"\r\n", 1)[0].decode()


# ----------------------------------------------------------------------------- 2. Host and Origin


def test_same_origin_compares_scheme_host_and_port():
    from app.security import same_origin

    assert same_origin("http://127.0.0.1:8000", "127.0.0.1:8000")
    assert same_origin("http://LOCALHOST:8000", "localhost:8000") and same_origin("http://[::1]:80", "[::1]")
    assert same_origin("https://col.example.org", "col.example.org")  # behind a TLS proxy
    assert not same_origin("http://127.0.0.1:9000", "127.0.0.1:8000")  # another loopback port: another site
    assert not same_origin("http://localhost:8000", "127.0.0.1:8000")
    assert not same_origin("null", "127.0.0.1:8000") and not same_origin(EVIL, "127.0.0.1:8000")
    assert not same_origin("http://127.0.0.1:8000/x", "127.0.0.1:8000") and not same_origin("", "")


def test_the_allowed_hosts_are_the_bound_names_on_the_servers_port():
    from app.security import allowed_hosts

    loop = allowed_hosts("127.0.0.1")
    server = ("127.0.0.1", 8000)
    for host in ("127.0.0.1:8000", "localhost:8000", "[::1]:8000", "LocalHost:8000"):
        assert loop.allows(host, server), host
    for host in ("evil.example:8000", "127.0.0.1:8001", "localhost", "", None, "127.0.0.1:x", "[::1"):
        assert not loop.allows(host, server), host
    lan = allowed_hosts("192.168.1.5", ("col.lan", "proxy.example:443"))
    assert lan.allows("192.168.1.5:8000", ("192.168.1.5", 8000)) and lan.allows("col.lan:1234", None)
    assert lan.allows("proxy.example", ("192.168.1.5", 8000), "https")
    assert not lan.allows("localhost:8000", ("192.168.1.5", 8000)) and not lan.allows("proxy.example:80", None)
    assert allowed_hosts("0.0.0.0").allows("anything.example:1", ("10.0.0.2", 8000))
    assert Settings(host="10.1.2.3", allowed_hosts=["col.lan"]).allowed_hosts == ("col.lan",)
    with pytest.raises(ValueError):
        Settings(allowed_hosts=("col.lan:http",))


def test_col_serve_refuses_a_malformed_allowed_host(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--allowed-host", "col.lan", "--allowed-host", "col.lan:99999", "--no-viewer"])
    assert exc.value.code == 2 and "not a host[:port]: 'col.lan:99999'" in capsys.readouterr().err


def test_cross_origin_commands_and_websockets_are_refused(client):
    runs, inputs = len(client.get("/api/runs").json()), client.get("/api/stats").json()["input_messages"]
    client.post("/api/sim/resume")
    # what a foreign page can send: a no-cors text/plain POST, a form POST, an opaque origin
    for origin in (EVIL, "http://127.0.0.1:9", "null"):
        r = client.post("/api/sim/new-run", content='{"name": "pwned"}',
                        headers={"Content-Type": "text/plain", "Origin": origin})  # fmt: skip
        assert r.status_code == 403 and "cross-origin" in r.json()["detail"], origin
        assert client.post("/api/sim/pause", headers={"Origin": origin}).status_code == 403
        with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(
                "/ws/control", headers={"Origin": origin}) as ws:  # fmt: skip
            ws.send_text(inp(takeover=True))
            ws.receive_text()
        assert refused.value.code == 4403
    assert len(client.get("/api/runs").json()) == runs and client.get("/api/state").json()["paused"] is False
    assert client.get("/api/stats").json()["input_messages"] == inputs
    # the page itself (same origin), scripts (no Origin) and reads from anywhere pass
    assert client.post("/api/sim/pause", headers={"Origin": "http://testserver"}).status_code == 200
    assert client.post("/api/sim/resume").status_code == 200
    assert client.get("/api/state", headers={"Origin": EVIL}).status_code == 200
    with client.websocket_connect("/ws/control", headers={"Origin": "http://testserver"}) as ws:
        assert json.loads(ws.receive_text())["type"] == "state"


def test_a_foreign_host_header_is_refused(client):
    for host in ("evil.example", "evil.example:80", "127.0.0.1.nip.io"):
        r = client.get("/api/state", headers={"Host": host})
        assert r.status_code == 400 and "--allowed-host" in r.json()["detail"], host
        with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(
                "/ws/control", headers={"Host": host}) as ws:  # fmt: skip
            ws.receive_text()
        assert refused.value.code == 4400
    assert client.get("/").status_code == 200  # the test client's own name: the address it "connected" to


@pytest.fixture(scope="module")
def open_server(tmp_path_factory):
    """A real `col serve` as by default: loopback, sign-in off."""
    srv = Server(tmp_path_factory.mktemp("open-srv"), "--no-viewer", "--no-worker", "--no-gusts").start()
    yield srv
    srv.stop()


def _status(url: str, headers: dict[str, str], method: str = "GET") -> int:
    req = urllib.request.Request(url, headers=headers, method=method, data=b"" if method == "POST" else None)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def test_a_real_server_checks_host_and_origin(open_server):
    srv, port = open_server, open_server.port
    for host, status in ((f"127.0.0.1:{port}", 200), (f"localhost:{port}", 200), (f"[::1]:{port}", 200),
                         (f"evil.example:{port}", 400), ("127.0.0.1:1", 400), ("localhost", 400)):
        assert _status(srv.url + "/api/state", {"Host": host}) == status, host
    assert _status(srv.url + "/api/sim/pause", {"Origin": EVIL}, "POST") == 403
    assert _status(srv.url + "/api/sim/pause", {"Origin": f"http://127.0.0.1:{port}"}, "POST") == 200
    srv.post("/api/sim/resume")
    ws_url = f"ws://127.0.0.1:{port}/ws/control"
    for url, origin in ((ws_url, EVIL), (ws_url, f"http://localhost:{port}"),
                        (f"ws://evil.example:{port}/ws/control", None)):  # DNS rebinding: sent to 127.0.0.1
        with pytest.raises(InvalidStatus) as refused:
            connect(url, origin=origin, open_timeout=5, sock=socket.create_connection(("127.0.0.1", port), 5))
        assert refused.value.response.status_code == 403, (url, origin)
    with connect(ws_url, origin=f"http://127.0.0.1:{port}", open_timeout=5) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "state"
    assert srv.get("/api/stats")["input_messages"] == 0


# ----------------------------------------------------------------------------- 3. failed sign-ins


def test_failed_sign_ins_never_lock_out_a_valid_token(signed):
    client, tokens = signed
    client.app.state.auth.limiter = FailureLimiter(limit=3, window_s=60.0)
    try:
        for i in range(3):
            assert client.get("/api/state", headers=bearer(f"wrong-{i}")).status_code == 401
        assert client.get("/api/state", headers=bearer("wrong")).status_code == 429
        assert client.post("/api/auth/login", json={"token": "wrong"}).status_code == 429
        # someone else's failures from the same address change nothing for a valid token
        assert client.get("/api/state", headers=bearer(tokens["tess"])).status_code == 200
        assert client.post("/api/auth/login", json={"token": tokens["tess"]}).status_code == 200
        client.cookies.clear()
        with client.websocket_connect("/ws/control", headers=bearer(tokens["tess"])) as ws:
            assert json.loads(ws.receive_text())["type"] == "state"
        assert client.get("/api/state", headers=bearer("wrong-again")).status_code == 429
        with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(
                "/ws/control", headers=bearer("wrong")) as ws:  # fmt: skip
            ws.receive_text()
        assert refused.value.code == 4429
    finally:
        client.app.state.auth.limiter = FailureLimiter()


def test_throttled_failures_are_not_counted_and_a_valid_token_always_passes():
    users = {"good": TokenUser(user_id=1, name="tess", role="trainer", token_id=1)}
    auth = Authenticator("on", users.get, FailureLimiter(limit=2, window_s=60.0))
    codes = []
    for token in ("bad", "bad", "bad", "good", "bad") + ("bad",) * 100:
        try:
            codes.append(auth.identify(token, "10.0.0.1").name)
        except Exception as exc:
            codes.append(exc.status_code)
    assert codes[:6] == [401, 401, 429, "tess", 429, 429] and set(codes[6:]) == {429}
    assert len(auth.limiter._fails["10.0.0.1"]) == 2  # a flood of bad tokens adds no memory
    assert auth.identify("good", "10.0.0.2").name == "tess" and auth.identify(None, "10.0.0.1") is None


# ----------------------------------------------------------------------------- 4. revoked users


def test_revoking_a_user_or_a_token_closes_their_open_websocket_within_a_second(signed):
    client, tokens = signed
    store = client.app.state.col.store
    with client.websocket_connect("/ws/control", headers=bearer(tokens["rita"])) as ws:
        assert json.loads(ws.receive_text())["type"] == "state"
        store.revoke_user(name="rita")
        code, took = ws_messages_until_close(ws, 2.0)
    assert code == 4401 and took < 1.0, (code, took)
    with client.websocket_connect(f"/ws/control?token={tokens['toby']}") as ws:
        ws.receive_text()
        store.revoke_token(prefix_or_id=tokens["toby"][:6])
        code, took = ws_messages_until_close(ws, 2.0)
    assert code == 4401 and took < 1.0, (code, took)
    with client.websocket_connect("/ws/control", headers=bearer(tokens["tess"])) as ws:  # others keep theirs
        code, _ = ws_messages_until_close(ws, 1.2)
    assert code is None


@pytest.fixture(scope="module")
def signed_server(tmp_path_factory):
    """A real `col serve` with sign-in on and two trainers; their tokens."""
    with start_signed_server(tmp_path_factory.mktemp("signed-srv")) as started:
        yield started


def test_col_users_revoke_closes_the_websocket_on_a_real_server(signed_server):
    srv, tokens = signed_server
    with connect(f"ws://127.0.0.1:{srv.port}/ws/control?token={tokens['rex']}", open_timeout=5) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "state"
        assert main(["users", "revoke", "rex", "--db", srv.db]) == 0  # another process, as a person would
        t0 = time.monotonic()
        with pytest.raises(ConnectionClosed) as closed:
            for _ in range(100):
                ws.recv(timeout=3)
        took = time.monotonic() - t0
    assert closed.value.rcvd.code == 4401 and took < 1.0, (closed.value.rcvd, took)


def test_a_real_server_refuses_huge_bodies_at_once(signed_server):
    srv, _ = signed_server
    head = f"POST /api/auth/login HTTP/1.1\r\nHost: 127.0.0.1:{srv.port}\r\nContent-Type: application/json\r\n"
    t0 = time.monotonic()
    assert _raw_request(srv.port, head + "Content-Length: 100000000\r\n\r\n").startswith("HTTP/1.1 413 ")
    assert time.monotonic() - t0 < 3.0  # answered without waiting for (or holding) the 100 MB
    chunk = b"2000\r\n" + b"x" * 0x2000 + b"\r\n"
    status = _raw_request(srv.port, head + "Transfer-Encoding: chunked\r\n\r\n", [chunk] * 4 + [b"0\r\n\r\n"])
    assert status.startswith("HTTP/1.1 413 ")
    assert srv.get("/api/auth/me")["name"] == "tess"


# ----------------------------------------------------------------------------- 5. ids out of range


def _int_params(spec: dict) -> list[tuple[str, str, str, str]]:
    """(method, path, where, name) of every integer path or query parameter of the API."""
    out = []
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            for p in op.get("parameters", []):
                schemas = [p["schema"], *p["schema"].get("anyOf", [])]
                if any(s.get("type") == "integer" for s in schemas):
                    out.append((method.upper(), path, p["in"], p["name"]))
    return out


def _call(client, method: str, path: str, where: str, name: str, value: int):
    url = re.sub(r"\{[^}]+\}", "1", path.replace("{" + name + "}", str(value)) if where == "path" else path)
    params = {name: str(value)} if where == "query" else None
    body = {"label": "good", "t_start": 0, "t_end": 0, "client_id": "c-1"} if method == "POST" else None
    return client.request(method, url, params=params, json=body)


def test_ids_beyond_the_stores_range_are_422_on_every_route(store_url, tmp_path):
    settings = Settings(db=store_url, data_dir=tmp_path, viewer=False, worker=False)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        params = _int_params(c.get("/openapi.json").json())
        assert len(params) >= 11, params  # run_id x6, after, episode_id x3, queue's run_id and limit
        for method, path, where, name in params:
            for value in (2**63, 2**64, -(2**63) - 1, 10**30, 2**31):  # SQLite: OverflowError; PostgreSQL: int4
                r = _call(c, method, path, where, name, value)
                assert r.status_code == 422, (method, path, name, value, r.status_code)
            if name != "limit":
                for value in (2**31 - 1, -(2**31), 0):  # in range: an unknown id, never a 500
                    r = _call(c, method, path, where, name, value)
                    assert r.status_code < 500, (method, path, name, value, r.status_code, r.text)


# ----------------------------------------------------------------------------- 6. huge numbers on the websocket


@pytest.mark.parametrize("raw", [
    '{"type": "input", "seq": 1, "axes": [%s, 0, 0, 0]}' % HUGE,
    '{"type": "input", "seq": 1, "axes": [0, 0, 0, -%s]}' % HUGE,
    '{"type": "input", "seq": 1, "axes": [0, 0, 0, 0], "age_ms": %s}' % HUGE,
    '{"type": "ping", "t": %s}' % HUGE,
    '{"type": "ping", "t": -%s}' % HUGE,
    '{"type": "input", "seq": %s, "axes": [0, 0, 0, 0]}' % HUGE,
    '{"type": "ping", "t": 1e999}',
])
def test_huge_numbers_get_the_error_reply_and_the_connection_stays(client, raw):
    with pytest.raises(InputError, match="must be"):
        parse_message(raw)
    with client.websocket_connect("/ws/control") as ws:
        ws.send_text(raw)
        assert "must be" in error_then_pong(ws)["error"]


def test_numbers_in_range_still_parse():
    assert parse_message('{"type": "ping", "t": 1734150000000}')["t"] == 1734150000000.0
    m = parse_message('{"type": "input", "seq": 3, "axes": [1, -1, 0, 0.5], "age_ms": 60000}')
    assert m["axes"] == (1.0, -1.0, 0.0, 0.5) and isinstance(m["axes"][0], float) and m["age_ms"] == 60000.0


# ----------------------------------------------------------------------------- 7. one frame limit


def _frame(size: int) -> str:
    """An invalid input frame of exactly ``size`` bytes (its padding field is unknown, its axes short)."""
    head = '{"type": "input", "axes": [0], "pad": "'
    return head + "y" * (size - len(head) - 2) + '"}'


def test_one_frame_limit_in_process(client):
    assert len(_frame(MAX_MESSAGE_BYTES).encode()) == MAX_MESSAGE_BYTES
    with client.websocket_connect("/ws/control") as ws:
        ws.send_text(_frame(MAX_MESSAGE_BYTES))  # at the limit: refused with a reason, the connection stays
        assert "axes" in error_then_pong(ws)["error"]
        ws.send_text(_frame(MAX_MESSAGE_BYTES + 1))
        code, _ = ws_messages_until_close(ws, 2.0)
    assert code == 1009
    with client.websocket_connect("/ws/control") as ws:
        ws.send_text(_frame(64 * 1024 + 10))  # what uvicorn's old limit let through to an error reply
        assert ws_messages_until_close(ws, 2.0)[0] == 1009
    with client.websocket_connect("/ws/control") as ws:
        ws.send_bytes(b"x" * (MAX_MESSAGE_BYTES + 1))
        assert ws_messages_until_close(ws, 2.0)[0] == 1009


def test_one_frame_limit_on_a_real_server(signed_server):
    srv, tokens = signed_server
    for size, between_64k_and_1mb in ((MAX_MESSAGE_BYTES + 1, False), (100_000, True)):
        with connect(f"ws://127.0.0.1:{srv.port}/ws/control?token={tokens['tess']}", open_timeout=5) as ws:
            ws.send(_frame(MAX_MESSAGE_BYTES))
            while (m := json.loads(ws.recv(timeout=5)))["type"] != "error":
                pass
            assert "axes" in m["error"]
            ws.send(_frame(size))
            with pytest.raises(ConnectionClosed) as closed:
                for _ in range(100):
                    ws.recv(timeout=5)
        assert closed.value.rcvd.code == 1009, (size, closed.value.rcvd)


# ----------------------------------------------------------------------------- 8. run names and headers


def test_run_names_are_limited_to_200_characters(client):
    runs = len(client.get("/api/runs").json())
    r = client.post("/api/sim/new-run", json={"name": "n" * 201})
    assert r.status_code == 422 and "200" in json.dumps(r.json())
    assert len(client.get("/api/runs").json()) == runs
    assert client.post("/api/sim/new-run", json={"name": "n" * 200}).status_code == 200
    assert client.get("/api/runs").json()[-1]["name"] == "n" * 200


def _sha256_source(script: str) -> str:
    return f"'sha256-{base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()}'"


def test_every_response_carries_the_security_headers(client, signed):
    responses = {path: client.get(path) for path in ("/", "/dashboard", "/label", "/api/state", "/api/runs/999",
                                                     "/static/trainer.js", "/openapi.json", "/nowhere")}
    responses["413"] = client.post("/api/sim/pause", content=b"x" * (LIMIT + 1))
    responses["403"] = client.post("/api/sim/pause", headers={"Origin": EVIL})
    responses["400"] = client.get("/api/state", headers={"Host": "evil.example"})
    responses["401 page"] = signed[0].get("/")
    for what, r in responses.items():
        assert r.headers["x-content-type-options"] == "nosniff", what
        assert r.headers["referrer-policy"] == "same-origin", what
        assert r.headers["x-frame-options"] == "DENY", what
    for page in ("/", "/dashboard", "/label", "401 page"):
        csp = responses[page].headers["content-security-policy"]
        assert "script-src 'self'" in csp and "frame-ancestors 'none'" in csp and "object-src 'none'" in csp
        assert "unsafe-eval" not in csp and "script-src 'self' 'unsafe-inline'" not in csp
    assert "content-security-policy" not in responses["/api/state"].headers
    # inline scripts are allowed by their hash: the label page's import map, the sign-in form's script
    for page, file in (("/label", "label.html"), ("401 page", "login.html")):
        inline = re.findall(r"<script(?![^>]*src=)[^>]*>(.*?)</script>", (ASSETS / file).read_text(), re.S)
        assert inline and all(_sha256_source(s) in responses[page].headers["content-security-policy"]
                              for s in inline), page  # fmt: skip


def test_the_page_policy_frames_only_the_3d_view():
    from app.security import page_csp

    assert "frame-src 'self' http://localhost:8081;" in page_csp("<p>", ["http://localhost:8081"])
    assert "frame-src 'self';" in page_csp("<p>", [])
    assert "frame-src 'none'" in page_csp("<p>", None)
