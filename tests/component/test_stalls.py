"""Clean human data: an idle page records no demonstration, and a page stall while the person
holds control is flagged, not stored as a new intervention (the trainer-experience issue)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.control import ControlState, parse_message
from app.sim import SimConfig, SimLoop
from app.sim.arbitration import DEAD_ZONE, acts, arbitrate
from app.store import StepRecord, Store
from col_core.vocab import Modality

pytestmark = pytest.mark.timeout(120)


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def msg(axes, takeover=False, seq=0):
    return parse_message(json.dumps({"type": "input", "seq": seq, "axes": [float(a) for a in axes],
                                     "takeover": takeover, "source": "gamepad", "age_ms": 0}))


@pytest.fixture
def store(tmp_path):
    s = Store(f"sqlite:///{tmp_path / 'col.db'}")
    yield s
    s.close()


def _sim(store, mode):
    clock = Clock()
    control = ControlState(clock=clock)
    return SimLoop(store, control, SimConfig(mode=mode)), control, clock


def _tick(sim, clock, control, axes=None, takeover=False, seq=[0]):
    """One step 0.1 s later; ``axes``: the page sends this sample first (None: the page is silent)."""
    clock.t += 0.1
    if axes is not None:
        seq[0] += 1
        control.submit(msg(axes, takeover, seq[0]))
    sim.tick()


def sample(axes, takeover=False, at=10.0):
    return ControlState(clock=lambda: at).submit(msg(axes, takeover))


def test_acts_needs_a_stick_beyond_the_dead_zone_or_the_trigger():
    assert not acts(None) and not acts(sample([0, 0, 0, 0])) and not acts(sample([DEAD_ZONE] * 4))
    assert acts(sample([0, 0, 0, -2 * DEAD_ZONE])) and acts(sample([0, 0, 0, 0], takeover=True))


def test_arbitrate_flags_a_stale_held_input_in_this_episode_as_a_stall():
    held = sample([0.3, 0, 0, 0], takeover=True)
    proposal = np.zeros(4, np.float32)
    for mode in Modality:
        stale = arbitrate(mode, held, False, episode_since=5.0, proposal=proposal)
        assert stale.controller == "agent" and stale.stalled, mode
        before = arbitrate(mode, held, False, episode_since=11.0, proposal=proposal)  # from an earlier episode
        assert not before.stalled, mode
    released = sample([0.3, 0, 0, 0], takeover=False)
    assert not arbitrate(Modality.INTERVENTION, released, False, 5.0, proposal).stalled  # a hand-back
    assert arbitrate(Modality.DEMONSTRATION, released, False, 5.0, proposal).stalled  # no trigger in demos
    assert not arbitrate(Modality.INTERVENTION, None, False, 5.0, proposal).stalled


def test_an_idle_page_records_no_demonstration_until_the_person_moves(store):
    sim, control, clock = _sim(store, "demonstration")
    events = []
    sim.add_listener(lambda e: events.append(e) if e["type"] == "obs" else None)
    for _ in range(30):  # the page streams neutral sticks: fresh, but no one is flying
        _tick(sim, clock, control, [0.0, 0.01, -0.02, 0.0])
    st = sim.state()
    assert st["waiting_for_person"] and st["step"] == 0 and st["controller"] not in ("human", "agent")
    # the state the person watches is announced at every tick (clients acting on it can start)
    assert len(events) >= 30 and all(e["waiting"] and e["t"] == 0 for e in events)
    assert sim.stats()["first_motion"] is None
    for _ in range(10):
        _tick(sim, clock, control, [0.0, 0.0, 0.0, -0.6])  # the first real move starts the recording
    assert not sim.state()["waiting_for_person"] and sim.state()["controller"] == "human"
    first = sim.stats()["first_motion"]  # stamped once, at the step the move started (col bench browser)
    assert first["episode"] == sim.state()["episode"] and first["input_received"] <= first["step"]
    sim.command("reset")
    _tick(sim, clock, control)  # ends the episode; the next one waits again
    sim.stop()
    eps = store.episodes(sim.run_id)
    assert eps[0].n_steps == eps[0].human_steps == 10 and eps[0].stalled_steps == 0
    assert all(s.controller == "human" for s in store.steps(eps[0].id))


def test_a_stall_while_the_trigger_is_held_is_flagged_and_is_not_a_new_intervention(store):
    sim, control, clock = _sim(store, "intervention")
    held = [0.0, 0.0, 0.0, -0.5]
    pattern = ([None] * 3 + [held] * 5 + [None] * 6  # take-over, then a page stall (> the 0.25 s dead-man)
               + [held] * 5 + [[0.0] * 4] * 4  # the same take-over goes on, then the person hands back
               + [held] * 3)  # and takes over again: a second intervention
    for i, axes in enumerate(pattern):
        takeover = axes is not None and axes is held
        _tick(sim, clock, control, None if axes is None else list(axes), takeover)
        if i == 12:  # the held input has been silent for 0.5 s: the agent holds the drone
            assert sim.state()["stalled_steps"] >= 1 and sim.state()["controller"] == "agent"
    sim.command("reset")
    _tick(sim, clock, control)
    sim.stop()
    ep = store.episodes(sim.run_id)[0]
    steps = store.steps(ep.id)
    stalled = [s.t for s in steps if s.stalled]
    assert stalled and all(steps[t].controller == "agent" for t in stalled)
    assert ep.stalled_steps == len(stalled) and ep.interventions == 2
    # the hand-back and the gap before the first take-over are no stall
    assert not any(steps[t].stalled for t in range(3)) and not any(s.stalled for s in steps[-8:])


def test_an_interrupted_episode_recounts_stalls_and_interventions(store):
    run = store.create_run(name="t", env_id="col/QuadrotorLanding-v0", config={})
    ep = store.start_episode(run_id=run, index=0, mode="intervention", seed=0, model_hash="abc")
    z = np.zeros(4, np.float32)
    who = ["agent", "human", "agent", "agent", "human", "agent", "human"]
    stall = [False, False, True, True, False, False, False]
    recs = [StepRecord(t=t, wall_time=1000.0 + t, obs=np.zeros(15, np.float32), action=z, agent_action=z,
                       controller=c, reward=0.0, terminated=False, truncated=False,
                       handover=t > 0 and c != who[t - 1], mj_state=np.zeros(3), gust=None, stalled=s)
            for t, (c, s) in enumerate(zip(who, stall))]
    store.add_steps(episode_id=ep, steps=recs)
    assert store.mark_interrupted() == 1
    row = store.episodes(run)[0]
    # take-overs at t = 1, 4 (the return after the stall at 2-3 is not one) and 6
    assert row.stalled_steps == 2 and row.interventions == 2 and row.human_steps == 3


def test_a_resent_live_label_is_stored_once_and_never_holds_up_the_steps(store):
    sim, control, clock = _sim(store, "evaluation")
    for _ in range(10):
        _tick(sim, clock, control)
    sim.label("good", "press-1")
    for _ in range(5):
        _tick(sim, clock, control)
    t0 = clock.t
    for _ in range(20):  # an HTTP retry storm of the same press, after the sim has stepped
        sim.label("good", "press-1")
    for _ in range(5):
        _tick(sim, clock, control)
    assert sim.writer.flush(timeout=5.0)  # nothing waits on retries of a refused write
    st = sim.state()
    assert st["dropped_writes"] == 0 and st["store_queue"] == 0 and sim.recorder.labels_repeated == 20
    ep_id = st["episode_id"]
    sim.stop()
    assert len(store.labels(ep_id)) == 1 and clock.t - t0 < 1.0


def test_a_write_the_store_refuses_is_dropped_at_once_not_retried(store):
    from app.sim.recorder import StoreWriter
    from app.store import StoreError

    class Refusing:
        calls = 0

        def add_label(self, *a, **k):
            self.calls += 1
            raise StoreError("conflicts with the stored label")

    refusing = Refusing()
    w = StoreWriter(refusing, backoff_s=5.0)  # a retry would take seconds
    w.call(lambda: refusing.add_label(), "a live label")
    assert w.flush(timeout=2.0) and refusing.calls == 1 and w.dropped == 1
    w.close()
