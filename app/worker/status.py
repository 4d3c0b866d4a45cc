"""The worker's heartbeat: ``<ckpt-dir>/worker.json``, what the server's HUD and the benchmarks
read of a running worker: what it does, the long work under way (``TaskProgress``: done / total
and the time left, for the HUD's and the dashboard's progress bar) and its updates a second.

Rewritten at most once a second (``HEARTBEAT_EVERY``), and at once when the status changes
(tmp file + ``os.replace``, so a reader never sees half a file). Strict JSON: a NaN loss is
written as null.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path

HEARTBEAT_FILE = "worker.json"
HEARTBEAT_EVERY = 1.0
"""Seconds between two rewrites of an unchanged status."""


class WorkerStatus(Enum):
    """What the worker is doing (the heartbeat's ``status``)."""

    STARTING = "starting"
    TRAINING = "training"
    """The seed's real-time BC rule on D_H."""
    IDLE = "idle"
    ADVANTAGE = "training a critic (advantage)"
    AC_LOADING = "actor-critic: loading"
    AC_PRETRAINING = "actor-critic: pre-training"
    AC_TRAINING = "actor-critic: training"
    AC_IDLE = "actor-critic: idle"
    """The actor-critic phase has learnt from every ended episode and waits for the next."""
    STOPPED = "stopped"


class Task(Enum):
    """A long piece of work whose progress the heartbeat reports (``TaskProgress.task``)."""

    REWARD_MODEL = "fitting the reward model"
    PRETRAINING = "pre-training the critic"


@dataclass(frozen=True)
class TaskProgress:
    """How far a long piece of work is: ``done`` of ``total`` steps after ``elapsed_s`` seconds."""

    task: str
    """A ``Task`` value."""
    done: int
    total: int
    elapsed_s: float

    def __post_init__(self) -> None:
        if not (0 <= self.done <= self.total and self.total > 0 and self.elapsed_s >= 0):
            raise ValueError(f"bad progress: {self.done}/{self.total} after {self.elapsed_s} s")

    @property
    def eta_s(self) -> float | None:
        """Seconds left at the rate so far (None before the first step)."""
        if self.done == 0:
            return None
        return self.elapsed_s / self.done * (self.total - self.done)

    def to_json(self) -> dict:
        eta = self.eta_s
        return {"task": self.task, "done": self.done, "total": self.total,
                "elapsed_s": round(self.elapsed_s, 2), "eta_s": None if eta is None else round(eta, 1)}


def progress_reporter(task: Task, report: Callable[[TaskProgress], None],
                      clock: Callable[[], float] = time.monotonic) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback (``col_core.cycle.actor_critic.Progress``) that
    times ``task`` from its creation and hands each ``TaskProgress`` to ``report``."""
    start = clock()

    def progress(done: int, total: int) -> None:
        report(TaskProgress(task.value, int(done), int(total), max(0.0, clock() - start)))

    return progress


@dataclass(frozen=True)
class Heartbeat:
    """One heartbeat (the file's fields)."""

    pid: int
    time: float
    """Wall-clock time it was written (``time.time()``)."""
    run_id: int
    version: int
    """The newest version the worker has published."""
    status: str
    """A ``WorkerStatus`` value."""
    n_samples: int
    """Human samples in D_H."""
    history: int
    """The run's observation history k."""
    loss_bc: float | None = None
    progress: dict | None = None
    """The long work under way (``TaskProgress.to_json``: task, done, total, elapsed_s, eta_s), or None."""
    updates_per_s: float | None = None
    """Learner updates a second (BC, the critic, R_H) since the previous heartbeat."""

    @property
    def worker_status(self) -> WorkerStatus | None:
        """The status as the enum (None for a status this version does not know)."""
        try:
            return WorkerStatus(self.status)
        except ValueError:
            return None

    def write(self, directory: Path) -> None:
        loss = self.loss_bc if self.loss_bc is not None and math.isfinite(self.loss_bc) else None
        rate = self.updates_per_s if self.updates_per_s is not None and math.isfinite(self.updates_per_s) else None
        tmp = Path(directory) / (HEARTBEAT_FILE + ".tmp")
        tmp.write_text(json.dumps({**asdict(self), "loss_bc": loss, "updates_per_s": rate}))
        os.replace(tmp, Path(directory) / HEARTBEAT_FILE)

    @classmethod
    def read(cls, directory: Path) -> Heartbeat | None:
        """The heartbeat in ``directory`` (None: no file yet, or not a heartbeat)."""
        try:
            d = json.loads((Path(directory) / HEARTBEAT_FILE).read_text())
            return cls(**{k: d.get(k) for k in cls.__dataclass_fields__})
        except (OSError, ValueError, TypeError):
            return None
