"""Observation history through the live stack: one k per run, the sim's agent input equal to the
features the worker rebuilds from the store, refusal of a checkpoint trained with another k."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
import torch

from app.actor_critic import ActorCriticPhase, ActorCriticSettings, episode_data
from app.control import ControlState
from app.sim import SimConfig, SimLoop
from app.store import StepRecord, Store
from app.worker import STD_FLOOR, LiveTrainer, WorkerConfig, obs_scales, run_history, std_floor
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import checkpoint, read_checkpoint, save_checkpoint
from col_core.learn.history import History
from col_core.pilots import QuadrotorPilot
from tests.helpers import episode_row, human_msg

pytestmark = pytest.mark.timeout(120)
ENV_ID = "col/QuadrotorLanding-v0"


@pytest.fixture
def store(tmp_path):
    s = Store(f"sqlite:///{tmp_path / 'col.db'}")
    yield s
    s.close()


from col_core.envs.quadrotor import CONTROL_HZ  # noqa: E402
from col_core.learn.delay import reaction_steps, shifted_pairs  # noqa: E402


def _trainer(store, run, tmp_path, **kw) -> LiveTrainer:
    return LiveTrainer(store, WorkerConfig("unused", run, tmp_path / "ck", **kw))


# ---------------------------------------------------------------------------- (a) sim == worker
def test_the_sim_flies_on_the_features_the_worker_rebuilds_from_the_store(store, tmp_path):
    sim = SimLoop(store, ControlState(), SimConfig(mode="intervention", history=2))
    seen: dict[tuple[int, int], np.ndarray] = {}  # (episode index, t) -> the agent's input there

    def on_event(e):
        if e["type"] == "obs":  # the state about to be acted on: the buffer holds its features
            seen[(e["episode"], e["t"])] = sim.features().copy()

    sim.add_listener(on_event)
    sim.tick()  # creates the run (k = 2 recorded in its config) and flies its first step
    run = sim.run_id
    assert store.get_run(run).config["history"] == 2 and sim.run_history == History(2, 15, 4)
    trainer = _trainer(store, run, tmp_path)
    assert trainer.history == History(2, 15, 4)
    pilot, seq = QuadrotorPilot(), 0
    held = lambda i: 6 <= i < 20 or 27 <= i < 33  # two take-overs after agent steps
    for episode in range(2):
        pilot.reset()
        for i in range(40):
            axes = np.clip(pilot.act(sim.episode.obs), -1, 1) if sim.episode is not None else np.zeros(4)
            seq += 1
            sim.control.submit(human_msg(axes, held(i), seq=seq))
            sim.tick()
            if i % 9 == 8:  # the worker polls while the episode is being written, segment by segment
                sim.recorder.flush()
                assert sim.writer.flush()
                trainer.poll_store()
        sim.command("reset")  # a second episode: the buffer starts again from its first state
    assert sim.writer.flush()
    trainer.poll_store()
    sim.stop()

    episodes = [e for e in store.episodes(run) if e.n_steps]
    assert len(episodes) >= 2
    want_dh, want_act, history = [], [], trainer.history
    d = reaction_steps(trainer.cfg.actor_critic.delay_compensation, CONTROL_HZ)
    assert d == 3
    for e in episodes:
        steps = store.steps(e.id)
        feats = episode_data(e, steps, history).obs  # the actor-critic's rebuild
        assert feats.shape == (len(steps), history.feature_dim)
        for s, f in zip(steps, feats):
            np.testing.assert_array_equal(f, seen[(e.index, s.t)])
        # D_H pairs step t's features with the person's action d steps later, within a take-over
        human = np.array([s.controller == "human" for s in steps])
        src, dst = shifted_pairs(np.zeros(len(steps), int), human, d)
        want_dh += [feats[i] for i in src]
        want_act += [steps[j].action for j in dst]
        # the proposal stored at each step is the actor's output on those features
        np.testing.assert_allclose(np.stack([s.agent_action for s in steps]),
                                   np.stack([sim._actor.act(f) for f in feats]), atol=1e-6)
        # past observations are this episode's: the first step is the fill rule's
        np.testing.assert_array_equal(feats[0], history.episode_features(steps[0].obs[None], np.zeros((0, 4)))[0])
    # D_H, built incrementally from the feed (chunks cut inside take-overs), is those pairs in order
    assert 20 < len(want_dh) < sum(e.human_steps for e in episodes)
    np.testing.assert_array_equal(trainer.obs, np.stack(want_dh))
    np.testing.assert_allclose(trainer.act, np.stack(want_act), atol=1e-7)
    # ... and a worker that reads it all at once (a restart) gets the same
    again = _trainer(store, run, tmp_path)
    again.poll_store()
    np.testing.assert_array_equal(again.obs, trainer.obs)


# ---------------------------------------------------------------------------- (b) another k is refused
def _publish(store, run, tmp_path, version, k, shift):
    h = History(k, 15, 4)
    bc = BC(h.feature_dim, 4, BCConfig.realtime(), seed=version)
    with torch.no_grad():
        for p in bc.actor.parameters():
            p.add_(shift)
    path = tmp_path / f"v{version}.pt"
    save_checkpoint(path, checkpoint(bc, h, version=version, run_id=run, n_samples=1, last_step_id=0,
                                     data_time=time.time(), time=time.time()))
    store.add_checkpoint(run_id=run, version=version, path=str(path), n_samples=1, data_time=time.time(), metrics={})
    return bc.actor


def _tick_until(sim, cond, timeout=30.0):
    deadline = time.time() + timeout
    while not cond() and time.time() < deadline:
        time.sleep(0.03)
        sim.tick()
    return cond()


def test_a_checkpoint_with_another_history_is_refused_and_the_old_policy_keeps_flying(store, tmp_path, caplog):
    sim = SimLoop(store, ControlState(), SimConfig(mode="autonomous", checkpoint_poll_s=0.02, history=1))
    sim.tick()
    run = sim.run_id
    v1 = _publish(store, run, tmp_path, 1, k=1, shift=0.3)
    assert _tick_until(sim, lambda: sim.policy_version == 1)
    assert sim.state()["policy_history"] == 1 and sim.state()["policy_error"] is None
    with caplog.at_level(logging.ERROR, logger="col.sim"):
        _publish(store, run, tmp_path, 2, k=0, shift=-0.3)  # trained on bare observations
        assert _tick_until(sim, lambda: sim.state()["policy_rejected_version"] == 2)
        for _ in range(5):
            sim.tick()
    st = sim.state()
    assert st["policy_version"] == 1 and st["history"] == 1 and st["policy_history"] == 1
    assert "k=0" in st["policy_error"] and "k=1" in st["policy_error"]
    assert any("not flying checkpoint v2" in r.getMessage() for r in caplog.records)
    f = sim.features()
    np.testing.assert_allclose(sim._actor.act(f), v1.act(f), atol=1e-6)  # still v1
    assert sim._proposal(sim.episode.obs).tolist() == v1.act(f).tolist()
    # a later version of the run's k flies, and the error is cleared
    v3 = _publish(store, run, tmp_path, 3, k=1, shift=0.1)
    assert _tick_until(sim, lambda: sim.policy_version == 3)
    assert sim.state()["policy_error"] is None
    np.testing.assert_allclose(sim._actor.act(sim.features()), v3.act(sim.features()), atol=1e-6)
    _publish(store, run, tmp_path, 4, k=2, shift=0.0)  # the newest has another k
    sim.stop()
    # flying the run again (a restarted server): the newest file is refused at start too
    sim2 = SimLoop(store, ControlState(), SimConfig(mode="autonomous", checkpoint_poll_s=0.02, history=0))
    sim2.start(run_id=run)
    try:
        assert sim2.run_history.k == 1  # the run's own k, not the server's default
        st = sim2.state()
        assert st["policy_version"] is None and st["policy_rejected_version"] == 4 and "k=2" in st["policy_error"]
    finally:
        sim2.stop()
    # the worker does not resume from it either
    trainer = _trainer(store, run, tmp_path)
    assert trainer._latest_state()["version"] == 3


def test_a_run_without_a_history_entry_is_k0(store):
    run = store.create_run(name="old", env_id=ENV_ID, config={"gusts": True})
    assert run_history(store.get_run(run)) == History(0, 15, 4)
    sim = SimLoop(store, ControlState(), SimConfig(mode="autonomous", history=3))
    sim._use_run(run)
    sim.tick()
    assert sim.state()["history"] == 0
    np.testing.assert_array_equal(sim.features(), sim.episode.obs)  # k = 0: the bare observation
    sim.stop()


# ---------------------------------------------------------------------------- (c) D_H after a take-over
def _records(ts, controller, actions):
    return [StepRecord(t=t, wall_time=time.time(), obs=np.full(15, t, np.float32), action=a,
                       agent_action=np.full(4, -0.9, np.float32), controller=controller, reward=0.0,
                       terminated=False, truncated=False, handover=t == ts[0] and t > 0,
                       mj_state=np.zeros(3), gust=None) for t, a in zip(ts, actions)]


def test_the_workers_demonstrations_after_a_takeover_carry_the_agent_steps_before_it(store, tmp_path):
    run = store.create_run(name="t", env_id=ENV_ID, config={"history": 2})
    ep = store.start_episode(run_id=run, index=0, mode="intervention", seed=0, model_hash="hash", policy_version=None)
    agent_a = [np.full(4, -0.1 * (t + 1), np.float32) for t in range(5)]
    human_a = [np.full(4, 0.5, np.float32)] * 3
    trainer = _trainer(store, run, tmp_path, actor_critic=ActorCriticSettings(delay_compensation=0.0))  # the seed's pairs: the features' test
    store.add_steps(episode_id=ep, steps=_records(range(5), "agent", agent_a))  # the agent flies t = 0..4
    assert trainer.poll_store() == 0 and len(trainer.obs) == 0  # no D_H yet, but the past is kept
    store.add_steps(episode_id=ep, steps=_records(range(5, 8), "human", human_a))  # the take-over at t = 5
    assert trainer.poll_store() == 3
    first = trainer.obs[0]  # the take-over step: [o5, o4, o3, a4, a3]
    h = trainer.history
    assert first.shape == (h.feature_dim,) == (3 * 15 + 2 * 4,)
    np.testing.assert_array_equal(first[:45], np.concatenate([np.full(15, 5.0), np.full(15, 4.0), np.full(15, 3.0)]))
    np.testing.assert_array_equal(first[45:], np.concatenate([agent_a[4], agent_a[3]]))
    np.testing.assert_array_equal(trainer.obs[1][45:], np.concatenate([human_a[0], agent_a[4]]))
    np.testing.assert_array_equal(trainer.act, np.stack(human_a))
    assert trainer.last_human_id == store.human_samples(run)[0] and trainer.pending()
    # the actor-critic's rebuild of the same episode gives the same rows
    ep_data = episode_data(store.get_episode(ep), store.steps(ep), h)
    np.testing.assert_array_equal(ep_data.obs[ep_data.human], trainer.obs)
    # an episode that starts with a human step: the fill rule (o_0 repeated, zero actions)
    ep2 = store.start_episode(run_id=run, index=1, mode="demonstration", seed=1, model_hash="hash", policy_version=None)
    store.add_steps(episode_id=ep2, steps=_records([0], "human", human_a[:1]))
    assert trainer.poll_store() == 1
    np.testing.assert_array_equal(trainer.obs[-1], np.concatenate([np.zeros(45), np.zeros(8)]))
    # agent steps arriving alone leave D_H (and what is pending) unchanged
    before = trainer.last_human_id
    store.add_steps(episode_id=ep2, steps=_records([1, 2], "agent", agent_a[:2]))
    assert trainer.poll_store() == 0 and trainer.last_human_id == before and len(trainer.obs) == 4
    # input scales on features: the observation floor per observation, 0.2 per past axis
    floor = std_floor(h, h.feature_dim)
    np.testing.assert_array_equal(floor[:45], np.tile(STD_FLOOR, 3))
    np.testing.assert_array_equal(floor[45:], np.full(8, 0.2, np.float32))
    assert (obs_scales(trainer.obs, h)[1] >= floor).all()
    # every version says its history; the actor-critic's buffers take the same features
    assert trainer.bc.obs_dim == h.feature_dim
    trainer._chunk(trainer.bc.config, 3)
    trainer._publish("final")
    state = read_checkpoint(store.latest_checkpoint(run).path)
    assert state["history"] == h.to_dict() and state["obs_dim"] == h.feature_dim
    phase = ActorCriticPhase(ActorCriticSettings(delay_compensation=0.0), seed=0,  # the seed's pairs, as above
                             bc_actor=trainer.bc.actor.state_dict(), history=h)
    phase.add_episode(ep_data)
    assert phase.expert.obs_dim == phase.agent.obs_dim == phase.data.obs_dim == h.feature_dim
    # (the last step of the open episode has no next state): 2 human transitions, 7 executed + the
    # 2 overridden proposals, each at its take-over step's features
    assert len(phase.expert) == 2 and len(phase.agent) == 7 + 2 and phase.data.count("override") == 2
    assert phase.state_dict()["history"] == h.to_dict()
    with pytest.raises(ValueError, match="history k=2"):
        phase.add_episode(episode_data(episode_row(99, "intervention"), store.steps(ep)))  # k = 0 rows
