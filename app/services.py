"""The server's parts and their settings: ``Services`` is what the app's lifespan starts (the
store, migrated, with open episodes of a crashed server marked interrupted; the viser viewer on
its own loopback port, proxied at ``/view/``; the sim loop thread; the supervised training
worker), and what every route reaches through ``deps.ServicesDep``."""

from __future__ import annotations

import logging
import time
from collections import deque
from pathlib import Path

from app.control import ControlState, SharedFloodLimit
from app.settings import ROOT, Settings
from app.sim import SimConfig, SimLoop
from app.store import Store
from app.worker.status import Heartbeat
from col_core import vocab

log = logging.getLogger("col.server")

ASSETS = ROOT / "frontend_assets"


class LabelKeyTaken(ValueError):
    """A live label's ``client_id`` already names another of this user's labels."""


class Services:
    """What the lifespan starts; the routes reach it through ``app.state.col``."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.store = Store(settings.db_url())
        self.interrupted = self.store.mark_interrupted()
        if self.interrupted:
            log.warning("marked %d episode(s) of an earlier server interrupted", self.interrupted)
        if settings.auth == "on" and not any(u.revoked_at is None for u in self.store.users()):
            log.warning("auth is on and the store has no active user: add one with `col users add NAME --role trainer`")
        self.control = ControlState()
        self.flood = SharedFloodLimit()
        """The websocket's per-user (per-address with sign-in off) message limit, across connections."""
        self.view_relays: deque[float] = deque(maxlen=1024)
        """Wall times at which the ``/view/`` proxy passed a frame of viser's to a browser (the
        newest 1024, some 25 s; ``/api/stats`` reports the first after the viewer's traced pose)."""
        self.viewer = None
        if settings.viewer:
            import mujoco  # noqa: F401  (the viewer builds from the env's model)

            from app.viewer import Viewer

            from col_core.envs.quadrotor.landing import QuadrotorLandingEnv

            # on loopback whatever settings.host is: browsers reach it through /view/ (routes/view.py)
            self.viewer = Viewer(QuadrotorLandingEnv(gusts=False).model, port=settings.viser_port)
            self.viewer.start()
        self.supervisor = None
        self._beat_read: tuple[float, dict] = (-1e9, _NO_BEAT)
        self.sim = SimLoop(self.store, self.control,
                           SimConfig(gusts=settings.gusts, seed=settings.seed, mode=settings.mode, history=settings.history,
                                     switching=settings.switching, pace=settings.pace, request_rate=settings.request_rate,
                                     switching_params=_switching_params(settings)),
                           viewer=self.viewer, on_new_run=self._on_new_run)
        run_id = None
        if not settings.new_run:
            runs = [r for r in self.store.list_runs() if r.env_id == "col/QuadrotorLanding-v0"]
            run_id = max((r.id for r in runs), default=None)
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

    def live_label(self, label: str, client_id: str | None, user_id: int | None) -> None:
        """A live judgement to the sim, once: a resend of a live label already in the store is
        answered from the store (not stored again); a ``client_id`` this user already gave
        another label (a replay label) is refused with ``LabelKeyTaken`` instead of being
        acknowledged and then dropped by the store."""
        if client_id is not None:
            stored = self.store.label_by_key(user_id, client_id)
            if stored is not None:
                if stored.source == "live":
                    return
                raise LabelKeyTaken(f"client_id {client_id!r} already names your {stored.source} label "
                                    f"{stored.id}; send a new client_id")
        self.sim.label(label, client_id, user_id)

    def state(self) -> dict:
        s = self.sim.state()
        sup = self.supervisor
        beat = self._worker_beat()
        s["worker"] = {"alive": bool(sup and sup.alive), "restarts": sup.restarts if sup else 0,
                       "enabled": sup is not None, "pid": sup.pid if sup else None, **beat}
        return s

    def _worker_beat(self) -> dict:
        """The worker's own word on what it does (its heartbeat file; re-read at most twice a second):
        ``status`` ("idle", "training" (BC), "actor-critic: pre-training", ...), ``progress`` (the
        long work under way: task, done, total, elapsed_s, eta_s) and ``updates_per_s``."""
        now = time.monotonic()
        if now - self._beat_read[0] >= 0.5 and self.supervisor is not None:
            beat = Heartbeat.read(self.supervisor.ckpt_dir)
            ours = beat is not None and beat.run_id == self.sim.run_id
            self._beat_read = (now, heartbeat_fields(beat) if ours else _NO_BEAT)
        return self._beat_read[1]

    def close(self) -> None:
        if self.supervisor is not None:
            self.supervisor.stop()
        self.sim.stop()
        if self.viewer is not None:
            self.viewer.stop()
        self.store.close()


_NO_BEAT = {"status": None, "progress": None, "updates_per_s": None}


def heartbeat_fields(beat: Heartbeat) -> dict:
    """What the HUD shows of a heartbeat, each field dropped (None) unless of the expected type."""
    status = beat.status if isinstance(beat.status, str) else None
    p = beat.progress
    keys = {"task": str, "done": int, "total": int, "elapsed_s": (int, float), "eta_s": (int, float, type(None))}
    ok = isinstance(p, dict) and all(isinstance(p.get(k), t) for k, t in keys.items())
    rate = beat.updates_per_s if isinstance(beat.updates_per_s, (int, float)) else None
    return {"status": status, "progress": {k: p[k] for k in keys} if ok else None, "updates_per_s": rate}


def _switching_params(settings: Settings) -> dict:
    if settings.switching != vocab.Switching.BUDGET.value or settings.budget is None:
        return {}
    d, i, e = settings.budget
    return {"demonstration_episodes": d, "intervention_episodes": i, "evaluation_episodes": e}
