"""New policy versions for the sim: ``CheckpointWatcher`` polls the store and loads a run's newest
checkpoint off the loop thread; ``load_for_run`` refuses a file trained with another history."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from app.store import Store
from app.store.rows import MetricRow
from col_core.learn.checkpoint import history_of
from col_core.learn.history import History, HistoryMismatch

log = logging.getLogger("col.sim")


class CheckpointWatcher:
    """Polls the store for a newer checkpoint of the run and loads it off the loop thread."""

    def __init__(self, store: Store, poll_s: float, loader: Callable):
        self.store, self.poll_s, self.loader = store, poll_s, loader
        self._lock = threading.Lock()
        self._run_id: int | None = None
        self._version = -1
        self._pending = None
        self._stop = threading.Event()
        self.errors = 0
        self._thread = threading.Thread(target=self._loop, name="col-ckpt-watch", daemon=True)
        self._thread.start()

    def watch(self, run_id: int, version: int = -1, history: History | None = None) -> None:
        """Load versions of ``run_id`` newer than ``version``; one trained with another history
        than ``history`` is refused (``rejected``), never handed to the sim."""
        with self._lock:
            self._run_id, self._version, self._pending = run_id, version, None
            self._history, self.rejected = history, None
            self.advantage = None

    _history: History | None = None
    rejected: dict | None = None
    """The newest version refused for its history: ``{"version", "path", "error"}`` (None once a
    newer version loads)."""

    def reject(self, version: int, path: str, error: str) -> None:
        log.error("not flying checkpoint v%d (%s): %s; the previous policy keeps flying", version, path, error)
        with self._lock:
            self.rejected = {"version": int(version), "path": str(path), "error": error}
            self._version = max(self._version, int(version))  # not retried

    advantage: MetricRow | None = None
    """The newest ``human_advantage`` metric of the run (read when ``read_advantage`` is set)."""
    read_advantage = False

    def take(self):
        """The newest loaded ``(actor, meta)`` not yet taken, or None."""
        with self._lock:
            p, self._pending = self._pending, None
        return p

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            with self._lock:
                run_id, have = self._run_id, self._version
            if run_id is None:
                continue
            if self.read_advantage:
                try:
                    row = self.store.latest_metric(run_id, "human_advantage")
                    with self._lock:
                        if self._run_id == run_id:
                            self.advantage = row
                except Exception:
                    self.errors += 1
                    log.exception("could not read the advantage estimate")
            try:
                ck = self.store.latest_checkpoint(run_id)
                if ck is None or ck.version <= have:
                    continue
                actor, meta = load_for_run(self.loader, ck.path, self._history, f"checkpoint v{ck.version}")
            except HistoryMismatch as e:
                self.errors += 1
                with self._lock:
                    same = self._run_id == run_id
                if same:
                    self.reject(ck.version, ck.path, str(e))
                continue
            except Exception:
                self.errors += 1
                log.exception("could not load the newest checkpoint")
                continue
            with self._lock:
                if self._run_id == run_id and ck.version > self._version:
                    self._version = ck.version
                    self._pending = (actor, dict(meta, version=ck.version, loaded_at=time.time()))
                    self.rejected = None


def load_for_run(loader, path: str, history: History | None, what: str) -> tuple[object, dict]:
    """``loader(path)``'s actor and metadata, with ``"history"`` as a ``History``; raises
    ``HistoryMismatch`` when the file was trained with another history than ``history``
    (None: any)."""
    actor, meta = loader(path)
    got = meta_history(meta)
    if history is not None:
        history.require(got, what)
    return actor, dict(meta, history=got)


def meta_history(meta: dict) -> History:
    """The history of a loaded checkpoint's metadata (``load_checkpoint``'s ``History``, a file's
    ``history`` entry, or k = 0 of its sizes for a file older than history)."""
    h = meta.get("history")
    return h if isinstance(h, History) else history_of(meta)

