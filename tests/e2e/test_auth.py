"""Sign-in on a real ``col serve`` with auth on: a request or a websocket handshake without a
trainer's token is refused, a trainer's token is accepted, and no token reaches the server's log."""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.bench.serverproc import Server
from app.store import Store, default_url


def test_a_real_server_with_auth_on_refuses_the_handshake_and_logs_no_token(tmp_path):
    with Store(default_url(tmp_path)) as store:
        trainer, labeler = store.create_user(name="tess", role="trainer")[1], store.create_user(name="lee", role="labeler")[1]
    srv = Server(tmp_path, "--auth", "on", "--no-viewer", "--no-worker", token=trainer).start()
    try:
        assert srv.get("/api/auth/me") == {"name": "tess", "role": "trainer", "auth": "on"}
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(srv.url + "/api/state", timeout=5)
        assert exc.value.code == 401
        ws_url = srv.url.replace("http", "ws") + "/ws/control"
        for url in (ws_url, f"{ws_url}?token={labeler}"):
            with pytest.raises(InvalidStatus) as refused:
                connect(url, open_timeout=5)
            assert refused.value.response.status_code == 403  # closed before accept: uvicorn answers 403
        with connect(f"{ws_url}?token={trainer}", open_timeout=5) as ws:
            assert json.loads(ws.recv(timeout=5))["type"] == "state"
    finally:
        srv.stop()
    log = srv.log.read_text()
    assert "sign-in on" in log and trainer not in log and labeler not in log
