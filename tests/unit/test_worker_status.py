"""The worker's heartbeat file: typed, strict JSON, unreadable files read as absent."""

from __future__ import annotations

import json
import math

from app.worker import HEARTBEAT_FILE, Heartbeat, WorkerStatus


def test_heartbeat_round_trip_writes_strict_json(tmp_path):
    beat = Heartbeat(12, 1.5, 3, 7, WorkerStatus.AC_IDLE.value, 400, 1, math.nan)
    beat.write(tmp_path)
    raw = json.loads((tmp_path / HEARTBEAT_FILE).read_text())  # strict JSON: the NaN loss is null
    assert raw["loss_bc"] is None and raw["status"] == "actor-critic: idle"
    back = Heartbeat.read(tmp_path)
    assert back.worker_status is WorkerStatus.AC_IDLE and (back.run_id, back.version, back.history) == (3, 7, 1)
    assert not list(tmp_path.glob("*.tmp"))


def test_missing_or_foreign_heartbeat_reads_as_none(tmp_path):
    assert Heartbeat.read(tmp_path) is None
    (tmp_path / HEARTBEAT_FILE).write_text("{not json")
    assert Heartbeat.read(tmp_path) is None
    (tmp_path / HEARTBEAT_FILE).write_text(json.dumps({"pid": 1, "status": "from the future"}))
    beat = Heartbeat.read(tmp_path)
    assert beat is not None and beat.worker_status is None
