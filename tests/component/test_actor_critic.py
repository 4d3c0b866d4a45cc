"""The worker's actor-critic phase (evaluation and RL stages, live): data from the store, the
phase switch, publishing, labels into R_H, resume after a restart."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import torch

from app.actor_critic import (ActorCriticPhase, ActorCriticSettings, EpisodeData, VersionSelection, episode_data,
                              episode_score, stored_rewards)
from app.control import ControlState
from app.sim import SimConfig, SimLoop
from app.store import Store
from app.worker import LiveTrainer, WorkerConfig, load_checkpoint
from col_core.learn.reward import stored_label_credit
from col_core.pilots import QuadrotorPilot
from tests.helpers import human_msg

pytestmark = pytest.mark.timeout(180)
torch.set_num_threads(1)  # as the worker process does: its updates share the cores with the sim
TINY = ActorCriticSettings(refit_steps=20, updates_per_step=0.2,
                           reward=replace(ActorCriticSettings().reward, fit_steps=30))
TINY = replace(TINY, col=replace(TINY.col, pretrain_steps=30, batch_size=32), select_block=0)


def test_stored_label_credit_spreads_a_press_and_weighs_replay_ranges():
    target, weight = stored_label_credit([(2, 5, 1.0, "live"), (4, 9, -1.0, "replay")], 8, replay_weight=0.5)
    np.testing.assert_allclose(weight, [0, 0, 0.25, 0.25, 0.75, 0.75, 0.5, 0.5])
    np.testing.assert_allclose(target, [0, 0, 1, 1, (0.25 - 0.5) / 0.75, (0.25 - 0.5) / 0.75, -1, -1])
    assert stored_label_credit([(9, 12, 1.0, "live")], 8)[1].sum() == 0  # past the end: nothing
    with pytest.raises(ValueError):
        stored_label_credit([], 3, replay_weight=-1)


def _steps(controllers, terminated_last=True):
    n = len(controllers)
    return [{"obs": np.full(15, i, np.float32), "action": np.full(4, 0.5, np.float32),
             "agent_action": np.full(4, -0.5, np.float32), "controller": c,
             "terminated": terminated_last and i == n - 1} for i, c in enumerate(controllers)]


def test_episode_data_links_steps_and_drops_a_cut_last_step():
    ep = episode_data({"id": 1, "mode": "intervention"}, _steps(["agent", "human", "human", "agent"]))
    np.testing.assert_array_equal(ep.next_obs[:3, 0], [1, 2, 3])
    assert ep.valid.all() and ep.done.tolist() == [0, 0, 0, 1]
    cut = episode_data({"id": 2, "mode": "rl"}, _steps(["agent"] * 3, terminated_last=False))
    assert cut.valid.tolist() == [True, True, False]
    # R_I: the overridden proposals (d = |0.5 - -0.5| * 2 / 4 = 0.5) and the agent step before them
    r_exec, r_prop = stored_rewards(ep, window_s=1.0)
    np.testing.assert_allclose(r_prop, [-0.5, -0.5, -0.5, 0.0])
    np.testing.assert_allclose(r_exec, [-0.5, 0.0, 0.0, 0.0])
    assert not stored_rewards(episode_data({"id": 3, "mode": "demonstration"}, _steps(["human"] * 3)))[1].any()


def test_phase_buffers_and_labels():
    from col_core.learn.bc import BC, BCConfig

    bc = BC(15, 4, BCConfig.realtime(), seed=0)
    ph = ActorCriticPhase(TINY, seed=0, bc_actor=bc.actor.state_dict())
    ph.add_episode(episode_data({"id": 1, "mode": "intervention"}, _steps(["agent", "human", "human", "agent"])))
    ph.add_episode(episode_data({"id": 1, "mode": "intervention"}, _steps(["agent"] * 2)))  # same id: ignored
    assert len(ph.expert) == 2 and len(ph.agent) == 4 + 2  # executed steps + the two overridden proposals
    labels = [{"id": 7, "episode_id": 1, "t_start": 0, "t_end": 1, "label": "bad", "source": "live"},
              {"id": 8, "episode_id": 99, "t_start": 0, "t_end": 1, "label": "good", "source": "live"}]
    assert ph.add_labels(labels) == 1  # episode 99 is not known yet: its label waits
    assert ph.add_labels(labels) == 0  # each label once
    assert ph.data.count("evaluation") == 2
    # the actor starts as the BC policy
    obs = np.zeros(15, np.float32)
    np.testing.assert_allclose(ph.algo.act(obs), bc.actor.act(obs), atol=1e-6)


def _fly(sim, control, mode, steps, pilot=None, label_every=None):
    sim.command("mode", mode)
    pilot = pilot or QuadrotorPilot()
    start = sim.episode_count
    for i in range(steps):
        obs = sim.episode.obs if sim.episode is not None else None
        if mode == "demonstration" and obs is not None:
            control.submit(human_msg(np.clip(pilot.act(obs), -1, 1), seq=i))
        sim.tick()
        if label_every and i % label_every == label_every - 1:
            sim.label("good" if i % 2 else "bad", client_id=f"p{i}")
        if sim.episode is not None and sim.episode.index > start and sim.episode.steps == 0:
            break  # one episode flown
    sim.command("reset")
    sim.writer.flush()


def _wait(cond, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        out = cond()
        if out:
            return out
        time.sleep(0.05)
    raise AssertionError("timed out")


def test_worker_enters_the_actor_critic_phase_learns_labels_and_resumes(tmp_path):
    url = f"sqlite:///{tmp_path / 'col.db'}"
    store = Store(url)
    sim = SimLoop(store, ControlState(), SimConfig(gusts=False))
    sim.tick()  # creates the run
    run = sim.run_id
    _fly(sim, sim.control, "demonstration", 600)
    cfg = WorkerConfig(url, run, tmp_path / "ckpt", poll=0.05, publish_every=0.2, actor_critic=TINY)
    stop = threading.Event()
    worker = LiveTrainer(Store(url), cfg, stop)
    t = threading.Thread(target=worker.run, daemon=True)
    t.start()
    _wait(lambda: store.latest_checkpoint(run))  # BC on the demonstration
    assert worker.phase is None
    _fly(sim, sim.control, "evaluation", 600, label_every=15)
    pre = _wait(lambda: next((c for c in store.checkpoints(run) if "ac_updates" in c["metrics"]), None))
    final = _wait(lambda: next((c for c in store.checkpoints(run) if c["version"] > pre["version"]
                                and c["metrics"].get("labels_learned", 0) > 0 and c["metrics"]["final"]), None))
    assert pre["version"] < final["version"]
    actor, meta = load_checkpoint(final["path"])  # the sim can fly it
    assert meta["algo"] == "CoL" and meta["stage"] == "actor-critic"
    n_labels = len(store.labels_for_run(run))
    assert n_labels >= 2 and final["metrics"]["labels_learned"] == n_labels
    updates = final["metrics"]["ac_updates"]
    assert updates >= TINY.col.pretrain_steps
    stop.set()
    t.join(10)
    # a restarted worker resumes the phase: no new pre-training, updates continue
    stop2 = threading.Event()
    worker2 = LiveTrainer(Store(url), cfg, stop2)
    t2 = threading.Thread(target=worker2.run, daemon=True)
    t2.start()
    _fly(sim, sim.control, "rl", 600)
    later = _wait(lambda: next((c for c in store.checkpoints(run) if c["version"] > final["version"]
                                and c["metrics"].get("final") and c["metrics"]["ac_updates"] > updates), None))
    assert worker2.phase is not None and worker2.phase.pretrained
    assert later["metrics"]["expert_samples"] == final["metrics"]["expert_samples"]  # RL adds no human data
    stop2.set()
    t2.join(10)
    sim.stop()


def test_live_advantage_switching_reads_the_workers_estimate():
    from app.sim import LiveAdvantageSwitching
    from col_core.cycle import EpisodeOutcome, Modality

    D, I, E, RL = Modality.DEMONSTRATION, Modality.INTERVENTION, Modality.EVALUATION, Modality.RL
    estimate = {"row": None}
    f = LiveAdvantageSwitching(lambda: estimate["row"], margin=0.05, evaluation_episodes=2)
    h = [EpisodeOutcome(D, True)]
    assert f.next_modality(D, h) is D  # no estimate yet
    estimate["row"] = {"value": -0.01}
    assert f.next_modality(D, h) is D  # within the margin
    estimate["row"] = {"value": -0.2}
    assert f.next_modality(D, h) is I and f.next_modality(I, h) is E
    assert "-0.200" in f.reason(D, h)
    assert f.next_modality(E, [EpisodeOutcome(E, True)]) is E
    assert f.next_modality(E, [EpisodeOutcome(E, True)] * 2) is RL
    assert f.next_modality(RL, h) is RL
    estimate["row"] = {"value": float("nan")}
    assert f.next_modality(D, h) is D


def test_advantage_switching_needs_the_server_started_with_it(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'col.db'}")
    sim = SimLoop(store, ControlState(), SimConfig(switching="manual"))
    with pytest.raises(ValueError, match="--switching advantage"):
        sim.command("switching", "advantage")
    sim.stop()
    sim = SimLoop(store, ControlState(), SimConfig(switching="advantage"))
    assert sim.switching.kind == "advantage" and sim.watcher.read_advantage
    sim.stop()


def test_worker_estimates_the_human_advantage_beside_bc(tmp_path):
    url = f"sqlite:///{tmp_path / 'col.db'}"
    store = Store(url)
    sim = SimLoop(store, ControlState(), SimConfig(gusts=False))
    sim.tick()
    run = sim.run_id
    _fly(sim, sim.control, "demonstration", 600)
    cfg = WorkerConfig(url, run, tmp_path / "ckpt", poll=0.05, publish_every=0.2, actor_critic=TINY, advantage=True)
    stop = threading.Event()
    worker = LiveTrainer(Store(url), cfg, stop)
    t = threading.Thread(target=worker.run, daemon=True)
    t.start()
    row = _wait(lambda: store.latest_metric(run, "human_advantage"))
    assert np.isfinite(row["value"]) and store.latest_metric(run, "advantage_states")["value"] > 50
    critic = worker.phase
    assert critic is not None and len(critic.expert) > 50 and not critic.pretrained
    _fly(sim, sim.control, "evaluation", 300)
    _wait(lambda: next((c for c in store.checkpoints(run) if "ac_updates" in c["metrics"]), None))
    assert worker.phase is critic  # the advantage critic became the actor-critic phase
    stop.set()
    t.join(10)
    sim.stop()


# ---------------------------------------------------------------------------- version selection
def _actor(value: float) -> dict:
    return {"w": torch.full((2,), value)}


def test_version_selection_keeps_a_version_only_on_its_own_episodes():
    sel = VersionSelection(block=2, tolerance=0.05)
    sel.start(1, _actor(1.0))
    assert sel.record(1, 0.8) is None  # the first champion flies its block
    assert sel.record(7, 0.0) is None and sel.record(1, None) is None  # another version, no score: nothing
    assert sel.record(1, 0.6) == "next" and sel.champion_score == pytest.approx(0.7)
    sel.candidate(2, _actor(2.0))
    assert sel.record(2, 0.7) is None
    assert sel.record(2, 0.64) == "next"  # 0.67 >= 0.7 - 0.05: kept
    assert sel.champion == 2 and sel.champion_score == pytest.approx(0.67)
    sel.candidate(3, _actor(3.0))
    sel.record(3, 0.5)
    assert sel.record(3, 0.6) == "revert"  # 0.55 < 0.62
    assert sel.champion == 2 and float(sel.champion_actor["w"][0]) == 2.0
    sel.candidate(4, sel.champion_actor, is_champion=True)  # the champion's weights again, as v4
    assert sel.champion == 4
    sel.record(4, 0.9)
    assert sel.record(4, 0.9) == "next"  # its new episodes join its record
    assert sel.champion_score == pytest.approx((0.7 + 0.64 + 0.9 + 0.9) / 4)
    assert [d["decision"] for d in sel.decisions] == ["champion", "kept", "rejected", "champion"]
    again = VersionSelection(block=2, tolerance=0.05)
    again.load_state_dict(sel.state_dict())
    assert again.state_dict() == sel.state_dict()
    assert sel.metrics()["champion_version"] == 4.0 and sel.metrics()["selection_rejected"] == 1.0
    with pytest.raises(ValueError):
        VersionSelection(block=0, tolerance=0.0)
    with pytest.raises(ValueError):
        ActorCriticSettings(select_tolerance=float("nan"))


def test_version_selection_flies_more_episodes_when_the_difference_is_small():
    sel = VersionSelection(block=2, tolerance=0.0, max_episodes=6, z=1.645)
    sel.start(1, _actor(1.0))
    sel.record(1, 0.9)
    assert sel.record(1, 0.8) == "next"  # the champion's record: 0.9, 0.8
    sel.candidate(2, _actor(2.0))
    sel.record(2, 0.1)
    assert sel.record(2, 0.0) == "revert"  # clearly worse after one block
    assert sel.decisions[-1]["episodes"] == 2
    sel.candidate(3, sel.champion_actor, is_champion=True)
    sel.record(3, 0.85), sel.record(3, 0.85)  # record 0.9, 0.8, 0.85, 0.85
    sel.candidate(4, _actor(4.0))
    decisions = [sel.record(4, x) for x in (0.8, 0.9, 0.86, 0.84)]
    assert decisions == [None, None, None, None]  # within the noise: it keeps flying
    assert sel.record(4, 0.9) is None and sel.record(4, 0.86) == "next"  # at 6 the sign decides: 0.86 >= 0.85
    assert sel.champion == 4 and sel.decisions[-1] == {"version": 4, "score": pytest.approx(0.86), "decision": "kept",
                                                       "champion_score": pytest.approx(0.85), "episodes": 6}
    # the setting reaches the phase, and the old rule is max_episodes = block
    assert VersionSelection(5, 0.0).max_episodes == 5
    with pytest.raises(ValueError):
        ActorCriticSettings(select_z=-1.0)


def _ep(mode="rl", version=1, ret=0.8, human=False, outcome="landed", n=3):
    z = np.zeros((n, 15), np.float32)
    a = np.zeros((n, 4), np.float32)
    return EpisodeData(1, mode, z, a, a, np.full(n, human), z, np.zeros(n, np.float32), np.ones(n, bool),
                       version, ret, outcome)


def test_episode_score_is_the_return_and_zero_after_a_takeover():
    assert episode_score(_ep()) == pytest.approx(0.8)
    assert episode_score(_ep(human=True)) == 0.0  # a person had to take over: the version erred
    assert episode_score(_ep(mode="intervention")) is None
    assert episode_score(_ep(outcome="aborted")) is None
    assert episode_score(_ep(version=None)) is None
    assert episode_score(_ep(ret=float("nan"))) is None


def test_worker_reverts_to_the_kept_version_and_resumes_the_selection(tmp_path):
    from col_core.learn.bc import BC, BCConfig

    url = f"sqlite:///{tmp_path / 'col.db'}"
    store = Store(url)
    run = store.create_run("t", "col/QuadrotorLanding-v0", {})
    settings = replace(TINY, select_block=1, select_tolerance=0.0)
    cfg = WorkerConfig(url, run, tmp_path / "ckpt", actor_critic=settings)
    worker = LiveTrainer(store, cfg)
    ph = worker.phase = ActorCriticPhase(settings, seed=0, bc_actor=BC(15, 4, BCConfig.realtime(), seed=0).actor.state_dict())
    ph.pretrained = True
    ph.selection.start(worker.version + 1, ph.actor_state())
    worker._publish_ac("pretrained")
    first = store.latest_checkpoint(run)
    assert first["version"] == 1 and first["metrics"]["champion_version"] == 1.0
    worker._select(_ep(version=1, ret=0.9))  # the first champion's record; the learner is next
    with torch.no_grad():  # stand-in for the learner's updates: the candidate differs
        for p in ph.algo.actor.parameters():
            p.add_(0.1)
    worker._select(_ep(version=1, ret=0.9))  # v1 is no longer on trial: ignored
    assert store.latest_checkpoint(run)["version"] == 2
    assert read_phase(store, run) == "candidate"
    worker._select(_ep(version=2, ret=0.3))  # worse than the kept 0.9: back to v1's weights
    v3 = store.latest_checkpoint(run)
    assert v3["version"] == 3 and read_phase(store, run) == "reverted"
    a1, _ = load_checkpoint(first["path"])
    a3, _ = load_checkpoint(v3["path"])
    obs = np.linspace(-1, 1, 15).astype(np.float32)
    np.testing.assert_allclose(a3.act(obs), a1.act(obs), atol=1e-6)
    np.testing.assert_allclose(ph.algo.act(obs), a1.act(obs), atol=1e-6)  # the learner restarts from it
    # a restarted worker goes on judging v3 (the selection is in the checkpoint)
    again = LiveTrainer(Store(url), cfg)
    again.resume()
    assert again.ac_resume is not None
    resumed = ActorCriticPhase(settings, seed=0, resume=again.ac_resume)
    assert resumed.selection.testing == 3 and resumed.selection.champion == 3
    assert resumed.selection.champion_scores == [0.9]
    # between judged versions the learner's state is saved aside, and a restart prefers it
    ph.algo.updates += 5  # stand-in for updates after the last judged version
    worker._save_learner()
    third = LiveTrainer(Store(url), cfg)
    third.resume()
    assert third.ac_resume["phase"] == "learner" and third.ac_resume["version"] == 3
    assert ActorCriticPhase(settings, seed=0, resume=third.ac_resume).algo.updates == ph.algo.updates


def read_phase(store, run) -> str:
    from app.worker import read_checkpoint

    return read_checkpoint(store.latest_checkpoint(run)["path"])["phase"]
