"""Requested interventions in the live sim: the agent's requests are logged per step and shown on
the HUD, and the person's take-over is recorded as in the intervention mode (D_H); offline, the
simulated person answers requests."""

from __future__ import annotations

import dataclasses

import pytest

from app.control import ControlState
from app.sim import SimConfig, SimLoop
from app.store import Store
from col_core.cycle.session import SessionConfig, run_session
from col_core.learn.bc import BCConfig
from col_core.pilots import HumanConfig
from col_core.vocab import Modality
from tests.helpers import fly_with_pilot

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def store(tmp_path):
    s = Store(f"sqlite:///{tmp_path / 'col.db'}")
    yield s
    s.close()


def test_requests_are_logged_shown_and_the_take_over_is_an_intervention(store):
    sim = SimLoop(store, ControlState(), SimConfig(mode=Modality.REQUESTED_INTERVENTION.value, request_rate=0.3))
    control = sim.control
    shown = []

    def takeover(i):  # the person answers the first prompt 5 steps after it appears, for 20 steps
        shown.append(sim.state()["help_requested"])
        first = shown.index(True) if any(shown) else None
        return first is not None and first + 5 <= i < first + 25

    fly_with_pilot(sim, control, 150, takeover=takeover)
    sim.stop()
    assert any(shown), "a request should have been shown within 150 steps at a 0.3 target rate"
    eps = store.episodes(sim.run_id)
    steps = [s for e in eps for s in store.steps(e.id)]
    requested = [s for s in steps if s.requested]
    assert requested and all(s.controller == "agent" for s in requested)
    assert all(e.mode == Modality.REQUESTED_INTERVENTION.value for e in eps)
    assert sum(e.interventions for e in eps) >= 1 and sum(e.human_steps for e in eps) == 20
    # the person's steps are the worker's human samples (D_H), as in the intervention mode
    _, _, obs, _ = store.human_samples(sim.run_id)
    assert len(obs) == 20
    # the rate is the trainer's: a new one applies to the rule, a bad one is refused
    assert sim.command("request_rate", 0.1)["request_rate"] == 0.1
    with pytest.raises(ValueError):
        sim.command("request_rate", 1.5)


def test_offline_session_only_asked_take_overs_when_the_person_waits_to_be_asked():
    bc = dataclasses.replace(BCConfig.realtime(), ensemble=2, max_updates=5)
    cfg = SessionConfig(episodes=3, bc=bc, update_rule="episode", request_rate=0.3, delay_compensation=0.0,
                        human=HumanConfig(watches=False), request_estimator="classifier")
    result = run_session(cfg, [Modality.DEMONSTRATION] + [Modality.REQUESTED_INTERVENTION] * 2)
    asked = result.records[1:]
    assert sum(r.requests for r in asked) >= 1 and sum(r.human_steps for r in asked) >= 1
    assert all(r.takeovers == r.requested_takeovers for r in asked)  # nobody took over unasked
    assert len(result.obs) == result.records[-1].human_samples  # the answered take-overs joined D_H
