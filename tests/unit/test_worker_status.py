"""The worker's heartbeat file: typed, strict JSON, unreadable files read as absent."""

from __future__ import annotations

import json
import math

import pytest

from app.services import heartbeat_fields
from app.worker import HEARTBEAT_FILE, Heartbeat, WorkerStatus
from app.worker.status import Task, TaskProgress, progress_reporter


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


def test_progress_estimates_the_time_left_at_the_rate_so_far():
    assert TaskProgress("t", 0, 100, 3.0).eta_s is None  # nothing done: no rate yet
    assert TaskProgress("t", 25, 100, 10.0).eta_s == pytest.approx(30.0)
    assert TaskProgress("t", 100, 100, 40.0).eta_s == 0.0
    for bad in ((-1, 10, 1.0), (11, 10, 1.0), (0, 0, 1.0), (1, 10, -1.0)):
        with pytest.raises(ValueError):
            TaskProgress("t", *bad)


def test_a_progress_reporter_times_its_task_from_its_creation():
    now, got = [100.0], []
    report = progress_reporter(Task.PRETRAINING, got.append, clock=lambda: now[0])
    now[0] = 104.0
    report(20, 200)
    assert got == [TaskProgress("pre-training the critic", 20, 200, 4.0)]
    assert got[0].to_json() == {"task": "pre-training the critic", "done": 20, "total": 200, "elapsed_s": 4.0,
                                "eta_s": 36.0}


def test_the_heartbeat_carries_progress_and_the_update_rate_to_the_hud(tmp_path):
    p = TaskProgress(Task.REWARD_MODEL.value, 5, 50, 1.0).to_json()
    Heartbeat(1, 1.0, 3, 0, WorkerStatus.AC_PRETRAINING.value, 10, 1, None, progress=p, updates_per_s=math.inf).write(tmp_path)
    beat = Heartbeat.read(tmp_path)
    assert beat.progress == p and beat.updates_per_s is None  # strict JSON: no infinity
    assert heartbeat_fields(beat) == {"status": "actor-critic: pre-training", "progress": p, "updates_per_s": None}
    # a malformed file's fields are dropped, not shown
    (tmp_path / HEARTBEAT_FILE).write_text(json.dumps({"status": 3, "progress": {"task": "x", "done": "1"},
                                                       "updates_per_s": "fast"}))
    assert heartbeat_fields(Heartbeat.read(tmp_path)) == {"status": None, "progress": None, "updates_per_s": None}
