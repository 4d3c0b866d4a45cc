"""What the dashboard and the HUD show is current: label counts per episode, and no latency of
another run's (or a stale) version."""

from __future__ import annotations

import numpy as np
import pytest

from app.control import ControlState
from app.sim import SimConfig, SimLoop
from app.store import StepRecord, Store

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def store(tmp_path):
    s = Store(f"sqlite:///{tmp_path / 'col.db'}")
    yield s
    s.close()


def test_episodes_carry_their_label_counts(store):
    run = store.create_run(name="t", env_id="col/QuadrotorLanding-v0", config={})
    a, b = store.start_episode(run_id=run, index=0, mode="evaluation", seed=0, model_hash="abc"), store.start_episode(run_id=run, index=1, mode="evaluation", seed=1, model_hash="abc")
    z = np.zeros(4, np.float32)
    store.add_steps(episode_id=a, steps=[StepRecord(t=t, wall_time=1.0 + t, obs=np.zeros(15, np.float32), action=z, agent_action=z,
                                   controller="agent", reward=0.0, terminated=False, truncated=False, handover=False,
                                   mj_state=np.zeros(3), gust=None) for t in range(5)])
    for i, label in enumerate(["good", "bad", "good"]):
        store.add_label(episode_id=a, user_id=None, label=label, t_start=0, t_end=2, source="live", window_s=1.2, client_id=f"c{i}")
    rows = {e.id: e for e in store.episodes(run)}
    assert (rows[a].good, rows[a].bad) == (2, 1) and (rows[b].good, rows[b].bad) == (0, 0)


def test_a_new_run_forgets_the_last_versions_latency(store):
    sim = SimLoop(store, ControlState(), SimConfig(mode="autonomous"))
    sim.tick()
    sim.policy_latency_s, sim._policy_since = 1.5, 0.0  # as after a version of this run arrived
    assert sim.state()["policy_latency_s"] == 1.5 and sim.state()["policy_age_s"] > 0
    sim.command("new_run")
    sim.tick()
    st = sim.state()
    sim.stop()
    assert st["policy_latency_s"] is None and st["policy_age_s"] is None


def test_the_state_says_how_the_last_episode_ended_and_whether_one_was_flown(store):
    sim = SimLoop(store, ControlState(), SimConfig(mode="autonomous", gusts=False))
    sim.tick()
    assert sim.state()["last_episode"] is None and sim.state()["human_steps"] == 0
    while sim.state()["last_episode"] is None:  # the untrained agent flies to the end
        sim.tick()
    end = sim.state()["last_episode"]
    sim.writer.flush()
    row = next(e for e in store.episodes(sim.run_id) if e.index == end["episode"])
    sim.stop()
    assert end["outcome"] == row.outcome != "aborted" and end["mode"] == "autonomous"
    assert (end["steps"], end["human_steps"], end["episode_id"]) == (row.n_steps, 0, row.id)
    assert end["return"] == pytest.approx(row.ret, abs=1e-4) and end["distance_m"] >= 0
    assert end["success"] == (end["outcome"] == "landed")
