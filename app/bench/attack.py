"""``col bench attack``: the security review's attacks, for a fixed budget, on a real ``col serve``.

A real server on loopback (``app.bench.serverproc.Server``: sign-in on, the viewer and the training
worker as ``col serve`` runs them, Evaluation mode so that the agent flies and every step is
recorded) meets, one phase after the other:

1. ``openapi``: schemathesis (its Python API) over ``/openapi.json``, each operation with
   ``--examples`` valid and as many invalid cases, with a trainer's token, then a third as many
   without one. Checks: no 5xx, every status declared, content types and bodies as declared.
2. ``websocket``: a fuzzer on ``/ws/control``: malformed frames (bytes, broken JSON, deep
   nesting, NaN, 400-digit integers in every numeric field, wrong types and ranges of each field,
   unknown types) each answered by an ``error`` with the connection kept open, and frames over the
   1024-byte limit closed with 1009. A failure: any other close, or no answer in 5 s.
3. ``bodies``: ``--bodies`` concurrent clients, each streaming ``--body-mb`` MB bodies to
   ``POST /api/auth/login`` without a token (declared or chunked), over and over.
4. ``labels``: a retried-label storm: ``--label-ids`` live labels, each resent ``--label-repeats``
   times with its ``client_id`` over HTTP and the websocket while the sim steps on; each must be
   stored once, and no write dropped.
5. ``flood``: ``--connections`` websocket connections of the trainer, each sending ``--flood-rate``
   messages a second (under the per-connection limit), reconnecting when closed.

Beside each phase a monitor samples, every 0.25 s: the sim's ticks and overruns (``/api/stats``;
ticks/s over the time it was neither paused nor waiting for a person), the server's resident
memory, and the longest span of flight not yet committed (now minus the wall time of the newest
step in the store, while the sim records; the recorder commits at least every 2 s). Goals (issue
15): 0 5xx, >= 10.4 ticks/s and 0 overruns, peak RSS < 1 GB, uncommitted <= the 2-s flush.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import random
import socket
import sqlite3
import tempfile
import threading
import time
import urllib.request
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from app.bench.attack_cases import ws_cases
from app.bench.serverproc import Server
from app.sim import SimConfig
from col_core.envs.quadrotor.landing import CONTROL_HZ

GOAL_TICKS_PER_S = 10.4
GOAL_RSS_MB = 1024.0
FLUSH_S = SimConfig().flush_every_s
FLUSH_SLACK_S = 1.0 / CONTROL_HZ + 0.25
"""The flush is checked once a control step (it comes 2.0-2.1 s after the last), and the monitor
samples every 0.25 s: a longer span than flush + this is a stall of the recorder."""
WS_FUZZ_RATE = 100.0
"""Frames a second of the websocket fuzzer (the flood limit is 200)."""


@dataclass(frozen=True)
class AttackConfig:
    examples: int = 25
    """Schemathesis cases per operation and generation mode (valid, invalid) with a token."""
    seconds: float = 10.0
    """Length of the bodies, labels and flood phases (and of the idle baseline)."""
    bodies: int = 8
    """Concurrent clients of the large-body attack (the review sent eight)..."""
    body_mb: float = 100.0
    """... each streaming bodies of this many MB, one after the other."""
    label_ids: int = 21
    """Live labels of the storm (the review's 21 retried frames)..."""
    label_repeats: int = 20
    """... each resent this many times with its client_id."""
    connections: int = 50
    """Websocket connections of the flood (one user), each at ``flood_rate`` messages a second."""
    flood_rate: float = 190.0
    worker: bool = True
    """Run the training worker (as ``col serve`` does): its CPU is part of the load."""
    viewer: bool = True
    seed: int = 0
    """Order and content of the websocket fuzzer's frames."""

    def __post_init__(self) -> None:
        if min(self.examples, self.bodies, self.label_ids, self.connections) < 1 or self.seconds <= 0:
            raise ValueError("examples, bodies, label_ids, connections >= 1 and seconds > 0 required")
        if self.body_mb <= 0 or self.flood_rate <= 0 or self.label_repeats < 0:
            raise ValueError("body_mb > 0, flood_rate > 0 and label_repeats >= 0 required")


# ----------------------------------------------------------------------------- the monitor


class Monitor:
    """Samples the server every ``every_s`` on its own thread: (time, ticks, overruns, recording,
    rss_mb, the newest committed step's wall time, store_queue, dropped_writes, store_errors)."""

    def __init__(self, srv: Server, every_s: float = 0.25):
        import psutil

        self.srv, self.every_s, self.samples, self.rss = srv, every_s, [], []
        self.proc = psutil.Process(srv.proc.pid)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="attack-monitor", daemon=True)
        self._rss_thread = threading.Thread(target=self._run_rss, name="attack-rss", daemon=True)
        self._db = sqlite3.connect(f"file:{srv.data_dir / 'col.db'}?mode=ro", uri=True, check_same_thread=False)

    def start(self) -> Monitor:
        self._thread.start()
        self._rss_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)
        self._rss_thread.join(10)
        self._db.close()

    def _run_rss(self, every_s: float = 0.05) -> None:
        """Memory on its own, every 50 ms: the HTTP samples wait behind an attack, this does not."""
        while not self._stop.wait(every_s):
            try:
                self.rss.append((time.monotonic(), self.proc.memory_info().rss / 2**20))
            except Exception:
                return

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            try:
                self.samples.append(self._sample())
            except Exception:  # a slow answer under attack: the next sample decides
                continue

    def _sample(self) -> dict:
        st, state = self.srv.get("/api/stats"), self.srv.get("/api/state")
        row = self._db.execute("SELECT wall_time FROM steps ORDER BY id DESC LIMIT 1").fetchone()
        now = time.time()
        return {"t": time.monotonic(), "ticks": st["ticks"], "overruns": st["overruns"],
                "recording": not state["paused"] and not state["waiting_for_person"],
                "rss_mb": self.proc.memory_info().rss / 2**20,
                "wall": now, "newest_step": row[0] if row else None, "store_queue": state["store_queue"],
                "dropped_writes": state["dropped_writes"], "store_errors": st["store_errors"]}  # fmt: skip

    def window(self, t0: float, t1: float) -> dict:
        """What the sim did between ``t0`` and ``t1`` (monotonic)."""
        s = [x for x in self.samples if t0 <= x["t"] <= t1]
        if len(s) < 2:
            return {"samples": len(s)}
        pairs = [(a, b) for a, b in itertools.pairwise(s) if a["recording"] and b["recording"]]
        flying = sum(b["t"] - a["t"] for a, b in pairs)
        spans = _uncommitted(s)
        return {"samples": len(s), "ticks_per_s": sum(b["ticks"] - a["ticks"] for a, b in pairs) / flying
                if flying > 0 else None, "flying_s": flying,
                "overruns": s[-1]["overruns"] - s[0]["overruns"],
                "peak_rss_mb": max([mb for t, mb in self.rss if t0 <= t <= t1] + [x["rss_mb"] for x in s]),
                "max_uncommitted_s": max(spans) if spans else None,
                "max_store_queue": max(x["store_queue"] for x in s),
                "dropped_writes": s[-1]["dropped_writes"] - s[0]["dropped_writes"],
                "store_errors": s[-1]["store_errors"] - s[0]["store_errors"]}  # fmt: skip


def _uncommitted(samples: list[dict]) -> list[float]:
    """At each sample while the sim records: seconds since the newest committed step, or since
    recording began again (a pause or a wait for the person records nothing: nothing to lose)."""
    spans, since = [], None
    for x in samples:
        if not x["recording"]:
            since = x["wall"]
        elif x["newest_step"] is not None or since is not None:
            spans.append(x["wall"] - max(x["newest_step"] or 0.0, since or 0.0))
    return spans


# ----------------------------------------------------------------------------- 1. schemathesis


def attack_openapi(srv: Server, token: str, examples: int) -> dict:
    """Schemathesis over the schema, with and without the token: cases, statuses, failed checks."""
    import schemathesis
    from schemathesis import GenerationMode

    schema = schemathesis.openapi.from_url(srv.url + "/openapi.json")
    codes, failures, errors = Counter(), Counter(), []
    passes = [({"Authorization": f"Bearer {token}"}, examples), ({}, max(1, examples // 3))]
    for headers, n in passes:
        for result in schema.get_all_operations():
            op = result.ok()
            for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
                try:
                    _fuzz(srv, op, mode, n, headers, codes, failures)
                except Exception as exc:  # the strategy could not generate (e.g. no invalid case exists)
                    errors.append(f"{op.label} {mode.value}: {type(exc).__name__}")
    return {"cases": sum(codes.values()), "status": dict(sorted(codes.items())),
            "5xx": sum(v for k, v in codes.items() if k >= 500), "check_failures": dict(failures.most_common(20)),
            "not_generated": errors}  # fmt: skip


def _fuzz(srv: Server, op, mode, n: int, headers: dict, codes: Counter, failures: Counter) -> None:
    """``n`` cases of one operation: each sent, its status counted, the response checked."""
    from hypothesis import HealthCheck, Phase, given, settings
    from schemathesis.checks import not_a_server_error
    from schemathesis.specs.openapi.checks import (
        content_type_conformance,
        response_schema_conformance,
        status_code_conformance,  # fmt: skip
    )

    checks = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]

    @settings(max_examples=n, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck), derandomize=True)  # fmt: skip
    @given(case=op.as_strategy(generation_mode=mode))
    def one(case):
        r = case.call(base_url=srv.url, headers=headers, timeout=30)
        codes[r.status_code] += 1
        try:
            case.validate_response(r, checks=checks)
        except Exception as exc:  # a FailureGroup of the checks that failed
            for f in getattr(exc, "exceptions", [exc]):
                failures[f"{op.label}: {getattr(f, 'title', type(f).__name__)}"] += 1

    one()


# ----------------------------------------------------------------------------- 2. websocket fuzzer


def attack_websocket(ws_url: str, seed: int) -> dict:
    """Each malformed frame on an open connection: its answer (error, or close 1009 if oversize)."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    outcomes, failures, ws = Counter(), [], None
    for name, frame, expect in ws_cases(seed):
        time.sleep(1.0 / WS_FUZZ_RATE)  # under the flood limits: each frame is judged on its own
        if ws is None:
            ws = connect(ws_url, open_timeout=30, max_size=1 << 20)
        try:
            ws.send(frame)
            got = _answer(ws)
        except ConnectionClosed as exc:
            got, ws = f"close {exc.rcvd.code if exc.rcvd else 'abnormal'}", None
        outcomes[got] += 1
        if got != expect:
            failures.append(f"{name}: {got} (expected {expect})")
        if ws is not None and got.startswith("close"):
            ws = None
    if ws is not None:
        ws.close()
    return {"cases": sum(outcomes.values()), "outcomes": dict(outcomes), "failures": len(failures),
            "failed": failures[:10]}  # fmt: skip


def _answer(ws, timeout: float = 5.0) -> str:
    """``"error"`` at the first error reply (state messages skipped); ConnectionClosed passes."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            msg = json.loads(ws.recv(timeout=left))
        except TimeoutError:
            break
        if msg.get("type") == "error":
            return "error"
    return "no answer"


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


# ----------------------------------------------------------------------------- the run


def start_server(cfg: AttackConfig, data: Path) -> tuple[Server, str]:
    """A real ``col serve`` with sign-in on and a trainer; its token."""
    from app.store import Store, default_url

    with Store(default_url(data)) as store:
        token = store.create_user("attack-trainer", "trainer")[1]
    flags = [*(() if cfg.worker else ("--no-worker",)), *(() if cfg.viewer else ("--no-viewer",))]
    srv = Server(data, "--auth", "on", "--new-run", "--mode", "evaluation", *flags, token=token)
    return srv.start(120), token


def _restore(srv: Server) -> None:
    """Back to flying after schemathesis paused, switched or restarted things."""
    srv.post("/api/sim/resume")
    srv.post("/api/sim/switching", {"kind": "manual"})
    srv.post("/api/sim/mode", {"mode": "evaluation"})


def run(cfg: AttackConfig, out_dir: Path | None = None) -> dict:
    data = Path(tempfile.mkdtemp(prefix="col-bench-attack-", dir=out_dir))
    srv, token = start_server(cfg, data)
    monitor = Monitor(srv).start()
    ws_url = f"{srv.url.replace('http', 'ws')}/ws/control?token={token}"
    phases = {"baseline": lambda: (time.sleep(cfg.seconds), {"cases": 0})[1],
              "openapi": lambda: attack_openapi(srv, token, cfg.examples),
              "websocket": lambda: attack_websocket(ws_url, cfg.seed),
              "bodies": lambda: attack_bodies(srv, cfg.bodies, cfg.body_mb, cfg.seconds),
              "labels": lambda: attack_labels(srv, token, cfg.label_ids, cfg.label_repeats, cfg.seconds),
              "flood": lambda: attack_flood(srv, token, cfg.connections, cfg.flood_rate, cfg.seconds)}
    result: dict = {"config": asdict(cfg), "data_dir": str(data), "phases": {}}
    try:
        for name, attack in phases.items():
            t0 = time.monotonic()
            out = attack()
            t1 = time.monotonic()
            if name == "openapi":
                _restore(srv)
            out.update(seconds=t1 - t0, sim=monitor.window(t0, t1), load_avg_1min=os.getloadavg()[0])
            result["phases"][name] = out
            time.sleep(1.0)
        result["server_alive"] = srv.proc.poll() is None
        result["tracebacks_in_log"] = srv.log.read_text(errors="replace").count("Traceback")
    finally:
        monitor.stop()
        srv.stop()
    return result


# ----------------------------------------------------------------------------- the report


def _f(v, fmt: str = ".1f") -> str:
    return "-" if v is None else format(v, fmt)


def failures_of(result: dict) -> list[str]:
    """What missed a goal (an empty list: every goal met)."""
    out = []
    for name, p in result["phases"].items():
        sim = p["sim"]
        if p.get("5xx"):
            out.append(f"{name}: {p['5xx']} answers 5xx")
        if p.get("failures"):
            out.append(f"{name}: {p['failures']} frames not answered as documented")
        if name == "labels" and (p["stored_twice_or_more"] or p["missing"]):
            out.append(f"labels: {p['stored_twice_or_more']} stored twice, {p['missing']} missing")
        if sim.get("ticks_per_s") is not None and sim["ticks_per_s"] < GOAL_TICKS_PER_S:
            out.append(f"{name}: {sim['ticks_per_s']:.2f} ticks/s")
        if sim.get("overruns"):
            out.append(f"{name}: {sim['overruns']} overruns")
        if sim.get("peak_rss_mb", 0) >= GOAL_RSS_MB:
            out.append(f"{name}: peak RSS {sim['peak_rss_mb']:.0f} MB")
        if (sim.get("max_uncommitted_s") or 0) > FLUSH_S + FLUSH_SLACK_S:
            out.append(f"{name}: {sim['max_uncommitted_s']:.1f} s of flight uncommitted")
        if sim.get("dropped_writes"):
            out.append(f"{name}: {sim['dropped_writes']} dropped writes")
    if not result["server_alive"]:
        out.append("the server died")
    return out


def report(result: dict, command: str) -> str:
    lines = [f"`{command}`", "",
             "| attack | cases | 5xx / failures | ticks/s | overruns | peak RSS MB | longest uncommitted s | "
             "store queue max | dropped writes | load (1 min) |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, p in result["phases"].items():
        sim = p["sim"]
        bad = p.get("5xx", p.get("failures", 0))
        lines.append(f"| {name} | {p['cases']} | {bad} | {_f(sim.get('ticks_per_s'), '.2f')} | {sim.get('overruns', '-')} "
                     f"| {_f(sim.get('peak_rss_mb'), '.0f')} | {_f(sim.get('max_uncommitted_s'), '.2f')} "
                     f"| {sim.get('max_store_queue', '-')} | {sim.get('dropped_writes', '-')} | {p['load_avg_1min']:.1f} |")  # fmt: skip
    ph = result["phases"]
    lines += ["", f"openapi: statuses {ph['openapi']['status']}; failed checks {ph['openapi']['check_failures']}",
              f"websocket: {ph['websocket']['outcomes']}; failed {ph['websocket']['failed']}",
              f"bodies: {ph['bodies']['status']}",
              f"labels: {ph['labels']['labels']} labels sent {ph['labels']['cases']} times ({ph['labels']['status']}): "
              f"{ph['labels']['stored_once']} stored once, {ph['labels']['stored_twice_or_more']} more than once, "
              f"{ph['labels']['missing']} missing",
              f"flood: {ph['flood']['sent_per_s']:.0f} messages/s sent, {ph['flood']['accepted_per_s']:.0f}/s taken; "
              f"closes {ph['flood']['closed']}, refused handshakes {ph['flood']['refused']}",
              f"server alive at the end: {result['server_alive']}; tracebacks in its log: {result['tracebacks_in_log']}"]  # fmt: skip
    missed = failures_of(result)
    lines.append("goals met" if not missed else "goals missed: " + "; ".join(missed))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``col bench attack ARGS``: exit status 1 when a 5xx, a crash or a wrong answer was met."""
    import argparse

    from col_core.bench.runner import command_line

    d = AttackConfig()
    p = argparse.ArgumentParser(prog="col bench attack", description=__doc__.splitlines()[0])
    p.add_argument("--examples", type=int, default=d.examples, help="schemathesis cases per operation and mode")
    p.add_argument("--seconds", type=float, default=d.seconds, help="length of the bodies, labels, flood phases")
    p.add_argument("--bodies", type=int, default=d.bodies, help="concurrent large-body clients")
    p.add_argument("--body-mb", type=float, default=d.body_mb)
    p.add_argument("--label-ids", type=int, default=d.label_ids)
    p.add_argument("--label-repeats", type=int, default=d.label_repeats)
    p.add_argument("--connections", type=int, default=d.connections, help="flooding websocket connections")
    p.add_argument("--flood-rate", type=float, default=d.flood_rate, help="messages/s of each")
    p.add_argument("--no-worker", action="store_true")
    p.add_argument("--no-viewer", action="store_true")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    a = p.parse_args(argv)
    cfg = AttackConfig(examples=a.examples, seconds=a.seconds, bodies=a.bodies, body_mb=a.body_mb,
                       label_ids=a.label_ids, label_repeats=a.label_repeats, connections=a.connections,
                       flood_rate=a.flood_rate, worker=not a.no_worker, viewer=not a.no_viewer, seed=a.seed)  # fmt: skip
    result = run(cfg)
    print(report(result, command_line("attack", argv)), flush=True)
    if a.json is not None:
        a.json.write_text(json.dumps(result, indent=1, default=str))
    hard = [m for m in failures_of(result) if "5xx" in m or "not answered" in m or "died" in m or "stored" in m]
    return 1 if hard else 0
