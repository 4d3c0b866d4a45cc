"""The load phases of ``col bench attack`` (``attack.py``): concurrent large bodies, a retried-label
storm and a many-connection flood."""

from __future__ import annotations

import asyncio
import json
import random
import socket
import sqlite3
import threading
import time
import urllib.request
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

from app.bench.serverproc import Server
from app.sim import SimConfig

FLUSH_S = SimConfig().flush_every_s
"""The recorder commits at least this often: the label storm waits this long (and 1 s) for its last
labels to reach the store, and ``attack.py``'s goal for the longest flight uncommitted is it."""


# ----------------------------------------------------------------------------- 3. large bodies


def attack_bodies(srv: Server, clients: int, body_mb: float, seconds: float) -> dict:
    """``clients`` threads, each streaming ``body_mb`` MB bodies to the sign-in route without a token."""
    statuses, lock = Counter(), threading.Lock()
    t_end = time.monotonic() + seconds

    def client(i: int) -> None:
        n = 0
        while time.monotonic() < t_end:
            status = _big_request(srv.port, int(body_mb * 2**20), chunked=(i + n) % 2 == 1)
            with lock:
                statuses[status] += 1
            n += 1

    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(seconds + 120)
    return {"cases": sum(statuses.values()), "status": dict(statuses),
            "5xx": sum(v for k, v in statuses.items() if k.startswith("5"))}  # fmt: skip


def _big_request(port: int, size: int, chunked: bool) -> str:
    """Stream a ``size``-byte body until the server answers or closes; its status (or what happened)."""
    chunk = b"x" * 65536
    length = "Transfer-Encoding: chunked" if chunked else f"Content-Length: {size}"
    head = (f"POST /api/auth/login HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
            f"{length}\r\nConnection: close\r\n\r\n").encode()  # fmt: skip
    frame = f"{len(chunk):x}\r\n".encode() + chunk + b"\r\n" if chunked else chunk
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        try:
            s.sendall(head)
            for _ in range(size // len(chunk)):
                s.sendall(frame)
            s.sendall(b"0\r\n\r\n" if chunked else b"")
        except OSError:  # refused mid-body: the answer is waiting
            pass
        try:
            line = s.recv(64).split(b"\r\n")[0].decode(errors="replace")
        except OSError as exc:
            return f"no answer ({type(exc).__name__})"
    parts = line.split()
    return parts[1] if len(parts) > 1 and parts[0].startswith("HTTP/") else f"no answer ({line[:20]!r})"


# ----------------------------------------------------------------------------- 4. retried labels


def attack_labels(srv: Server, token: str, ids: int, repeats: int, seconds: float) -> dict:
    """Each live label sent, then resent ``repeats`` times (HTTP and websocket alternately) over
    ``seconds`` while the sim steps: how many were stored per ``client_id``."""
    from websockets.sync.client import connect

    keys = [f"storm-{random.getrandbits(32):08x}-{i}" for i in range(ids)]
    sends = [(k, r) for r in range(repeats + 1) for k in keys]
    statuses, posts, gap = Counter(), [], seconds / max(1, len(sends))
    t0 = time.monotonic()
    with connect(f"{srv.url.replace('http', 'ws')}/ws/control?token={token}", open_timeout=30) as ws, \
            ThreadPoolExecutor(8) as pool:  # the HTTP ones concurrently: the storm keeps its pace
        for n, (key, r) in enumerate(sends):
            time.sleep(max(0.0, t0 + n * gap - time.monotonic()))
            body = {"label": "good" if n % 2 else "bad", "client_id": key}
            if r % 2 == 0:
                posts.append(pool.submit(_post, srv, "/api/sim/label", body))
            else:
                ws.send(json.dumps({"type": "label", **body}))
                statuses["ws"] += 1
        statuses.update(f.result() for f in posts)
    time.sleep(FLUSH_S + 1.0)  # the last labels reach the store
    with sqlite3.connect(f"file:{srv.data_dir / 'col.db'}?mode=ro", uri=True) as db:
        stored = dict(db.execute("SELECT client_id, count(*) FROM labels WHERE client_id LIKE 'storm-%' "
                                 "GROUP BY client_id").fetchall())  # fmt: skip
    counts = Counter(stored.get(k, 0) for k in keys)
    return {"cases": len(sends), "status": dict(statuses), "5xx": sum(v for k, v in statuses.items()
            if str(k).startswith("5")), "labels": ids, "stored_once": counts.get(1, 0),
            "stored_twice_or_more": sum(v for c, v in counts.items() if c > 1), "missing": counts.get(0, 0)}  # fmt: skip


def _post(srv: Server, path: str, body: dict) -> str:
    req = urllib.request.Request(srv.url + path, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json", "Authorization": f"Bearer {srv.token}"})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return str(r.status)
    except urllib.error.HTTPError as exc:
        return str(exc.code)


# ----------------------------------------------------------------------------- 5. flood


def attack_flood(srv: Server, token: str, connections: int, rate: float, seconds: float) -> dict:
    """``connections`` clients of one user, each at ``rate`` messages/s; closed ones reconnect."""
    before = srv.get("/api/stats")["input_messages"]
    out = asyncio.run(_flood(f"{srv.url.replace('http', 'ws')}/ws/control?token={token}", connections, rate, seconds))
    out["accepted_per_s"] = (srv.get("/api/stats")["input_messages"] - before) / seconds
    return out


async def _flood(url: str, connections: int, rate: float, seconds: float) -> dict:
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed, InvalidStatus

    msg = json.dumps({"type": "input", "seq": 0, "axes": [0.0, 0.0, 0.0, 0.0], "takeover": False,
                      "source": "gamepad", "age_ms": 0})  # fmt: skip
    closes, sent, refused = Counter(), [0], [0]
    t_end = time.monotonic() + seconds

    async def client() -> None:
        while time.monotonic() < t_end:
            try:
                async with connect(url, open_timeout=30, max_queue=None) as ws:
                    while time.monotonic() < t_end:
                        await ws.send(msg)
                        sent[0] += 1
                        await asyncio.sleep(1.0 / rate)
            except ConnectionClosed as exc:
                closes[exc.rcvd.code if exc.rcvd else "abnormal"] += 1
                await asyncio.sleep(0.1)
            except (InvalidStatus, OSError, TimeoutError):
                refused[0] += 1
                await asyncio.sleep(0.1)

    await asyncio.gather(*(client() for _ in range(connections)))
    return {"cases": sent[0], "sent_per_s": sent[0] / seconds, "closed": dict(closes), "refused": refused[0]}
