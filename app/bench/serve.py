"""``col bench serve``: the trainer's timing and memory, measured on a real server.

Phase 1 (real time, ``--seconds``): a real ``col serve`` (viewer, worker, SQLite store) and a
loopback websocket client that sends gamepad samples at 30 Hz in Intervention mode, holding the
take-over for 3 s out of every 5, so the worker keeps training on fresh human data while the sim
flies. Reported: input-to-applied latency (server receive -> the control step that executes the
sample; median, p99), websocket round trip (ping/pong), control-loop jitter (step start minus its
deadline; median, p99), overruns, real-time factor, the new-samples -> new-policy latency, and the
viewer's push rate and skipped poses. Then, on the same server, ``flood_seconds`` of an input
flood (clients sending faster than the flood guard allows, each closed by it, the next
reconnecting): the sim's steps/s and overruns while it lasts (the tests only check that it steps).

Phase 2 (``--hour-seconds``): the same server flies at ``--pace`` times real time, so that an
hour of flying (37,800 control steps) goes by in a few minutes; resident memory (RSS) of the
server and the worker at the end, and the store's growth per hour of flying.
"""

from __future__ import annotations

import json
import shlex
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from app.bench.serverproc import Server
from app.control import FLOOD_LIMIT
from col_core.cli import parse
from col_core.envs.quadrotor.landing import CONTROL_HZ

FLOOD_SECONDS = 5.0


def _pilot(url: str, seconds: float, stop: threading.Event, rtts: list[float], hold=(3.0, 5.0)) -> int:
    from websockets.sync.client import connect

    sent = 0
    with connect(url.replace("http", "ws") + "/ws/control", max_size=1 << 20) as ws:
        t0 = time.time()
        next_ping = t0
        while not stop.is_set() and time.time() - t0 < seconds:
            t = time.time() - t0
            takeover = (t % hold[1]) < hold[0]
            ws.send(json.dumps({"type": "input", "seq": sent, "axes": [0.2 * ((sent // 30) % 2 * 2 - 1), 0.1, 0.0, -0.3],
                                "takeover": takeover, "source": "gamepad", "age_ms": 0}))
            sent += 1
            if time.time() >= next_ping:
                ws.send(json.dumps({"type": "ping", "t": time.time() * 1000}))
                next_ping += 1.0
            # drain what the server sent (state, pong)
            deadline = time.time() + 1 / 30
            while True:
                left = deadline - time.time()
                if left <= 0:
                    break
                try:
                    msg = json.loads(ws.recv(timeout=left))
                except TimeoutError:
                    break
                if msg.get("type") == "pong":
                    rtts.append(time.time() * 1000 - msg["t"])
    return sent


def _flood(url: str, seconds: float) -> int:
    """Clients that send twice ``FLOOD_LIMIT`` input messages at once for ``seconds``, one after the
    other; how many connections the server closed."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    msg = json.dumps({"type": "input", "seq": 0, "axes": [0.0, 0.0, 0.0, 0.0], "takeover": False,
                      "source": "gamepad", "age_ms": 0})
    closed, t_end = 0, time.time() + seconds
    while time.time() < t_end:
        try:
            with connect(url.replace("http", "ws") + "/ws/control") as ws:
                for _ in range(2 * FLOOD_LIMIT):
                    ws.send(msg)
                while True:  # what the server sent, up to its close
                    ws.recv(timeout=5)
        except ConnectionClosed:
            closed += 1
        except TimeoutError:  # not closed: the next client floods again
            pass
    return closed


def _rss_mb(pid: int | None) -> float | None:
    if not pid:
        return None
    import psutil

    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.Error:
        return None


def _db_size(data_dir: Path) -> int:
    return sum((data_dir / n).stat().st_size for n in ("col.db", "col.db-wal") if (data_dir / n).exists())


@dataclass(frozen=True)
class ServeBenchConfig:
    """The phases of ``col bench serve``."""

    seconds: float = 60.0
    """The real-time phase (latency, jitter, real-time factor; then the input flood)."""
    hour_seconds: float = 180.0
    """The accelerated phase that flies an hour at --pace for the memory figures (0: skip)."""
    pace: float = 20.0
    """Speed-up of the accelerated phase."""

    def __post_init__(self) -> None:
        if self.seconds <= 0 or self.hour_seconds < 0 or not 0 < self.pace <= 100:
            raise ValueError("seconds > 0, hour_seconds >= 0 and pace in (0, 100] required")


_D = ServeBenchConfig()


def run(seconds: float = _D.seconds, hour_seconds: float = _D.hour_seconds, pace: float = _D.pace, out_dir: Path | None = None,
        flood_seconds: float = FLOOD_SECONDS) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="col-bench-serve-", dir=out_dir))
    result: dict = {"seconds": seconds, "pace": pace, "data_dir": str(tmp)}
    # ---------------------------------------------------------------- phase 1: real time
    (tmp / "rt").mkdir()
    srv = Server(tmp / "rt", "--new-run", "--mode", "intervention").start(90)
    try:
        rtts: list[float] = []
        stop = threading.Event()
        before = srv.get("/api/stats")
        t0 = time.time()
        sent = _pilot(srv.url, seconds, stop, rtts)
        wall = time.time() - t0
        st = srv.get("/api/stats")
        state = srv.get("/api/state")
        result["realtime"] = {
            "input_sent_hz": sent / wall,
            "input_latency_median_ms": _ms(st["input_latency_median_s"]),
            "input_latency_p99_ms": _ms(st["input_latency_p99_s"]),
            "ws_rtt_median_ms": statistics.median(rtts) if rtts else None,
            "jitter_median_ms": _ms(st["jitter_median_s"]), "jitter_p99_ms": _ms(st["jitter_p99_s"]),
            "compute_median_ms": _ms(st["compute_median_s"]), "compute_p99_ms": _ms(st["compute_p99_s"]),
            "overruns": st["overruns"] - before["overruns"],
            "ticks_per_s": (st["ticks"] - before["ticks"]) / wall,
            "rtf": st["rtf"],
            "policy_version": state["policy_version"],
            "policy_latency_median_s": st["policy_latency_median_s"],
            "worker_alive": state["worker"]["alive"],
            "viewer_push_hz": (st.get("viewer") or {}).get("push_hz"),
            "viewer_frames_skipped": (st.get("viewer") or {}).get("frames_skipped"),
        }
        if flood_seconds > 0:
            before, t0 = st, time.time()
            closed = _flood(srv.url, flood_seconds)
            wall = time.time() - t0
            st = srv.get("/api/stats")
            result["flood"] = {"seconds": wall, "connections_closed": closed,
                               "ticks_per_s": (st["ticks"] - before["ticks"]) / wall,
                               "overruns": st["overruns"] - before["overruns"]}
    finally:
        srv.stop()
    # ---------------------------------------------------------------- phase 2: an hour of flying
    if hour_seconds > 0:
        (tmp / "hour").mkdir()
        srv = Server(tmp / "hour", "--new-run", "--mode", "autonomous", "--pace", str(pace)).start(90)
        try:
            size0, t0, ticks0 = _db_size(tmp / "hour"), time.time(), srv.get("/api/stats")["ticks"]
            stop = threading.Event()
            rtts = []
            _pilot(srv.url, hour_seconds, stop, rtts)
            st, state = srv.get("/api/stats"), srv.get("/api/state")
            flown_h = (st["ticks"] - ticks0) / CONTROL_HZ / 3600
            server_mb, worker_mb = _rss_mb(srv.proc.pid), _rss_mb(state["worker"]["pid"])
            result["hour"] = {
                "flown_hours": flown_h,
                "achieved_pace": (st["ticks"] - ticks0) / CONTROL_HZ / (time.time() - t0),
                "server_rss_mb": server_mb, "worker_rss_mb": worker_mb,
                "total_rss_mb": (server_mb or 0) + (worker_mb or 0),
                "store_mb_per_hour": (_db_size(tmp / "hour") - size0) / 2**20 / max(flown_h, 1e-9),
                "steps": st["ticks"] - ticks0,
            }
        finally:
            srv.stop()
    return result


def _ms(v):
    return None if v is None else 1000.0 * v


def report(r: dict, cmd: str) -> str:
    rt = r["realtime"]
    lines = [f"$ {cmd}", f"real time, {r['seconds']:.0f} s, worker training, viewer on:"]
    lines.append(f"  input sent {rt['input_sent_hz']:.1f} Hz; input->applied median {rt['input_latency_median_ms']:.1f} ms, "
                 f"p99 {rt['input_latency_p99_ms']:.1f} ms (one control period = {1000 / CONTROL_HZ:.1f} ms); "
                 f"websocket round trip median {rt['ws_rtt_median_ms']:.1f} ms")
    lines.append(f"  loop jitter median {rt['jitter_median_ms']:.2f} ms, p99 {rt['jitter_p99_ms']:.2f} ms; "
                 f"step compute median {rt['compute_median_ms']:.2f} ms, p99 {rt['compute_p99_ms']:.2f} ms; "
                 f"overruns {rt['overruns']}; {rt['ticks_per_s']:.2f} steps/s (rtf {rt['rtf']:.3f})")
    pl = rt["policy_latency_median_s"]
    lines.append(f"  policy version {rt['policy_version']}, samples committed -> agent flying them: median "
                 f"{'n/a' if pl is None else f'{pl:.2f} s'}; viewer pushes {rt['viewer_push_hz']} Hz, "
                 f"{rt['viewer_frames_skipped']} poses skipped")
    if "flood" in r:
        f = r["flood"]
        lines.append(f"  input flood, {f['seconds']:.0f} s ({f['connections_closed']} connections closed by the flood "
                     f"guard): {f['ticks_per_s']:.2f} steps/s, overruns {f['overruns']}")
    if "hour" in r:
        h = r["hour"]
        lines.append(f"an hour of flying at {r['pace']:g}x ({h['flown_hours']:.2f} h flown, achieved {h['achieved_pace']:.1f}x):")
        lines.append(f"  RSS server {h['server_rss_mb']:.0f} MB + worker {h['worker_rss_mb'] or 0:.0f} MB = "
                     f"{h['total_rss_mb']:.0f} MB (goal < 2048); store {h['store_mb_per_hour']:.1f} MB per hour of flying")
    return "\n".join(lines)


def options(argv: list[str] | None = None) -> ServeBenchConfig:
    """``col bench serve``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(ServeBenchConfig, argv, prog="col bench serve", description=__doc__.splitlines()[0])


def main(argv: list[str] | None = None) -> int:
    """``col bench serve ARGS``."""
    c = options(argv)
    r = run(c.seconds, c.hour_seconds, c.pace)
    print(report(r, "col " + shlex.join(sys.argv[1:])), flush=True)
    out = Path("data/bench")
    out.mkdir(parents=True, exist_ok=True)
    (out / time.strftime("serve-%Y%m%d-%H%M%S.json")).write_text(json.dumps(r, indent=1))
    return 0
