"""The real-time loop: arbitration, recording, hand-overs, replay, pacing, policy swaps."""

import logging
import time

import numpy as np
import pytest
import torch

from app.control import ControlState
from app.sim import EpisodeRef, SimConfig, SimLoop, StoreWriter, mj_state
from app.store import Store
from col_core.envs.quadrotor.landing import QuadrotorLandingEnv
from tests.helpers import fly_with_pilot, human_msg


@pytest.fixture
def store(tmp_path):
    s = Store(f"sqlite:///{tmp_path / 'col.db'}")
    yield s
    s.close()


def make_sim(store, **cfg):
    control = ControlState()
    sim = SimLoop(store, control, SimConfig(**cfg))
    return sim, control


def test_demonstration_steps_are_human_and_replay_exactly(store):
    sim, control = make_sim(store, mode="demonstration", gusts=True)
    fly_with_pilot(sim, control, 400)
    sim.stop()
    eps = [e for e in store.episodes(sim.run_id) if e.outcome != "aborted"]
    assert eps, "the pilot should finish at least one episode in 400 steps"
    ep = eps[0]
    assert ep.mode == "demonstration" and ep.outcome in ("landed", "missed", "timeout")
    steps = store.steps(ep.id)
    assert len(steps) == ep.n_steps == ep.human_steps
    assert all(s.controller == "human" for s in steps)
    assert [s.t for s in steps] == list(range(len(steps)))
    # replay: the same seed and the recorded actions give the recorded observations and states
    env = QuadrotorLandingEnv(gusts=True)
    obs, _ = env.reset(seed=ep.seed)
    for s in steps:
        np.testing.assert_array_equal(obs, s.obs)
        np.testing.assert_array_equal(mj_state(env), s.mj_state)
        obs, *_ = env.step(s.action)
    assert steps[-1].terminated or steps[-1].truncated


def test_intervention_handovers_are_where_the_trigger_changed(store):
    sim, control = make_sim(store, mode="intervention")
    held = lambda i: 10 <= i < 30 or 50 <= i < 60
    fly_with_pilot(sim, control, 80, takeover=held)
    sim.stop()
    ep = store.episodes(sim.run_id)[0]
    steps = store.steps(ep.id)
    ctrl = [s.controller for s in steps]
    assert ctrl[:10] == ["agent"] * 10 and ctrl[10:30] == ["human"] * 20 and ctrl[30:50] == ["agent"] * 20
    assert [s.t for s in steps if s.handover] == [10, 30, 50, 60]
    assert ep.interventions == 2 and ep.human_steps == 30
    # the agent's proposal is recorded on every step, and executed when the agent flies
    for s in steps:
        assert s.agent_action is not None
        if s.controller == "agent":
            np.testing.assert_array_equal(s.action, s.agent_action)


def test_stale_input_hands_control_back_to_the_agent(store):
    sim, control = make_sim(store, mode="demonstration")
    control.submit(human_msg([0, 0, 0, 0.5]))
    sim.tick()
    assert sim.state()["controller"] == "human"
    time.sleep(0.3)  # past the 250 ms dead-man
    sim.tick()
    assert sim.state()["controller"] == "agent" and not sim.state()["input_fresh"]


def test_mode_change_and_reset_abort_the_episode_keeping_its_steps(store):
    sim, control = make_sim(store)
    control.submit(human_msg([0.0, 0.0, 0.0, -0.5]))  # the person's first move starts the demonstration
    for _ in range(5):
        sim.tick()
    sim.command("mode", "autonomous")
    sim.tick()
    sim.command("reset")
    sim.tick()
    sim.stop()
    eps = store.episodes(sim.run_id)
    assert [e.outcome for e in eps] == ["aborted", "aborted", "aborted"]
    assert eps[0].n_steps == 5 and len(store.steps(eps[0].id)) == 5
    assert eps[1].mode == "autonomous"
    with pytest.raises(ValueError):
        sim.command("mode", "nonsense")
    assert [(s.from_mode, s.to_mode, s.reason, s.episode_index) for s in store.switches(sim.run_id)] == [
        ("demonstration", "autonomous", "manual", 1)]


def test_commands_are_dataclasses_and_the_routes_words_build_them(store):
    from app.sim import NewRun, Pause, Reset, Resume, SetMode, SetSwitching, from_name
    from col_core.vocab import Modality

    assert from_name("mode", "rl") == SetMode(Modality.RL) and from_name("new_run", "x") == NewRun("x")
    assert [from_name(n, "ignored") for n in ("pause", "resume", "reset")] == [Pause(), Resume(), Reset()]
    assert from_name("switching", "budget") == SetSwitching("budget")
    with pytest.raises(ValueError, match="unknown command 'jump'"):
        from_name("jump")
    with pytest.raises(ValueError, match=r"mode must be one of \['demonstration', "):
        from_name("mode", Modality.RL)  # the wire's strings only
    sim, _ = make_sim(store)
    sim.tick()
    assert sim.submit(SetMode(Modality.AUTONOMOUS))["mode"] == "autonomous"
    assert sim.submit(Pause())["paused"] and not sim.command("resume")["paused"]
    with pytest.raises(ValueError, match="advantage switching needs a critic"):
        sim.submit(SetSwitching("advantage"))  # refused before it is queued
    with pytest.raises(TypeError, match="not a sim command"):
        sim.submit("reset")
    sim.stop()
    assert [(e.mode, e.outcome) for e in store.episodes(sim.run_id)] == [("demonstration", "aborted")]


def test_budget_switching_runs_the_whole_cycle_and_logs_each_switch(store):
    sim, control = make_sim(store, mode="demonstration", switching="budget")
    sim.switching = type(sim.switching)(demonstration_episodes=1, intervention_episodes=1, evaluation_episodes=1)
    events = []
    sim.add_listener(events.append)
    fly_with_pilot(sim, control, 1600, takeover=lambda t: False)  # the pilot demonstrates, then lets go
    sim.stop()
    modes = [e.mode for e in store.episodes(sim.run_id)]  # the last (RL) one is cut by stop()
    assert modes[:4] == ["demonstration", "intervention", "evaluation", "rl"], modes
    log = store.switches(sim.run_id)
    assert [(s.from_mode, s.to_mode, s.episode_index) for s in log] == [
        ("demonstration", "intervention", 1), ("intervention", "evaluation", 2), ("evaluation", "rl", 3)]
    assert all(s.reason.startswith("budget: 1 ") for s in log)
    # listeners saw every state someone acted on: per episode, its first obs then one per step
    obs_events = [e for e in events if e["type"] == "obs"]
    ends = [e for e in events if e["type"] == "episode_end"]
    assert [e["mode"] for e in ends][:3] == modes[:3]
    first = [e for e in obs_events if e["episode"] == 0]
    assert first[0]["new_episode"] and first[0]["t"] == 0
    # a demonstration's first state is announced again while it waits for the person's first move
    assert all(e["t"] == 0 for e in first if e["waiting"])
    ts = [e["t"] for e in first if not e["waiting"]]
    assert sorted(set(ts) | {0}) == list(range(ends[0]["steps"])) and ts == sorted(ts) and len(set(ts)) == len(ts)
    # the terminal state is not announced (nobody acts on it)
    assert all(len(e["obs"]) == 15 and len(e["proposal"]) == 4 for e in obs_events)


def test_agent_explores_in_evaluation_and_rl_only(store):
    sim, control = make_sim(store, mode="rl", history=0)  # k = 0: the actor's input is the stored obs
    for _ in range(20):
        sim.tick()
    sim.command("mode", "autonomous")  # aborts (and commits) the RL episode
    for _ in range(20):
        sim.tick()
    sim.command("reset")
    assert sim.writer.flush()
    actor = sim._actor
    by_mode = {e.mode: store.steps(e.id) for e in store.episodes(sim.run_id)}
    gap = {m: [np.abs(s.action - actor.act(s.obs)).max() for s in steps] for m, steps in by_mode.items()}
    assert len(gap["rl"]) == 20 and np.mean(gap["rl"]) > 0.02  # sigma 0.1 on four axes
    assert all(s.action.tolist() == s.agent_action.tolist() for s in by_mode["rl"])  # flown = proposal
    assert len(gap["autonomous"]) == 20 and max(gap["autonomous"]) < 1e-6
    sim.stop()


def test_budget_switching_moves_from_demonstrations_to_interventions(store):
    sim, control = make_sim(store, mode="demonstration", switching="budget")
    sim.switching = type(sim.switching)(demonstration_episodes=1, intervention_episodes=1)
    fly_with_pilot(sim, control, 500)
    sim.stop()
    modes = [e.mode for e in store.episodes(sim.run_id) if e.outcome != "aborted"]
    assert modes[:2] == ["demonstration", "intervention"]


def test_a_store_that_refuses_steps_makes_the_dropped_count_rise_not_vanish(store, monkeypatch, caplog):
    # The input's clock stands still, so a slow tick on a busy machine never makes the sticks
    # stale (which would skip a step), and no time-based flush commits the steps early.
    control = ControlState(clock=lambda: 100.0)
    sim = SimLoop(store, control, SimConfig(mode="demonstration"))
    sim.writer.backoff_s = 0.0  # retry at once: the test need not wait out the backoff
    sim.recorder.flush_every_s = float("inf")
    for i in range(3):
        control.submit(human_msg([0, 0, 0, 0.5], seq=i))
        sim.tick()

    def refuse(*args, **kw):
        raise RuntimeError("disk full")

    monkeypatch.setattr(store, "add_steps", refuse)
    with caplog.at_level(logging.WARNING, logger="col.sim"):
        sim.recorder.flush()
        assert sim.writer.flush()
    assert sim.writer.errors == StoreWriter.ATTEMPTS and sim.writer.last_error == "RuntimeError: disk full"
    assert sim.stats()["dropped_writes"] == 1 and sim.state()["dropped_writes"] == 1
    warning = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warning == ["dropped a store write after 5 attempts: 3 steps (t = 0..2) of episode id 1 (1 dropped so "
                       "far; last error RuntimeError: disk full)"]
    monkeypatch.undo()  # the store is back: later writes go through
    sim.label("good")
    sim.stop()
    ep = store.episodes(sim.run_id)[0]
    assert ep.outcome == "aborted" and ep.n_steps == 3 and store.steps(ep.id) == []
    assert len(store.labels(ep.id)) == 1 and sim.stats()["dropped_writes"] == 1


def test_closing_a_writer_that_is_still_retrying_says_what_is_left(caplog):
    class Refusing:
        def end_episode(self, *args, **kw):
            raise RuntimeError("database is locked")

    writer = StoreWriter(Refusing(), backoff_s=0.05)  # five attempts: 0.75 s
    ref = EpisodeRef()
    writer.end_episode(ref, outcome="landed")
    writer.end_episode(ref, outcome="aborted")
    while writer.errors == 0:  # the first is being retried
        time.sleep(0.01)
    with caplog.at_level(logging.WARNING, logger="col.sim"):
        writer.close(timeout=0.1)
    assert "still retrying after 0.1 s: 1 queued writes are lost" in caplog.text  # the second end
    writer.close()
    assert writer.dropped == 2 and "dropped a store write after 5 attempts: the end of episode id None" in caplog.text


def test_the_loop_thread_steps_paced_by_the_clock_and_reports_its_timing(store):
    sim, control = make_sim(store, mode="autonomous")
    started = time.perf_counter()
    sim.start()
    deadline = time.monotonic() + 60
    while sim.stats()["ticks"] < 10 and time.monotonic() < deadline:  # it steps by itself
        time.sleep(0.05)
    st = sim.stats()
    elapsed = time.perf_counter() - started
    sim.stop()
    assert st["ticks"] >= 10, st
    # paced, never bursting: tick k starts no earlier than k periods after the start, however
    # loaded the machine (a slow one only gives fewer ticks; its rate is `col bench serve`'s)
    assert st["ticks"] <= elapsed / sim.timer.dt + 2, (st, elapsed)
    assert st["rtf"] > 0 and st["jitter_p99_s"] >= 0 and st["compute_p99_s"] >= 0 and st["overruns"] >= 0
    stopped = sim.stats()["ticks"]
    time.sleep(0.3)
    assert sim.stats()["ticks"] == stopped  # stop() stopped the loop thread


def test_a_published_checkpoint_changes_the_agents_proposal(store, tmp_path):
    from col_core.learn.bc import BC, BCConfig

    loaded = {}

    def loader(path):
        state = torch.load(path, weights_only=False)
        bc = BC(15, 4, BCConfig.realtime(), seed=1)
        bc.load_state_dict(state)
        loaded["path"] = path
        return bc.actor, state

    control = ControlState()
    sim = SimLoop(store, control, SimConfig(mode="autonomous", checkpoint_poll_s=0.02, history=0), loader=loader)
    sim.tick()
    obs = np.zeros(15, dtype=np.float32)
    p0 = sim._actor.act(obs)
    bc = BC(15, 4, BCConfig.realtime(), seed=7)
    with torch.no_grad():
        for prm in bc.actor.parameters():
            prm.add_(0.5)
    path = tmp_path / "v1.pt"
    torch.save(dict(bc.state_dict(), version=1, data_time=time.time()), path)
    store.add_checkpoint(run_id=sim.run_id, version=1, path=str(path), n_samples=10, data_time=time.time(), metrics={})
    deadline = time.time() + 30  # the file loads off the loop thread
    while sim.policy_version != 1 and time.time() < deadline:
        time.sleep(0.05)
        sim.tick()
    sim.stop()
    assert sim.policy_version == 1 and loaded["path"] == str(path)
    assert not np.allclose(sim._actor.act(obs), p0)


def test_worker_round_trip_human_samples_to_the_agents_new_proposal(store, tmp_path):
    """Human samples in -> the real worker process publishes -> the sim's agent flies it."""
    from app.worker import WorkerSupervisor

    sim, control = make_sim(store, mode="demonstration", checkpoint_poll_s=0.05)
    sim.tick()
    probe = sim.features().copy()  # the agent's input (the run's history features)
    before = sim._actor.act(probe)
    sup = WorkerSupervisor(store.url, sim.run_id, tmp_path / "ckpt")
    sup.start()
    try:
        beat = tmp_path / "ckpt" / "worker.json"
        deadline = time.time() + 60  # a worker that has started (torch imported) and waits for data
        while time.time() < deadline and not (beat.exists() and '"idle"' in beat.read_text()):
            time.sleep(0.1)
        fly_with_pilot(sim, control, 60)
        sim.recorder.flush()  # commit the segment now (as a hand-over or episode end would)
        assert sim.writer.flush()
        deadline = time.time() + 60
        while sim.policy_version is None and time.time() < deadline:
            time.sleep(0.05)
            sim.tick()
    finally:
        sup.stop()
        sim.stop()
    assert sim.policy_version is not None, "no policy version reached the sim"
    assert not np.allclose(sim._actor.act(probe), before)
    # the latency is measured (printed here; `col bench serve` reports its median, not asserted)
    assert sim.policy_latency_s is not None
    print(f"\nsamples committed -> agent flying the new policy: {sim.policy_latency_s:.3f} s")


def test_live_labels_in_evaluation_mode_cover_the_window_before_the_press(store):
    from app.sim import LIVE_WINDOW_S

    sim, control = make_sim(store, mode="evaluation")
    for _ in range(30):
        sim.tick()
    assert sim.state()["controller"] == "agent"
    sim.label("good", client_id="press-1")
    sim.label("good", client_id="press-1")  # a retried message is stored once
    for _ in range(5):
        sim.tick()
    sim.label("bad", client_id="press-2")
    with pytest.raises(ValueError):
        sim.label("meh")
    sim.stop()
    ep = store.episodes(sim.run_id)[0]
    labels = sorted(store.labels(ep.id), key=lambda lab: lab.t_end)
    assert [lab.label for lab in labels] == ["good", "bad"]
    hz = 10.5
    assert labels[0].t_end == 29 - round(LIVE_WINDOW_S[0] * hz)
    assert labels[0].t_start == 29 - round(LIVE_WINDOW_S[1] * hz)
    assert labels[1].t_end - labels[0].t_end == 5
    assert all(lab.source == "live" for lab in labels)
