"""The FastAPI app: factory, lifespan and the thin HTTP and websocket routes.

``create_app(settings)`` wires the parts together in its lifespan: the store (migrated, open
episodes of a crashed server marked interrupted), the viser viewer on its own port, the sim
loop thread, and the supervised training worker. Routes only translate HTTP to calls on those
objects; all rules live in ``control.py``, ``sim.py``, ``store/`` and ``worker.py``. Who may call
what is ``auth.py``'s: every route names the least role it needs (viewer, labeler, trainer).
"""

from __future__ import annotations

import asyncio
import json
import logging
import tempfile
import time
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from fastapi import FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, StreamingResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel

from app import auth
from app.auth import PageViewer, Trainer, require
from app.control import FLOOD_LIMIT, ControlState, FloodGuard, InputError, parse_client_id, parse_message
from app.routes import labels as label_routes
from app.sim import MODES, SimConfig, SimLoop
from app.store import Store, default_url
from col_core import vocab
from col_core.learn.history import DEFAULT_HISTORY

log = logging.getLogger("col.server")

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "frontend_assets"
STATE_HZ = 10.0


@dataclass
class Settings:
    db: str = ""
    """SQLAlchemy URL; empty = SQLite file ``<data_dir>/col.db``."""
    data_dir: Path = ROOT / "data"
    host: str = "127.0.0.1"
    viser_port: int = 8080
    viewer: bool = True
    worker: bool = True
    new_run: bool = False
    run_name: str | None = None
    gusts: bool = True
    history: int = DEFAULT_HISTORY
    """Observation history k of the policies a new run trains and flies (``col_core.learn.history``);
    a resumed run keeps the k it was created with."""
    seed: int = 0
    mode: str = "demonstration"
    switching: str = "manual"
    budget: tuple[int, int, int] | None = None
    """Episodes of demonstration, intervention and evaluation before the budget switching function
    moves on (None: its defaults)."""
    pace: float = 1.0
    """Wall-clock speed-up of the sim (benchmarks only; 1 = real time)."""
    worker_args: tuple[str, ...] = ()
    """Extra command-line arguments of the training worker (``python -m app.worker --help``)."""
    auth: str = "auto"
    """Sign-in: "on" (tokens), "off" (one local trainer; loopback hosts only) or "auto" (on unless
    ``host`` is loopback); resolved to "on" or "off" at construction."""

    def __post_init__(self) -> None:
        self.auth = auth.resolve_mode(self.auth, self.host)

    def db_url(self) -> str:
        return self.db or default_url(self.data_dir)


# the request models' choices are the vocabularies' values (``col_core.vocab``)
class ModeBody(BaseModel):
    mode: Literal[vocab.values(vocab.Modality)]


class LabelBody(BaseModel):
    label: Literal[vocab.values(vocab.Label)]
    client_id: str


class SwitchingBody(BaseModel):
    kind: Literal[vocab.values(vocab.Switching)]


class NewRunBody(BaseModel):
    name: str | None = None


class Services:
    """What the lifespan starts; the routes reach it through ``app.state.col``."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.store = Store(settings.db_url())
        self.interrupted = self.store.mark_interrupted()
        if self.interrupted:
            log.warning("marked %d episode(s) of an earlier server interrupted", self.interrupted)
        if settings.auth == "on" and not any(u["revoked_at"] is None for u in self.store.users()):
            log.warning("auth is on and the store has no active user: add one with `col users add NAME --role trainer`")
        self.control = ControlState()
        self.viewer = None
        if settings.viewer:
            import mujoco  # noqa: F401  (the viewer builds from the env's model)

            from app.viewer import Viewer

            from col_core.envs.quadrotor.landing import QuadrotorLandingEnv

            self.viewer = Viewer(QuadrotorLandingEnv(gusts=False).model, host=settings.host,
                                 port=settings.viser_port)
            self.viewer.start()
        self.supervisor = None
        self._beat_read: tuple[float, str | None] = (-1e9, None)
        self.sim = SimLoop(self.store, self.control,
                           SimConfig(gusts=settings.gusts, seed=settings.seed, mode=settings.mode, history=settings.history,
                                     switching=settings.switching, pace=settings.pace,
                                     switching_params=_switching_params(settings)),
                           viewer=self.viewer, on_new_run=self._on_new_run)
        run_id = None
        if not settings.new_run:
            runs = [r for r in self.store.list_runs() if r["env_id"] == "col/QuadrotorLanding-v0"]
            run_id = max((r["id"] for r in runs), default=None)
        self.sim.start(run_id=run_id, run_name=settings.run_name)
        if settings.worker:
            from app.worker import WorkerSupervisor

            self.supervisor = WorkerSupervisor(settings.db_url(), self.sim.run_id, self.ckpt_dir(self.sim.run_id),
                                               extra_args=self._worker_args())
            self.supervisor.start()

    def _worker_args(self) -> tuple[str, ...]:
        advantage = ("--advantage",) if self.settings.switching == "advantage" else ()
        return (*self.settings.worker_args, *advantage)

    def ckpt_dir(self, run_id: int) -> Path:
        return Path(self.settings.data_dir) / "checkpoints" / f"run-{run_id}"

    def _on_new_run(self, run_id: int) -> None:
        if self.supervisor is not None:
            self.supervisor.switch_run(run_id, self.ckpt_dir(run_id))

    def state(self) -> dict:
        s = self.sim.state()
        sup = self.supervisor
        s["worker"] = {"alive": bool(sup and sup.alive), "restarts": sup.restarts if sup else 0,
                       "enabled": sup is not None, "pid": sup.pid if sup else None,
                       "status": self._worker_status()}
        return s

    def _worker_status(self) -> str | None:
        """The worker's own word on what it does (its heartbeat file; re-read at most twice a second):
        "idle", "training" (BC), "actor-critic: pre-training", "actor-critic: training", ..."""
        now = time.monotonic()
        if now - self._beat_read[0] >= 0.5 and self.supervisor is not None:
            try:
                beat = json.loads((self.supervisor.ckpt_dir / "worker.json").read_text())
                status = beat.get("status") if beat.get("run_id") == self.sim.run_id else None
            except (OSError, ValueError, AttributeError):
                status = None
            self._beat_read = (now, status if isinstance(status, str) else None)
        return self._beat_read[1]

    def close(self) -> None:
        if self.supervisor is not None:
            self.supervisor.stop()
        self.sim.stop()
        if self.viewer is not None:
            self.viewer.stop()
        self.store.close()


def _switching_params(settings: Settings) -> dict:
    if settings.switching != vocab.Switching.BUDGET.value or settings.budget is None:
        return {}
    d, i, e = settings.budget
    return {"demonstration_episodes": d, "intervention_episodes": i, "evaluation_episodes": e}


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        auth.install_log_redaction()
        services = await asyncio.to_thread(Services, settings)
        app.state.col = services
        try:
            yield
        finally:
            await asyncio.to_thread(services.close)

    app = FastAPI(title="col — the Cycle-of-Learning trainer", version="0.1.0", lifespan=lifespan)
    # The browser code under /static is public (the sign-in page needs none of it); data is not.
    if ASSETS.is_dir():
        app.mount("/static", StaticFiles(directory=ASSETS), name="static")

    def svc() -> Services:
        return app.state.col

    app.state.auth = auth.Authenticator(settings.auth, lambda token: svc().store.user_for_token(token))
    app.include_router(auth.router)
    app.include_router(label_routes.router)  # /label, its queue, replays and labels (labeler role)
    viewer, trainer = [require("viewer")], [require("trainer")]  # the least role of each route

    # ------------------------------------------------------------------ pages (the sign-in form without a user)
    @app.get("/", response_class=FileResponse, summary="The trainer page")
    def index(request: Request, user: PageViewer):
        return auth.page_response(request, user, ASSETS / "index.html")

    @app.get("/dashboard", response_class=FileResponse, summary="The training dashboard")
    def dashboard(request: Request, user: PageViewer):
        return auth.page_response(request, user, ASSETS / "dashboard.html")

    # ------------------------------------------------------------------ sim
    @app.get("/api/config", summary="What the page needs to connect", dependencies=viewer)
    def config() -> dict:
        s = svc()
        return {"viser_port": s.viewer.port if s.viewer else None, "control_hz": s.sim.config.control_hz,
                "input_hz": 30, "deadman_ms": int(s.control.deadman_s * 1000),
                "modes": [m.value for m in MODES], "switching": list(vocab.values(vocab.Switching)),
                "history": s.sim.run_history.k, "vocabularies": vocab.vocabularies()}

    @app.get("/api/state", summary="The HUD state (as the websocket's state message)", dependencies=viewer)
    def state() -> dict:
        return svc().state()

    @app.get("/api/stats", summary="Loop timing, latencies and process memory", dependencies=viewer)
    def stats() -> dict:
        s = svc()
        out = s.sim.stats()
        out["interrupted_at_start"] = s.interrupted
        out["input_messages"] = s.control.messages
        out["input_refused"] = s.control.refused
        if s.viewer is not None:
            out["viewer"] = s.viewer.stats()
        return out

    def _cmd(name: str, value=None) -> dict:
        s = svc()
        try:
            s.sim.command(name, value)
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        return s.state()

    @app.post("/api/sim/pause", summary="Pause the simulation (the episode stays open)", dependencies=trainer)
    def pause() -> dict:
        return _cmd("pause")

    @app.post("/api/sim/resume", summary="Resume the simulation", dependencies=trainer)
    def resume() -> dict:
        return _cmd("resume")

    @app.post("/api/sim/reset", summary="End the episode (aborted) and start a new one", dependencies=trainer)
    def reset() -> dict:
        return _cmd("reset")

    @app.post("/api/sim/new-run", summary="Start a new run (new policy from scratch)", dependencies=trainer)
    def new_run(body: NewRunBody | None = None) -> dict:
        return _cmd("new_run", body.name if body else None)

    @app.post("/api/sim/mode", summary="Switch the modality by hand (restarts the episode)", dependencies=trainer)
    def mode(body: ModeBody) -> dict:
        return _cmd("mode", body.mode)

    @app.post("/api/sim/switching", summary="Choose the switching function", dependencies=trainer)
    def switching(body: SwitchingBody) -> dict:
        return _cmd("switching", body.kind)

    @app.post("/api/sim/label", summary="A live good / bad judgement of the agent (Evaluation mode)")
    def label(body: LabelBody, user: Trainer) -> dict:
        try:
            parse_client_id(body.client_id)
        except InputError as exc:
            raise HTTPException(422, str(exc)) from None
        svc().sim.label(body.label, body.client_id, user.user_id)
        return {"ok": True, "client_id": body.client_id}

    # ------------------------------------------------------------------ runs (store)
    def _run_or_404(run_id: int) -> dict:
        run = svc().store.get_run(run_id)
        if run is None:
            raise HTTPException(404, f"no run {run_id}")
        return run

    @app.get("/api/runs", summary="All runs, with counts", dependencies=viewer)
    def runs() -> list[dict]:
        return svc().store.list_runs()

    @app.get("/api/runs/{run_id}", summary="One run", dependencies=viewer)
    def run(run_id: int) -> dict:
        return _run_or_404(run_id)

    @app.get("/api/runs/{run_id}/episodes", summary="A run's episodes", dependencies=viewer)
    def episodes(run_id: int) -> list[dict]:
        _run_or_404(run_id)
        return svc().store.episodes(run_id)

    @app.get("/api/runs/{run_id}/metrics", summary="A run's training metrics after an id", dependencies=viewer)
    def metrics(run_id: int, after: int = 0) -> list[dict]:
        _run_or_404(run_id)
        return svc().store.metrics(run_id, after_id=after)

    @app.get("/api/runs/{run_id}/switches", summary="A run's modality switches (stages), in order",
             dependencies=viewer)
    def switches(run_id: int) -> list[dict]:
        _run_or_404(run_id)
        return svc().store.switches(run_id)

    @app.get("/api/runs/{run_id}/checkpoints", summary="A run's policy versions", dependencies=viewer)
    def checkpoints(run_id: int) -> list[dict]:
        _run_or_404(run_id)
        return svc().store.checkpoints(run_id)

    @app.get("/api/runs/{run_id}/export.csv", summary="Every step of a run as CSV",
             response_class=StreamingResponse, dependencies=viewer)
    def export(run_id: int):
        _run_or_404(run_id)
        tmp = tempfile.SpooledTemporaryFile(max_size=8 << 20, mode="w+", newline="")
        svc().store.export_steps_csv(run_id, tmp)
        tmp.seek(0)

        def chunks():
            try:
                while block := tmp.read(1 << 16):
                    yield block
            finally:
                tmp.close()

        return StreamingResponse(chunks(), media_type="text/csv", headers={
            "Content-Disposition": f'attachment; filename="run-{run_id}.csv"'})

    # ------------------------------------------------------------------ the input websocket
    @app.websocket("/ws/control")
    async def control_ws(ws: WebSocket):
        user = await auth.websocket_user(ws, "trainer")
        if user is None:  # refused before the handshake completes
            return
        await ws.accept()
        s = svc()
        guard = FloodGuard()
        sender = asyncio.create_task(_send_state(ws, s))
        stream: StepStream | None = None
        try:
            while True:
                frame = await ws.receive()
                if frame["type"] == "websocket.disconnect":
                    break
                received = time.monotonic()
                if guard.hit(received):
                    await ws.send_text(json.dumps({"type": "error", "error":
                                                   f"more than {FLOOD_LIMIT} messages per second; closing"}))
                    await ws.close(code=1008)
                    break
                raw = frame.get("text") if frame.get("text") is not None else frame.get("bytes")
                try:
                    msg = parse_message(raw if raw is not None else "")
                except InputError as exc:
                    s.control.note_refused()
                    await ws.send_text(json.dumps({"type": "error", "error": str(exc)}))
                    continue
                if msg["type"] == "input":
                    s.control.submit(msg, received)
                elif msg["type"] == "subscribe":
                    if msg["steps"] and stream is None:
                        stream = StepStream(ws, s.sim, asyncio.get_running_loop())
                    elif not msg["steps"] and stream is not None:
                        stream.close()
                        stream = None
                elif msg["type"] == "label":
                    await asyncio.to_thread(s.sim.label, msg["label"], msg["client_id"], user.user_id)
                    await ws.send_text(json.dumps({"type": "label_ack", "client_id": msg["client_id"]}))
                else:
                    await ws.send_text(json.dumps({"type": "pong", "t": msg["t"], "server_time": time.time()}))
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            sender.cancel()
            if stream is not None:
                stream.close()

    return app


class StepStream:
    """Forwards the sim's step events (``SimLoop.add_listener``) to one websocket client.

    For clients that act on every state, not on the 10 Hz HUD state: the simulated people of
    ``app/bench_cycle.py``, or a researcher's own agent. The sim thread only puts each event on
    a bounded asyncio queue (``call_soon_threadsafe``); a task sends them. A client that falls
    behind by ``MAX_PENDING`` events loses the oldest, never the sim's time.
    """

    MAX_PENDING = 256

    def __init__(self, ws: WebSocket, sim: SimLoop, loop: asyncio.AbstractEventLoop):
        self.sim, self.loop = sim, loop
        self.queue: asyncio.Queue = asyncio.Queue()
        self.dropped = 0
        self.task = loop.create_task(self._send(ws))
        sim.add_listener(self._on_event)

    def _on_event(self, event: dict) -> None:  # the sim thread
        self.loop.call_soon_threadsafe(self._put, json.dumps(event))

    def _put(self, text: str) -> None:
        if self.queue.qsize() >= self.MAX_PENDING:
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(text)

    async def _send(self, ws: WebSocket) -> None:
        try:
            while True:
                await ws.send_text(await self.queue.get())
        except (asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            pass

    def close(self) -> None:
        self.sim.remove_listener(self._on_event)
        self.task.cancel()


async def _send_state(ws: WebSocket, s: Services) -> None:
    try:
        while True:
            await ws.send_text(json.dumps(s.state()))
            await asyncio.sleep(1.0 / STATE_HZ)
    except (asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
        pass
    except Exception:
        log.debug("state sender stopped", exc_info=True)
