"""Recording to the store, which never blocks the loop.

``EpisodeRecorder`` keeps the open episode's bookkeeping (return, steps, human steps,
interventions, who flies) and buffers its steps; ``StoreWriter``, a thread, commits episode
starts, step segments, episode ends, labels and switches in the order the loop queued them.
Steps are committed at every hand-over, at the end of every episode and at the latest every
``flush_every_s``, so a crash loses at most the segment in flight; on restart the server marks
open episodes interrupted (``Store.mark_interrupted``).

A live good / bad press at step k is stored as a label over the steps ``LIVE_WINDOW_S`` before
it, with its window; the steps it cites are committed before it.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from app.store import StepRecord, Store, StoreError
from col_core.learn.reward import CreditConfig
from col_core.vocab import Controller, LabelSource, Modality

log = logging.getLogger("col.sim")

#: A live good/bad press covers the steps flown between these delays before it: the learning
#: core's credit window (TAMER's reasoning, ``col_core.learn.reward.CreditConfig``), so stored
#: labels and the reward model agree on which steps a press judged.
LIVE_WINDOW_S = (CreditConfig().delay_min, CreditConfig().delay_max)


LIVE_KEYS_KEPT = 4096
"""Idempotency keys of live presses remembered (a retry comes within seconds)."""


def live_window(steps: int, hz: float) -> tuple[int, int]:
    """``(t_start, t_end)``: the steps a press judged when the episode has flown ``steps`` (> 0)."""
    last = steps - 1
    return max(0, last - round(LIVE_WINDOW_S[1] * hz)), max(0, last - round(LIVE_WINDOW_S[0] * hz))


class EpisodeRef:
    """An episode's store id, filled in by the writer thread when it creates the row."""

    __slots__ = ("id",)

    def __init__(self):
        self.id: int | None = None


@dataclass
class Episode:
    ref: EpisodeRef
    index: int
    mode: Modality
    seed: int
    obs: np.ndarray
    """The bare observation of the state about to be acted on."""
    segment: list[StepRecord] = field(default_factory=list)
    """Steps not yet handed to the writer."""
    ret: float = 0.0
    steps: int = 0
    human_steps: int = 0
    interventions: int = 0
    stalled_steps: int = 0
    """Steps the agent flew only because the person's held input went stale (``Decision.stalled``)."""
    in_stall: bool = False
    """The agent has flown since the person last had control only because of a stall: their
    return is not a new intervention."""
    controller: str | None = None
    last_flush: float = 0.0
    input_since: float = -float("inf")
    """A take-over sampled before this (``ControlState`` clock) does not control the episode."""
    waiting: bool = False
    """A demonstration that no one has flown yet: it does not step until the person acts
    (``arbitration.acts``), so an idle page records nothing."""


class EpisodeRecorder:
    """The open episode (``episode``, None between episodes) and the recording of its steps."""

    def __init__(self, writer: StoreWriter, clock: Callable[[], float], flush_every_s: float):
        self.writer, self.clock, self.flush_every_s = writer, clock, flush_every_s
        self.episode: Episode | None = None
        self.labels_live = 0
        self.labels_dropped = 0
        """Presses with no step flown yet in the episode to judge."""
        self.labels_repeated = 0
        """Presses resent with a key already taken (answered, stored once)."""
        self._live_keys: dict[tuple[int | None, str], None] = {}  # insertion-ordered, the newest kept

    def begin(self, *, run_id: int, index: int, mode: Modality, seed: int, obs: np.ndarray, model_hash: str,
              policy_version: int | None, input_since: float) -> Episode:
        """Open episode ``index`` at its first observation ``obs`` (its row is created in order);
        a demonstration waits for the person (``Episode.waiting``)."""
        ref = EpisodeRef()
        self.writer.start_episode(ref, run_id=run_id, index=index, mode=mode.value, seed=seed,
                                  model_hash=model_hash, policy_version=policy_version)
        self.episode = Episode(ref=ref, index=index, mode=mode, seed=seed, obs=obs, last_flush=self.clock(),
                               input_since=input_since, waiting=mode is Modality.DEMONSTRATION)
        return self.episode

    def hand_to(self, controller: str, stalled: bool = False) -> bool:
        """``controller`` flies the next step (``stalled``: the agent, only because the person's
        held input went stale); True at a hand-over, where the segment so far is committed first.
        A take-over outside Demonstration counts as an intervention, except the person's return
        after a stall (the same intervention, with steps lost to the stall)."""
        ep = self.episode
        handover = ep.controller is not None and controller != ep.controller
        if handover:
            self.flush()  # commit at every hand-over
        human = Controller.HUMAN.value
        if (controller == human and ep.controller != human and ep.mode is not Modality.DEMONSTRATION
                and not ep.in_stall):
            ep.interventions += 1
        ep.in_stall = stalled and controller != human
        ep.stalled_steps += ep.in_stall
        ep.controller = controller
        return handover

    def record(self, step: StepRecord, next_obs: np.ndarray) -> None:
        """Buffer the step just flown; ``next_obs`` is the state it led to."""
        ep = self.episode
        ep.segment.append(step)
        ep.steps += 1
        ep.human_steps += step.controller == Controller.HUMAN.value
        ep.ret += step.reward
        ep.obs = next_obs

    def flush(self) -> None:
        """Hand the buffered steps to the writer as one segment."""
        ep = self.episode
        if ep is not None and ep.segment:
            self.writer.add_steps(ep.ref, ep.segment)
            ep.segment = []
            ep.last_flush = self.clock()

    def flush_if_due(self) -> None:
        """Flush if the last flush is ``flush_every_s`` old (what a crash may lose)."""
        if self.clock() - self.episode.last_flush >= self.flush_every_s:
            self.flush()

    def end(self, outcome: str, success: bool | None, final_mj_state: np.ndarray | None = None) -> Episode:
        """Commit the open episode's last steps and its end, with the observation and MuJoCo
        state it ended in (an export's last observation); the episode that ended."""
        ep = self.episode
        self.flush()
        self.writer.end_episode(ep.ref, outcome=outcome, success=success, ret=ep.ret, n_steps=ep.steps,
                                human_steps=ep.human_steps, interventions=ep.interventions,
                                stalled_steps=ep.stalled_steps, final_obs=ep.obs, final_mj_state=final_mj_state)
        self.episode = None
        return ep

    def label(self, label: str, client_id: str | None, user_id: int | None, hz: float) -> None:
        """A live press now: a label over ``live_window`` of the open episode (counted as
        dropped when no step has been flown to judge). A press resent with a ``client_id`` this
        recorder has already taken (a retry after a lost acknowledgement) is the same label:
        answered, not stored again (its window, a few steps later, would conflict)."""
        ep = self.episode
        if ep is None or ep.steps == 0:
            self.labels_dropped += 1
            return
        if client_id is not None:
            key = (user_id, client_id)
            if key in self._live_keys:
                self.labels_repeated += 1
                return
            self._live_keys[key] = None
            while len(self._live_keys) > LIVE_KEYS_KEPT:
                self._live_keys.pop(next(iter(self._live_keys)))
        t_start, t_end = live_window(ep.steps, hz)
        ref, store = ep.ref, self.writer.store
        self.flush()  # the covered steps must be in the store before the label that cites them
        window = LIVE_WINDOW_S[1] - LIVE_WINDOW_S[0]
        self.writer.call(lambda: store.add_label(episode_id=ref.id, user_id=user_id, label=label, t_start=t_start,
                                                 t_end=t_end, source=LabelSource.LIVE.value, window_s=window,
                                                 client_id=client_id),
                         f"a live {label!r} label of episode {ep.index} (steps {t_start}..{t_end})")
        self.labels_live += 1


class StoreWriter:
    """Commits episode starts, step segments and episode ends in order, off the loop thread.

    A write that fails is retried ``ATTEMPTS`` times, ``backoff_s`` times the attempt apart (a
    locked or restarting database); then it is dropped, never silently: ``dropped`` counts it
    (``dropped_writes`` in ``SimLoop.stats()`` and ``state()``) and a warning says what was lost.
    A write the store refuses (``StoreError``: invalid or conflicting data, which no retry
    changes) is dropped at once, so one bad item never holds up the steps queued behind it.
    ``pending`` is the queue's depth (``store_queue`` in the HUD state).
    """

    ATTEMPTS = 5

    def __init__(self, store: Store, backoff_s: float = 0.2):
        self.store = store
        self.backoff_s = backoff_s
        self._q: queue.Queue = queue.Queue()
        self.commits: deque[tuple[float, float]] = deque(maxlen=512)
        """(newest step wall_time in the segment, wall time the commit finished)."""
        self.errors = 0
        """Failed attempts (a write that succeeds on a retry counts its failures)."""
        self.dropped = 0
        """Writes given up after ``ATTEMPTS`` failed attempts: their data is lost."""
        self.last_error: str | None = None
        self._thread = threading.Thread(target=self._run, name="col-store-writer", daemon=True)
        self._thread.start()

    def start_episode(self, ref: EpisodeRef, **kw) -> None:
        self._q.put(("start", ref, kw))

    def add_steps(self, ref: EpisodeRef, records: list[StepRecord]) -> None:
        if records:
            self._q.put(("steps", ref, records))

    def end_episode(self, ref: EpisodeRef, **kw) -> None:
        self._q.put(("end", ref, kw))

    def call(self, fn: Callable[[], object], what: str) -> None:
        """Run the write ``fn`` in order; ``what`` names it if it is dropped."""
        self._q.put(("call", None, (fn, what)))

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything queued so far is committed."""
        done = threading.Event()
        self._q.put(("mark", None, done))
        return done.wait(timeout)

    def close(self, timeout: float = 10.0) -> None:
        """Stop after the writes queued so far; any still queued after ``timeout`` (a store that
        keeps failing) are lost when the process exits, which a warning says."""
        self._q.put(None)
        self._thread.join(timeout=timeout)
        if self._thread.is_alive():
            queued = self._q.qsize() - 1  # less the stop itself
            log.warning("the store writer is still retrying after %g s: %d queued writes are lost if the process "
                        "exits now", timeout, queued)

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            op, ref, arg = item
            if op == "mark":
                arg.set()
                continue
            if not self._write(op, ref, arg):
                self.dropped += 1
                log.warning("dropped a store write after %d attempts: %s (%d dropped so far; last error %s)",
                            self.ATTEMPTS, _describe(op, ref, arg), self.dropped, self.last_error)

    def _write(self, op: str, ref: EpisodeRef | None, arg) -> bool:
        """Apply one write, retrying; False once every attempt has failed."""
        for attempt in range(self.ATTEMPTS):
            try:
                self._apply(op, ref, arg)
                return True
            except StoreError as exc:  # refused as invalid or conflicting: a retry would be refused too
                self.errors += 1
                self.last_error = f"StoreError: {exc}"
                return False
            except Exception as exc:  # keep the data in memory and retry; never kill the loop
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.exception("store write failed (attempt %d)", attempt + 1)
                time.sleep(self.backoff_s * (attempt + 1))
        return False

    def _apply(self, op: str, ref: EpisodeRef | None, arg) -> None:
        if op == "start":
            ref.id = self.store.start_episode(**arg)
        elif op == "steps":
            self.store.add_steps(episode_id=ref.id, steps=arg)
            self.commits.append((arg[-1].wall_time, time.time()))
        elif op == "end":
            self.store.end_episode(episode_id=ref.id, **arg)
        elif op == "call":
            arg[0]()

    @property
    def pending(self) -> int:
        """Writes queued and not yet committed."""
        return self._q.qsize()

    def commit_time_of(self, wall_time: float) -> float | None:
        """When the segment holding the step recorded at ``wall_time`` was committed."""
        for newest, committed in list(self.commits):
            if newest >= wall_time - 1e-9:
                return committed
        return None


def _describe(op: str, ref: EpisodeRef | None, arg) -> str:
    """What a queued write holds, for the warning that it was dropped."""
    if op == "start":
        return f"the start of episode {arg['index']} of run {arg['run_id']}"
    if op == "steps":
        return f"{len(arg)} steps (t = {arg[0].t}..{arg[-1].t}) of episode id {ref.id}"
    if op == "end":
        return f"the end of episode id {ref.id} ({arg['outcome']})"
    return arg[1]
