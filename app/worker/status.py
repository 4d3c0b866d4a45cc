"""The worker's heartbeat: ``<ckpt-dir>/worker.json``, what the server's HUD and the benchmarks
read of a running worker.

Rewritten at most once a second (``HEARTBEAT_EVERY``), and at once when the status changes
(tmp file + ``os.replace``, so a reader never sees half a file). Strict JSON: a NaN loss is
written as null.
"""

from __future__ import annotations

import json
import math
import os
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

    @property
    def worker_status(self) -> WorkerStatus | None:
        """The status as the enum (None for a status this version does not know)."""
        try:
            return WorkerStatus(self.status)
        except ValueError:
            return None

    def write(self, directory: Path) -> None:
        loss = self.loss_bc if self.loss_bc is not None and math.isfinite(self.loss_bc) else None
        tmp = Path(directory) / (HEARTBEAT_FILE + ".tmp")
        tmp.write_text(json.dumps({**asdict(self), "loss_bc": loss}))
        os.replace(tmp, Path(directory) / HEARTBEAT_FILE)

    @classmethod
    def read(cls, directory: Path) -> Heartbeat | None:
        """The heartbeat in ``directory`` (None: no file yet, or not a heartbeat)."""
        try:
            d = json.loads((Path(directory) / HEARTBEAT_FILE).read_text())
            return cls(**{k: d.get(k) for k in cls.__dataclass_fields__})
        except (OSError, ValueError, TypeError):
            return None
