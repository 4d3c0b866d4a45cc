"""What the training worker and the switching functions write beside the recorded steps:
policy versions (checkpoints), metrics and modality switches: ``TrainingMixin`` of ``Store``."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

from sqlalchemy import insert, select


from app.store.codec import StoreError
from app.store.models import Checkpoint, Metric, Switch
from app.store.rows import CheckpointRow, MetricRow, SwitchRow, _columns


class TrainingMixin:
    """``Store``'s checkpoints, metrics and switches (its ``_write`` / ``_read`` sessions)."""

    def add_checkpoint(
        self, *, run_id: int, version: int, path: str, n_samples: int, data_time: float, metrics: dict[str, Any]
    ) -> int:
        """Announce a checkpoint file; ``version`` must be new for the run."""
        with self._write("add_checkpoint") as s:
            ck = Checkpoint(
                run_id=run_id, version=version, path=str(path), created_at=time.time(),
                n_samples=n_samples, data_time=float(data_time), metrics=dict(metrics),
            )  # fmt: skip
            s.add(ck)
            s.flush()
            return ck.id

    def latest_checkpoint(self, run_id: int) -> CheckpointRow | None:
        """The run's checkpoint of highest version, or None."""
        with self._read() as s:
            q = select(Checkpoint).where(Checkpoint.run_id == run_id).order_by(Checkpoint.version.desc()).limit(1)
            ck = s.scalars(q).first()
            return None if ck is None else _columns(CheckpointRow, ck)

    def checkpoints(self, run_id: int) -> list[CheckpointRow]:
        """A run's checkpoints by version."""
        with self._read() as s:
            q = select(Checkpoint).where(Checkpoint.run_id == run_id).order_by(Checkpoint.version)
            return [_columns(CheckpointRow, c) for c in s.scalars(q)]

    # ------------------------------------------------------------------------- metrics

    def add_metrics(self, *, run_id: int, rows: Sequence[dict[str, Any]]) -> None:
        """Append scalars ({"time", "version", "name", "value"}); a non-finite value refuses all."""
        if not rows:
            return
        clean = []
        for i, r in enumerate(rows):
            try:
                value, t, name, version = float(r["value"]), float(r["time"]), str(r["name"]), r.get("version")
            except (KeyError, TypeError, ValueError) as e:
                raise StoreError(f"metric {i}: needs time, name and a numeric value ({e!r})") from None
            if not (math.isfinite(value) and math.isfinite(t)):
                raise StoreError(f"metric {i} ({name}): value and time must be finite, got {value}, {t}")
            version = None if version is None else int(version)
            clean.append({"run_id": run_id, "time": t, "version": version, "name": name, "value": value})
        with self._write("add_metrics") as s:
            s.execute(insert(Metric), clean)

    def metrics(self, run_id: int, after_id: int = 0) -> list[MetricRow]:
        """A run's metric rows with id > after_id, ascending id."""
        with self._read() as s:
            q = select(Metric).where(Metric.run_id == run_id, Metric.id > after_id).order_by(Metric.id)
            return [_columns(MetricRow, m) for m in s.scalars(q)]

    def latest_metric(self, run_id: int, name: str) -> MetricRow | None:
        """The newest row of one metric of a run (highest id), or None."""
        with self._read() as s:
            q = (select(Metric).where(Metric.run_id == run_id, Metric.name == name)
                 .order_by(Metric.id.desc()).limit(1))
            row = s.scalars(q).first()
            return None if row is None else _columns(MetricRow, row)

    # ------------------------------------------------------------------------- modality switches

    def add_switch(self, *, run_id: int, episode_index: int, from_mode: str, to_mode: str, reason: str,
                   at: float | None = None) -> int:
        """Log a change of modality; ``episode_index`` is the first episode in ``to_mode``."""
        if from_mode == to_mode:
            raise StoreError(f"a switch needs two different modalities, got {from_mode!r} twice")
        with self._write("add_switch") as s:
            row = Switch(run_id=run_id, time=time.time() if at is None else float(at),
                         episode_index=int(episode_index), from_mode=str(from_mode), to_mode=str(to_mode),
                         reason=str(reason)[:200])
            s.add(row)
            s.flush()
            return row.id

    def switches(self, run_id: int) -> list[SwitchRow]:
        """A run's modality switches in order."""
        with self._read() as s:
            q = select(Switch).where(Switch.run_id == run_id).order_by(Switch.id)
            return [_columns(SwitchRow, r) for r in s.scalars(q)]
