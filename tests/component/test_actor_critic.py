"""The worker's actor-critic phase (evaluation and RL stages, live): data from the store, the
phase switch, publishing, labels into R_H, resume after a restart."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import torch

from app.actor_critic import ActorCriticPhase
from app.control import ControlState
from app.sim import SimConfig, SimLoop
from app.store import Store
from app.worker import LiveTrainer, WorkerConfig, load_checkpoint
from col_core.pilots import QuadrotorPilot
from tests.helpers import TINY_ACTOR_CRITIC as TINY
from tests.helpers import human_msg, scored_episode

pytestmark = pytest.mark.timeout(180)
torch.set_num_threads(1)  # as the worker process does: its updates share the cores with the sim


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
    pre = _wait(lambda: next((c for c in store.checkpoints(run) if "ac_updates" in c.metrics), None))
    final = _wait(lambda: next((c for c in store.checkpoints(run) if c.version > pre.version
                                and c.metrics.get("labels_learned", 0) > 0 and c.metrics["final"]), None))
    assert pre.version < final.version
    actor, meta = load_checkpoint(final.path)  # the sim can fly it
    assert meta["algo"] == "CoL" and meta["stage"] == "actor-critic"
    n_labels = len(store.labels_for_run(run))
    assert n_labels >= 2 and final.metrics["labels_learned"] == n_labels
    updates = final.metrics["ac_updates"]
    assert updates >= TINY.col.pretrain_steps
    stop.set()
    t.join(10)
    # a restarted worker resumes the phase: no new pre-training, updates continue
    stop2 = threading.Event()
    worker2 = LiveTrainer(Store(url), cfg, stop2)
    t2 = threading.Thread(target=worker2.run, daemon=True)
    t2.start()
    _fly(sim, sim.control, "rl", 600)
    later = _wait(lambda: next((c for c in store.checkpoints(run) if c.version > final.version
                                and c.metrics.get("final") and c.metrics["ac_updates"] > updates), None))
    assert worker2.phase is not None and worker2.phase.pretrained
    assert later.metrics["expert_samples"] == final.metrics["expert_samples"]  # RL adds no human data
    stop2.set()
    t2.join(10)
    sim.stop()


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
    assert np.isfinite(row.value) and store.latest_metric(run, "advantage_states").value > 50
    critic = worker.phase
    assert critic is not None and len(critic.expert) > 50 and not critic.pretrained
    _fly(sim, sim.control, "evaluation", 300)
    _wait(lambda: next((c for c in store.checkpoints(run) if "ac_updates" in c.metrics), None))
    assert worker.phase is critic  # the advantage critic became the actor-critic phase
    stop.set()
    t.join(10)
    sim.stop()


# ---------------------------------------------------------------------------- version selection


def test_worker_reverts_to_the_kept_version_and_resumes_the_selection(tmp_path):
    from col_core.learn.bc import BC, BCConfig

    url = f"sqlite:///{tmp_path / 'col.db'}"
    store = Store(url)
    run = store.create_run(name="t", env_id="col/QuadrotorLanding-v0", config={})
    settings = replace(TINY, select_block=1, select_tolerance=0.0)
    cfg = WorkerConfig(url, run, tmp_path / "ckpt", actor_critic=settings)
    worker = LiveTrainer(store, cfg)
    ph = worker.phase = ActorCriticPhase(settings, seed=0, bc_actor=BC(15, 4, BCConfig.realtime(), seed=0).actor.state_dict())
    ph.pretrained = True
    ph.selection.start(worker.version + 1, ph.actor_state())
    worker._publish_ac("pretrained")
    first = store.latest_checkpoint(run)
    assert first.version == 1 and first.metrics["champion_version"] == 1.0
    worker._select(scored_episode(version=1, ret=0.9))  # the first champion's record; the learner is next
    with torch.no_grad():  # stand-in for the learner's updates: the candidate differs
        for p in ph.algo.actor.parameters():
            p.add_(0.1)
    worker._select(scored_episode(version=1, ret=0.9))  # v1 is no longer on trial: ignored
    assert store.latest_checkpoint(run).version == 2
    assert read_phase(store, run) == "candidate"
    worker._select(scored_episode(version=2, ret=0.3))  # worse than the kept 0.9: back to v1's weights
    v3 = store.latest_checkpoint(run)
    assert v3.version == 3 and read_phase(store, run) == "reverted"
    a1, _ = load_checkpoint(first.path)
    a3, _ = load_checkpoint(v3.path)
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

    return read_checkpoint(store.latest_checkpoint(run).path)["phase"]
