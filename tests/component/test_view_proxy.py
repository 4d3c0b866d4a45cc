"""The 3D view through the app (``app/routes/view.py``): viser listens on loopback only, whatever
the app's ``--host``, and the app's ``/view/`` proxies its client and websocket behind the sign-in
and the Host / Origin checks. In-process (TestClient) with a real viser server behind it."""

from __future__ import annotations

import socket
import time

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.main import Settings, create_app
from app.store import Store, default_url
from tests.helpers import free_port, viser_messages

VISER = ["viser-v1.1.1"]  # the subprotocol viser's client offers (its version)


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def signed(tmp_path_factory):
    """The app served beyond loopback (0.0.0.0, so sign-in is on) with its viewer; a viewer-role
    token and a trainer token."""
    data = tmp_path_factory.mktemp("view")
    with Store(default_url(data)) as store:
        tokens = {role: store.create_user(name=role, role=role)[1] for role in ("viewer", "trainer")}
    settings = Settings(data_dir=data, host="0.0.0.0", worker=False, viser_port=free_port(), gusts=False)
    with TestClient(create_app(settings), base_url="http://col.lan:8000") as c:
        yield c, tokens


def refused_code(client, path="/view", **kw) -> int:
    with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect(path, **kw) as ws:
        ws.receive_bytes()
    return exc.value.code


def connects(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(2.0)
        return s.connect_ex((host, port)) == 0


def test_the_viewer_port_listens_on_loopback_only_when_the_app_serves_beyond_it(signed):
    client, _ = signed
    viewer = client.app.state.col.viewer
    assert viewer.host == "127.0.0.1" and client.app.state.col.settings.host == "0.0.0.0"
    assert connects("127.0.0.1", viewer.port)
    # 127.0.0.2 is this machine too: a socket bound to 0.0.0.0 (the app's host) would answer there
    assert not connects("127.0.0.2", viewer.port)


def test_the_proxied_view_needs_sign_in(signed):
    client, tokens = signed
    assert client.get("/view/").status_code == 401
    assert client.get("/view/", headers=bearer("not-a-token")).status_code == 401
    assert refused_code(client, subprotocols=VISER) == 4401
    assert refused_code(client, "/view?token=not-a-token", subprotocols=VISER) == 4401

    page = client.get("/view/", headers=bearer(tokens["viewer"]))
    assert page.status_code == 200 and "viser" in page.text.lower() and "<html" in page.text.lower()
    # framed by our own pages only: the CSP names who may, and no X-Frame-Options: DENY forbids it
    assert page.headers["content-security-policy"] == "frame-ancestors 'self'"
    assert "x-frame-options" not in page.headers
    assert client.get("/view", headers=bearer(tokens["viewer"]), follow_redirects=False).headers["location"] == "/view/"
    assert client.get("/view/%2e%2e/x", headers=bearer(tokens["viewer"])).status_code == 404  # no way out


def test_the_proxied_websocket_carries_the_scene_with_a_token(signed):
    client, tokens = signed
    with client.websocket_connect("/view", headers=bearer(tokens["viewer"]), subprotocols=VISER) as ws:
        assert ws.accepted_subprotocol == VISER[0]
        types = set()
        deadline = time.monotonic() + 10
        while "FrameMessage" not in types and time.monotonic() < deadline:
            types |= {m.get("type") for m in viser_messages(ws.receive_bytes())}
    assert {"FrameMessage", "GridMessage"} <= types, types  # the drone's frame, the ground


def test_the_proxied_websocket_refuses_a_foreign_origin_and_host(signed):
    client, tokens = signed
    hdr = bearer(tokens["viewer"])
    assert refused_code(client, headers={**hdr, "Origin": "http://evil.example"}, subprotocols=VISER) == 4403
    # the TestClient's websocket goes to ws://testserver: its own origin passes
    with client.websocket_connect("/view", headers={**hdr, "Origin": "http://testserver"}, subprotocols=VISER) as ws:
        assert viser_messages(ws.receive_bytes())


def test_a_revoked_token_loses_its_view_within_a_second(signed):
    client, _ = signed
    store = client.app.state.col.store
    _, token = store.create_user(name="vera", role="viewer")
    with client.websocket_connect("/view", headers=bearer(token), subprotocols=VISER) as ws:
        viser_messages(ws.receive_bytes())
        store.revoke_user(name="vera")
        t0 = time.monotonic()
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:
                ws.receive_bytes()
    assert closed.value.code == 4401 and time.monotonic() - t0 < 2.0
    assert client.get("/view/", headers=bearer(token)).status_code == 401


def test_the_view_on_loopback_may_be_framed_under_the_twin_name_and_checks_the_host(tmp_path):
    settings = Settings(data_dir=tmp_path, worker=False, viser_port=free_port(), gusts=False)  # auth off
    with TestClient(create_app(settings), base_url="http://127.0.0.1:8123") as client:
        assert client.get("/api/config").json()["view_path"] == "/view/"
        assert client.get("/api/config").json()["view_twin"] is True
        csp = client.get("/view/").headers["content-security-policy"]
        assert csp == "frame-ancestors 'self' http://localhost:8123"
        page_csp = client.get("/").headers["content-security-policy"]
        assert "frame-src 'self' http://localhost:8123;" in page_csp
        # DNS rebinding: a foreign name is refused for the view as for every route
        assert client.get("/view/", headers={"Host": "evil.example"}).status_code == 400
