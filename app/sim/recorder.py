"""Recording to the store off the loop thread: ``StoreWriter`` commits episode starts, step
segments, episode ends and other writes in the order the loop queued them."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable

from app.store import StepRecord, Store

log = logging.getLogger("col.sim")


class _EpisodeRef:
    """An episode's store id, filled in by the writer thread when it creates the row."""

    __slots__ = ("id",)

    def __init__(self):
        self.id: int | None = None


class StoreWriter:
    """Commits episode starts, step segments and episode ends in order, off the loop thread."""

    def __init__(self, store: Store):
        self.store = store
        self._q: queue.Queue = queue.Queue()
        self.commits: deque[tuple[float, float]] = deque(maxlen=512)
        """(newest step wall_time in the segment, wall time the commit finished)."""
        self.errors = 0
        self.last_error: str | None = None
        self._thread = threading.Thread(target=self._run, name="col-store-writer", daemon=True)
        self._thread.start()

    def start_episode(self, ref: _EpisodeRef, **kw) -> None:
        self._q.put(("start", ref, kw))

    def add_steps(self, ref: _EpisodeRef, records: list[StepRecord]) -> None:
        if records:
            self._q.put(("steps", ref, records))

    def end_episode(self, ref: _EpisodeRef, **kw) -> None:
        self._q.put(("end", ref, kw))

    def call(self, fn: Callable[[], object]) -> None:
        self._q.put(("call", None, fn))

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything queued so far is committed."""
        done = threading.Event()
        self._q.put(("mark", None, done))
        return done.wait(timeout)

    def close(self) -> None:
        self._q.put(None)
        self._thread.join(timeout=10)

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            op, ref, arg = item
            if op == "mark":
                arg.set()
                continue
            for attempt in range(5):
                try:
                    self._apply(op, ref, arg)
                    break
                except Exception as exc:  # keep the data in memory and retry; never kill the loop
                    self.errors += 1
                    self.last_error = f"{type(exc).__name__}: {exc}"
                    log.exception("store write failed (attempt %d)", attempt + 1)
                    time.sleep(0.2 * (attempt + 1))

    def _apply(self, op: str, ref: _EpisodeRef | None, arg) -> None:
        if op == "start":
            ref.id = self.store.start_episode(**arg)
        elif op == "steps":
            self.store.add_steps(ref.id, arg)
            self.commits.append((arg[-1].wall_time, time.time()))
        elif op == "end":
            self.store.end_episode(ref.id, **arg)
        elif op == "call":
            arg()

    def commit_time_of(self, wall_time: float) -> float | None:
        """When the segment holding the step recorded at ``wall_time`` was committed."""
        for newest, committed in list(self.commits):
            if newest >= wall_time - 1e-9:
                return committed
        return None

