"""``col bench label``: many remote labelers at once while the trainer flies, on a real server.

A real ``col serve`` with auth on (SQLite store, no viewer; the training worker unless
``--no-worker``) and recorded episodes in its store. The trainer flies from a loopback websocket
client (30 Hz gamepad samples in Intervention mode, the take-over held 3 s out of every 5), while
``--labelers`` scripted labelers, each a thread with its own token, loop: read the queue, fetch a
replay, label a random range of it, and send that POST twice with the same ``client_id`` (the
retry after a lost answer that the page makes), then wait ``--think-s``.

Each phase runs on a fresh server over the same store. Reported: labels sent and stored (they must be equal, and no label stored twice, although every
POST went twice), the repeats' answers (200 with the first id), request latencies (label POST,
replay GET, queue GET: median, p99), and the sim's loop jitter (p99, median) and overruns from
``/api/stats``, beside a baseline phase of the same length with the trainer flying alone.
"""

from __future__ import annotations

import json
import random
import shlex
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.bench.serverproc import Server


@dataclass(frozen=True)
class LabelBenchConfig:
    seconds: float = 30.0
    """Length of each phase (baseline, then labeling)."""
    labelers: int = 20
    """Scripted labelers at once, each with its own labeler token."""
    think_s: float = 0.5
    """Pause of each labeler between two labels (a person watches for ~10 s: this is a stress test)."""
    episodes: int = 12
    """Episodes recorded (scripted pilot) into the store before the server starts."""
    worker: bool = True
    """Serve with the training worker (``--no-worker``: without)."""
    baseline: bool = True
    """First a phase with the trainer flying alone (``--no-baseline``: skip it)."""

    def __post_init__(self) -> None:
        if self.seconds <= 0 or self.labelers < 1 or self.think_s < 0 or self.episodes < 1:
            raise ValueError("seconds > 0, labelers >= 1, think_s >= 0 and episodes >= 1 required")


# ----------------------------------------------------------------------------- the server


class _Client:
    """JSON over HTTP with one bearer token."""

    def __init__(self, url: str, token: str):
        self.url, self.headers = url, {"Authorization": f"Bearer {token}"}

    def request(self, method: str, path: str, body: dict | None = None) -> tuple[int, object]:
        data = None if body is None else json.dumps(body).encode()
        headers = self.headers | ({"Content-Type": "application/json"} if data else {})
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"null")


def _record(db_url: str, n_episodes: int, n_labelers: int) -> tuple[str, list[str], list[int]]:
    """Users (a trainer, the labelers) and ``n_episodes`` scripted landings; (trainer token, labeler tokens, ids)."""
    from app.store import StepRecord, Store
    from col_core.envs.quadrotor.landing import QuadrotorLandingEnv
    from col_core.pilots import QuadrotorPilot

    with Store(db_url) as store:
        trainer = store.create_user(name="bench-trainer", role="trainer")[1]
        labelers = [store.create_user(name=f"bench-labeler-{i}", role="labeler")[1] for i in range(n_labelers)]
        run = store.create_run(name="recorded", env_id="col/QuadrotorLanding-v0", config={})
        env, pilot, ids = QuadrotorLandingEnv(), QuadrotorPilot(), []
        for i in range(n_episodes):
            obs, _ = env.reset(seed=i)
            pilot.reset()
            ep = store.start_episode(run_id=run, index=i, mode="autonomous", seed=i, model_hash="bench")
            steps, info, done = [], {}, False
            while not done:
                action = pilot.act(obs)
                nxt, reward, term, trunc, info = env.step(action)
                steps.append(StepRecord(len(steps), time.time(), obs, action, action, "agent", float(reward), term,
                                        trunc, False, np.zeros(1), None))  # fmt: skip
                obs, done = nxt, term or trunc
            store.add_steps(episode_id=ep, steps=steps)
            store.end_episode(episode_id=ep, outcome="landed" if info["success"] else "missed", success=info["success"],
                              ret=sum(s.reward for s in steps), n_steps=len(steps), human_steps=0, interventions=0)
            ids.append(ep)
    return trainer, labelers, ids


# ----------------------------------------------------------------------------- the people


def _fly(url: str, token: str, stop: threading.Event, hold=(3.0, 5.0)) -> int:
    """The trainer: gamepad samples at 30 Hz over the websocket until ``stop``; returns frames sent."""
    from websockets.sync.client import connect

    sent = 0
    ws_url = url.replace("http", "ws") + "/ws/control"
    with connect(ws_url, additional_headers={"Authorization": f"Bearer {token}"}, max_size=1 << 20) as ws:
        t0 = next_send = time.monotonic()
        while not stop.is_set():
            takeover = ((time.monotonic() - t0) % hold[1]) < hold[0]
            ws.send(json.dumps({"type": "input", "seq": sent, "axes": [0.2 * ((sent // 30) % 2 * 2 - 1), 0.1, 0.0, -0.3],
                                "takeover": takeover, "source": "gamepad", "age_ms": 0}))  # fmt: skip
            sent += 1
            next_send += 1 / 30
            while (left := next_send - time.monotonic()) > 0:  # drain the state messages meanwhile
                try:
                    ws.recv(timeout=left)
                except TimeoutError:
                    break
    return sent


@dataclass
class _Tally:
    post_ms: list[float] = field(default_factory=list)
    replay_ms: list[float] = field(default_factory=list)
    queue_ms: list[float] = field(default_factory=list)
    sent: dict[tuple[int, str], tuple[int, int]] = field(default_factory=dict)
    """(labeler, client_id) -> (label id of the first POST, of the repeat)."""
    repeat_status: list[int] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)


def _timed(client: _Client, out: list[float], method: str, path: str, body=None):
    t0 = time.perf_counter()
    status, data = client.request(method, path, body)
    out.append(1000 * (time.perf_counter() - t0))
    return status, data


def _label(k: int, client: _Client, episodes: list[int], cfg: LabelBenchConfig, stop: threading.Event,
           tally: _Tally) -> None:  # fmt: skip
    """One scripted labeler: queue -> replay -> a random range -> POST twice (same key) -> think."""
    rng = random.Random(k)
    n = 0
    while not stop.is_set():
        try:
            status, queue = _timed(client, tally.queue_ms, "GET", "/api/label/queue?limit=5")
            ep = rng.choice(queue)["id"] if status == 200 and queue else rng.choice(episodes)
            status, rep = _timed(client, tally.replay_ms, "GET", f"/api/episodes/{ep}/replay")
            if status != 200:
                raise RuntimeError(f"replay {ep}: {status} {rep}")
            a = rng.randrange(rep["n_steps"])
            body = {"label": rng.choice(("good", "bad")), "t_start": a, "t_end": rng.randrange(a, rep["n_steps"]),
                    "client_id": f"bench-{k}-{n}"}  # fmt: skip
            first = _timed(client, tally.post_ms, "POST", f"/api/episodes/{ep}/labels", body)
            repeat = _timed(client, tally.post_ms, "POST", f"/api/episodes/{ep}/labels", body)
            if first[0] not in (200, 201) or repeat[0] not in (200, 201):
                raise RuntimeError(f"label POSTs answered {first[0]} {first[1]}, {repeat[0]} {repeat[1]}")
            with tally.lock:
                tally.sent[(k, body["client_id"])] = (first[1]["id"], repeat[1]["id"])
                tally.repeat_status.append(repeat[0])
            n += 1
        except (OSError, RuntimeError, KeyError, TypeError) as e:
            with tally.lock:
                tally.failures.append(f"labeler {k}: {e!r}")
        stop.wait(cfg.think_s)


# ----------------------------------------------------------------------------- phases


def _phase(srv: Server, trainer: str, cfg: LabelBenchConfig, labelers: list[str] | None,
           episodes: list[int]) -> dict:  # fmt: skip
    before = srv.client.request("GET", "/api/stats")[1]
    stop, tally, sent = threading.Event(), _Tally(), []
    pilot = threading.Thread(target=lambda: sent.append(_fly(srv.url, trainer, stop)), name="bench-pilot")
    people = [threading.Thread(target=_label, args=(k, _Client(srv.url, tok), episodes, cfg, stop, tally),
                               name=f"bench-labeler-{k}") for k, tok in enumerate(labelers or [])]  # fmt: skip
    t0 = time.time()
    for t in [pilot, *people]:
        t.start()
    time.sleep(cfg.seconds)
    stop.set()
    for t in [pilot, *people]:
        t.join(60)
    wall = time.time() - t0
    st = srv.client.request("GET", "/api/stats")[1]
    out = {
        "input_sent_hz": (sent[0] if sent else 0) / wall,
        "jitter_median_ms": _ms(st["jitter_median_s"]), "jitter_p99_ms": _ms(st["jitter_p99_s"]),
        "overruns": st["overruns"] - before["overruns"], "steps_per_s": (st["ticks"] - before["ticks"]) / wall,
        "store_errors": st["store_errors"],
    }  # fmt: skip
    if labelers:
        out |= _tally(tally, wall)
    return out


def _tally(t: _Tally, wall: float) -> dict:
    q = lambda v, p: float(np.percentile(v, p)) if v else None
    return {
        "labels_sent": len(t.sent), "labels_per_s": len(t.sent) / wall, "posts": len(t.post_ms),
        "repeats_same_id": sum(a == b for a, b in t.sent.values()),
        "repeats_status_200": sum(s == 200 for s in t.repeat_status),
        "post_p50_ms": q(t.post_ms, 50), "post_p99_ms": q(t.post_ms, 99),
        "replay_p50_ms": q(t.replay_ms, 50), "replay_p99_ms": q(t.replay_ms, 99),
        "queue_p50_ms": q(t.queue_ms, 50), "queue_p99_ms": q(t.queue_ms, 99),
        "failures": t.failures[:20], "n_failures": len(t.failures),
        "_sent_keys": sorted(t.sent), "_sent_ids": sorted(a for a, _ in t.sent.values()),
    }  # fmt: skip


def _stored(db_url: str) -> tuple[int, int, set[tuple[int, str]]]:
    """(rows, distinct (user, client_id), {(labeler index, client_id)}) of the bench's replay labels."""
    from sqlalchemy import create_engine, text

    engine = create_engine(db_url)
    with engine.connect() as conn:
        rows = conn.execute(text("SELECT u.name, l.client_id FROM labels l JOIN users u ON u.id = l.user_id "
                                 "WHERE l.source = 'replay' AND l.client_id LIKE 'bench-%'")).all()  # fmt: skip
    engine.dispose()
    keys = {(int(name.rsplit("-", 1)[1]), cid) for name, cid in rows}
    return len(rows), len(set(rows)), keys


def run(cfg: LabelBenchConfig, out_dir: Path | None = None) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="col-bench-label-", dir=out_dir))
    db = f"sqlite:///{tmp / 'col.db'}"
    trainer, labelers, episodes = _record(db, cfg.episodes, cfg.labelers)
    extra = () if cfg.worker else ("--no-worker",)
    result: dict = {"config": cfg.__dict__, "data_dir": str(tmp), "episodes": len(episodes)}
    # One server per phase: /api/stats' jitter covers the last 4000 steps, which would mix the phases.
    for name, people in [("baseline", None)] * cfg.baseline + [("labeling", labelers)]:
        srv = Server(tmp, "--auth", "on", "--no-viewer", "--new-run", "--mode", "intervention", *extra,
                     token=trainer).start(90)
        srv.client = _Client(srv.url, trainer)
        try:
            result[name] = _phase(srv, trainer, cfg, people, episodes)
        finally:
            srv.stop()
    lab = result["labeling"]
    rows, distinct, keys = _stored(db)
    sent = set(lab.pop("_sent_keys"))
    ids = lab.pop("_sent_ids")
    lab |= {"labels_stored": rows, "stored_distinct": distinct, "lost": len(sent - keys),
            "duplicated": rows - distinct, "unexpected": len(keys - sent), "distinct_ids": len(set(ids))}  # fmt: skip
    return result


def _ms(v):
    return None if v is None else 1000.0 * v


def _f(v, spec=".1f") -> str:
    return "n/a" if v is None else format(v, spec)


def report(r: dict, cmd: str) -> str:
    c, lab = r["config"], r["labeling"]
    lines = [f"$ {cmd}", (f"{c['labelers']} labelers (think {c['think_s']:g} s), {c['seconds']:g} s, "
                          f"{r['episodes']} recorded episodes, worker {'on' if c['worker'] else 'off'}, auth on:")]
    ok = lab["labels_sent"] == lab["labels_stored"] and not lab["duplicated"] and not lab["lost"]
    lines.append(f"  labels sent {lab['labels_sent']} ({lab['labels_per_s']:.1f}/s, each POST sent twice: "
                 f"{lab['posts']} POSTs), stored {lab['labels_stored']}, lost {lab['lost']}, duplicated "
                 f"{lab['duplicated']} -> {'OK' if ok else 'MISMATCH'}; repeats answered 200 with the first id: "
                 f"{lab['repeats_same_id']}/{lab['labels_sent']}; failures {lab['n_failures']}")  # fmt: skip
    lines.append(f"  latency: label POST p50 {_f(lab['post_p50_ms'])} ms, p99 {_f(lab['post_p99_ms'])} ms; replay GET "
                 f"p50 {_f(lab['replay_p50_ms'])} ms, p99 {_f(lab['replay_p99_ms'])} ms; queue GET p50 "
                 f"{_f(lab['queue_p50_ms'])} ms, p99 {_f(lab['queue_p99_ms'])} ms")  # fmt: skip
    for name in ("baseline", "labeling"):
        if name in r:
            p = r[name]
            lines.append(f"  sim, {'trainer alone' if name == 'baseline' else 'with the labelers'}: jitter p99 "
                         f"{_f(p['jitter_p99_ms'], '.2f')} ms (median {_f(p['jitter_median_ms'], '.2f')}), overruns "
                         f"{p['overruns']}, {p['steps_per_s']:.2f} steps/s, input sent {p['input_sent_hz']:.1f} Hz")  # fmt: skip
    for f in lab["failures"][:5]:
        lines.append(f"  failure: {f}")
    return "\n".join(lines)


def options(argv: list[str] | None = None) -> LabelBenchConfig:
    """``col bench label``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    from col_core.cli import parse

    return parse(LabelBenchConfig, argv, prog="col bench label", description=__doc__.splitlines()[0])


def main(argv: list[str] | None = None) -> int:
    """``col bench label ARGS``: exit status 1 when a label was lost or stored twice."""
    cfg = options(argv)
    r = run(cfg)
    print(report(r, "col " + shlex.join(sys.argv[1:])), flush=True)
    out = Path("data/bench")
    out.mkdir(parents=True, exist_ok=True)
    (out / time.strftime("label-%Y%m%d-%H%M%S.json")).write_text(json.dumps(r, indent=1))
    lab = r["labeling"]
    return 0 if lab["labels_sent"] == lab["labels_stored"] and not lab["duplicated"] and not lab["lost"] else 1
