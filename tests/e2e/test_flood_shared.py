"""Issue 15, finding 9: the websocket's flood limit holds across connections, on real servers.

Each connection of a flood here stays under the per-connection limit (``FLOOD_LIMIT`` in a
sliding second); together they pass the shared bucket of their user (sign-in on) or of their
address (sign-in off), and the server answers the documented ``error`` and closes with 1008. A
trainer at the page's rate, beside another user's flood, is never closed.
"""

from __future__ import annotations

import json
import threading
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.bench.serverproc import Server
from app.control import FLOOD_LIMIT
from tests.helpers import signed_server

CONNECTIONS = 10
PER_CONNECTION = FLOOD_LIMIT - 10  # each under the per-connection limit


def inp(seq: int) -> str:
    return json.dumps({"type": "input", "seq": seq, "axes": [0.0, 0.0, 0.0, 0.0], "takeover": False,
                       "source": "gamepad", "age_ms": 0})  # fmt: skip


def flood_one(url: str, out: list, start: threading.Barrier) -> None:
    """Send ``PER_CONNECTION`` frames at once, then read until the server closes (or for 5 s)."""
    errors, code = [], None
    with connect(url, open_timeout=10) as ws:
        start.wait(10)
        try:
            for i in range(PER_CONNECTION):
                ws.send(inp(i))
            deadline = time.monotonic() + 5.0  # the state comes at 10 Hz: never quiet
            while time.monotonic() < deadline:
                msg = json.loads(ws.recv(timeout=5))
                if msg["type"] == "error":
                    errors.append(msg["error"])
        except TimeoutError:
            pass
        except ConnectionClosed as exc:  # while still sending, the error reply may go unread: the close frame says it too
            code = exc.rcvd.code if exc.rcvd else None
            if exc.rcvd and exc.rcvd.reason:
                errors.append(exc.rcvd.reason)
    out.append((code, errors))


def flood(url: str, n: int = CONNECTIONS) -> list[tuple[int | None, list[str]]]:
    out: list = []
    start = threading.Barrier(n)
    threads = [threading.Thread(target=flood_one, args=(url, out, start)) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(out) == n
    return out


def closed_by_the_shared_limit(results) -> int:
    return sum(code == 1008 and any("from this user or address" in e for e in errors) for code, errors in results)


def test_many_connections_from_one_address_are_limited_together(tmp_path):
    srv = Server(tmp_path, "--no-viewer", "--no-worker", "--no-gusts").start()
    try:
        results = flood(srv.url.replace("http", "ws") + "/ws/control")
        assert closed_by_the_shared_limit(results) >= 1, results
        assert srv.get("/api/state")["type"] == "state"  # the server goes on
    finally:
        srv.stop()


def test_a_users_flood_is_limited_and_never_closes_another_trainer_at_the_page_rate(tmp_path):
    with signed_server(tmp_path) as (srv, tokens):
        page = trainer_beside_a_flood(f"ws://127.0.0.1:{srv.port}/ws/control?token=", tokens)
    assert page["closed"] is None and page["sent"] > 0, page


def trainer_beside_a_flood(base: str, tokens: dict[str, str]) -> dict:
    """tess at the page's rate while rex floods; what tess's connection saw."""
    page: dict = {"closed": None, "sent": 0}
    stop = threading.Event()

    def trainer_page():  # the page's cadence: a frame every 15 ms, a ping every 2 s
        with connect(base + tokens["tess"], open_timeout=10) as ws:
            try:
                next_ping = time.monotonic()
                while not stop.is_set():
                    ws.send(inp(page["sent"]))
                    page["sent"] += 1
                    if time.monotonic() >= next_ping:
                        ws.send(json.dumps({"type": "ping", "t": 1}))
                        next_ping += 2.0
                    time.sleep(0.015)
                ws.send(json.dumps({"type": "ping", "t": 2}))
                while json.loads(ws.recv(timeout=5)).get("t") != 2:
                    pass
            except ConnectionClosed as exc:
                page["closed"] = exc.rcvd

    t = threading.Thread(target=trainer_page)
    t.start()
    try:
        results = flood(base + tokens["rex"])
    finally:
        stop.set()
        t.join(30)
    assert closed_by_the_shared_limit(results) >= 1, results
    return page
