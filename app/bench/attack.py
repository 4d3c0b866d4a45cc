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

Phases 1-2 are ``attack_fuzz.py``'s, 3-5 ``attack_load.py``'s; this module runs them, watches the
server and reports.

Beside each phase a monitor samples, every 0.25 s: the sim's ticks and overruns (``/api/stats``;
ticks/s over the time it was neither paused nor waiting for a person), the server's resident
memory, and the longest span of flight not yet committed (now minus the wall time of the newest
step in the store, while the sim records; the recorder commits at least every 2 s). Goals (issue
15): 0 5xx, >= 10.4 ticks/s and 0 overruns, peak RSS < 1 GB, uncommitted <= the 2-s flush.
"""

from __future__ import annotations

import itertools
import json
import os
import sqlite3
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from typing import Annotated
from pathlib import Path

from app.bench.attack_fuzz import attack_openapi, attack_websocket
from app.bench.attack_load import FLUSH_S, attack_bodies, attack_flood, attack_labels
from app.bench.serverproc import Server
from col_core.cli import Opt, every, flat, parse
from col_core.envs.quadrotor.landing import CONTROL_HZ

GOAL_TICKS_PER_S = 10.4
GOAL_RSS_MB = 1024.0
FLUSH_SLACK_S = 1.0 / CONTROL_HZ + 0.25
"""The flush is checked once a control step (it comes 2.0-2.1 s after the last), and the monitor
samples every 0.25 s: a longer span than flush + this is a stall of the recorder."""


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
    """Messages a second of each flooding connection."""
    worker: bool = True
    """Run the training worker (as ``col serve`` does): its CPU is part of the load."""
    viewer: bool = True
    """Run the 3D view (as ``col serve`` does)."""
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


# ----------------------------------------------------------------------------- the run


def start_server(cfg: AttackConfig, data: Path) -> tuple[Server, str]:
    """A real ``col serve`` with sign-in on and a trainer; its token."""
    from app.store import Store, default_url

    with Store(default_url(data)) as store:
        token = store.create_user(name="attack-trainer", role="trainer")[1]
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


@dataclass(frozen=True)
class AttackBench:
    """The security review's attacks on a real server, for a fixed budget."""

    attack: Annotated[AttackConfig, flat] = AttackConfig()
    json: str | None = None
    """Also write the result here."""


def options(argv: list[str] | None = None) -> AttackBench:
    """``col bench attack``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(AttackBench, argv, prog="col bench attack", description=__doc__.splitlines()[0],
                 shown={AttackBench: every(AttackBench, json=Opt(metavar="FILE"))})


def main(argv: list[str] | None = None) -> int:
    """``col bench attack ARGS``: exit status 1 when a 5xx, a crash or a wrong answer was met."""
    from col_core.bench.runner import command_line

    a = options(argv)
    result = run(a.attack)
    print(report(result, command_line("attack", argv)), flush=True)
    if a.json is not None:
        Path(a.json).write_text(json.dumps(result, indent=1, default=str))
    hard = [m for m in failures_of(result) if "5xx" in m or "not answered" in m or "died" in m or "stored" in m]
    return 1 if hard else 0
