"""A run's human time from a real SQLite store (``Store.human_time``, app/store/human.py) and its
route ``GET /api/runs/{id}/human-time``: flying, watching and labeling per stage, and the success
curve over cumulative human minutes."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.main import Settings, create_app
from app.store import Store, default_url

HZ = 10.5


def _episode(store, run, index, mode, n, human, outcome="landed", success=True):
    ep = store.start_episode(run_id=run, index=index, mode=mode, seed=index, model_hash="test")
    store.end_episode(episode_id=ep, outcome=outcome, success=success, ret=1.0, n_steps=n, human_steps=human, interventions=int(human > 0))
    return ep


def _record(store, open_episode=True):
    """A run through every stage, with live and replay labels (each count in seconds at 10.5 Hz)."""
    run = store.create_run(name="cycle", env_id="col/QuadrotorLanding-v0", config={})
    a, b = store.create_user(name="ann", role="labeler")[0], store.create_user(name="bob", role="labeler")[0]
    _episode(store, run, 0, "demonstration", 42, 42)                    # 4 s flown
    _episode(store, run, 1, "intervention", 63, 21, success=False)      # 2 s flown, 4 s watched
    ev = _episode(store, run, 2, "evaluation", 21, 0)                   # 2 s watched; agent alone: a point
    store.add_label(episode_id=ev, user_id=None, label="good", t_start=0, t_end=20, source="live", window_s=2.0)  # paid by the watching
    store.add_label(episode_id=ev, user_id=a, label="good", t_start=0, t_end=5, source="replay")               # ann watched the 2 s clip ...
    store.add_label(episode_id=ev, user_id=a, label="bad", t_start=10, t_end=20, source="replay")              # ... once, however many ranges
    store.add_label(episode_id=ev, user_id=b, label="good", t_start=0, t_end=20, source="replay")              # bob watched it too: 2 s
    _episode(store, run, 3, "rl", 105, 0, outcome="missed", success=False)  # free; a point
    _episode(store, run, 4, "rl", 30, 0, outcome="aborted", success=None)  # free; not a point
    _episode(store, run, 5, "rl", 60, 21, outcome="landed", success=True)  # a take-over: 2 s flown, no point
    if open_episode:  # not counted yet (a server would close it as interrupted at its start)
        store.start_episode(run_id=run, index=6, mode="evaluation", seed=6, model_hash="test")
    return run


def test_human_time_per_stage_total_and_curve(tmp_path):
    with Store(default_url(tmp_path)) as store:
        run = _record(store)
        got = store.human_time(run, control_hz=HZ)
    stages = {s.mode: s for s in got.stages}
    assert [s.mode for s in got.stages] == ["demonstration", "intervention", "evaluation", "rl"]
    assert stages["demonstration"].time.flying_s == pytest.approx(4.0)
    assert (stages["intervention"].time.flying_s, stages["intervention"].time.watching_s) == pytest.approx((2.0, 4.0))
    ev = stages["evaluation"].time
    assert (ev.flying_s, ev.watching_s, ev.labeling_s) == pytest.approx((0.0, 2.0, 4.0))
    assert stages["rl"].episodes == 3 and stages["rl"].time.total_s == pytest.approx(2.0)
    assert got.total.total_s == pytest.approx(4 + 6 + 6 + 2)
    # points: the evaluation episode (after 12 s: its own watching, before its labels) and the
    # missed RL episode (after 16 s: the replay labels came before it)
    assert [(round(p.minutes * 60, 6), p.success) for p in got.curve] == [(12.0, 1.0), (16.0, 0.5)]


def test_unknown_run_has_no_human_time(tmp_path):
    with Store(default_url(tmp_path)) as store:
        got = store.human_time(12345, control_hz=HZ)
    assert got.stages == () and got.total.total_s == 0 and got.curve == ()


def test_the_route_answers_with_the_same_figures(tmp_path):
    with Store(default_url(tmp_path)) as store:
        run = _record(store, open_episode=False)
    settings = Settings(data_dir=tmp_path, viewer=False, worker=False, new_run=True, mode="autonomous")
    with TestClient(create_app(settings)) as c:
        body = c.get(f"/api/runs/{run}/human-time").json()
        assert c.get("/api/runs/999999/human-time").status_code == 404
    assert body["control_hz"] == HZ and body["total"]["total_s"] == pytest.approx(18.0)
    assert body["total"]["minutes"] == pytest.approx(0.3)
    ev = next(s for s in body["stages"] if s["mode"] == "evaluation")
    assert ev["episodes"] == 1 and ev["labeling_s"] == pytest.approx(4.0)
    assert [round(p["minutes"] * 60, 6) for p in body["curve"]] == [12.0, 16.0]
    assert body["thresholds"] == {"0.5": pytest.approx(0.2), "0.8": pytest.approx(0.2), "0.9": pytest.approx(0.2)}
