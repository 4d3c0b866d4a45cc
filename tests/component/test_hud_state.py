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
    run = store.create_run("t", "col/QuadrotorLanding-v0", {})
    a, b = store.start_episode(run, 0, "evaluation", 0, "abc"), store.start_episode(run, 1, "evaluation", 1, "abc")
    z = np.zeros(4, np.float32)
    store.add_steps(a, [StepRecord(t=t, wall_time=1.0 + t, obs=np.zeros(15, np.float32), action=z, agent_action=z,
                                   controller="agent", reward=0.0, terminated=False, truncated=False, handover=False,
                                   mj_state=np.zeros(3), gust=None) for t in range(5)])
    for i, label in enumerate(["good", "bad", "good"]):
        store.add_label(a, None, label, 0, 2, "live", 1.2, f"c{i}")
    rows = {e["id"]: e for e in store.episodes(run)}
    assert (rows[a]["good"], rows[a]["bad"]) == (2, 1) and (rows[b]["good"], rows[b]["bad"]) == (0, 0)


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
