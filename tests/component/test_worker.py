"""The live training worker: real subprocesses through ``WorkerSupervisor`` on a SQLite store.

Component tier: each test starts its own worker process (a torch import, a few seconds) and
trains on ~200 steps flown by the scripted pilot; the whole file stays well under a minute.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time

import numpy as np
import pytest
import torch

from app.actor_critic import ActorCriticSettings
from app.store import StepRecord, Store
from app.worker import FIRST_PUBLISH_AFTER, LiveTrainer, WorkerConfig, WorkerSupervisor, load_checkpoint
from col_core.envs.quadrotor.landing import QuadrotorLandingEnv
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import save_checkpoint
from col_core.pilots import QuadrotorPilot
from tests.helpers import worker_checkpoint

pytestmark = pytest.mark.timeout(120)
ENV_ID = "col/QuadrotorLanding-v0"


# ---------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def flight():
    """~420 control steps flown by the scripted pilot: (obs, action, mj_state) per step."""
    env, pilot = QuadrotorLandingEnv(gusts=True), QuadrotorPilot()
    rows, seed = [], 0
    obs, _ = env.reset(seed=seed)
    while len(rows) < 420:
        a = pilot.act(obs)
        rows.append((obs.copy(), a.copy(), np.concatenate([env.data.qpos, env.data.qvel])))
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            seed += 1
            obs, _ = env.reset(seed=seed)
            pilot.reset()
    return rows


@pytest.fixture
def store(tmp_path):
    url = f"sqlite:///{tmp_path / 'col.db'}"
    return Store(url), url


def add_steps(store, episode_id, rows, controller="human", actions=None) -> float:
    """Commit the rows as one segment; returns the newest sample's wall time.

    Agent steps get random actions (nothing may learn from them); ``actions`` overrides all.
    """
    now = time.time()
    rng = np.random.default_rng(len(rows))
    if actions is None:
        actions = [a if controller == "human" else rng.uniform(-1, 1, 4).astype(np.float32) for _, a, _ in rows]
    recs = [StepRecord(t=i, wall_time=now, obs=o, action=actions[i],
                       agent_action=None, controller=controller, reward=0.0, terminated=False,
                       truncated=False, handover=False, mj_state=s, gust=None)
            for i, (o, _, s) in enumerate(rows)]
    store.add_steps(episode_id=episode_id, steps=recs)
    return now


def wait_for(pred, timeout: float, every: float = 0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"condition not met within {timeout} s")


def heartbeat(ckpt_dir):
    try:
        return json.loads((ckpt_dir / "worker.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def new_run(st):
    run = st.create_run(name="test", env_id=ENV_ID, config={})  # no "history" in the config: k = 0 (bare observations)
    return run, st.start_episode(run_id=run, index=0, mode="demonstration", seed=0, model_hash="hash", policy_version=None)


def latest(st, run, pred=lambda ck: True):
    """The run's latest checkpoint if it satisfies ``pred``, else None (for ``wait_for``)."""
    ck = st.latest_checkpoint(run)
    return ck if ck is not None and pred(ck) else None


def mse(actor, obs, act) -> float:
    with torch.no_grad():
        return float(((actor(torch.as_tensor(obs)) - torch.as_tensor(act)) ** 2).sum(-1).mean())


# ---------------------------------------------------------------------------- (a) + (b)
def test_round_trip_learns_the_pilot_and_publishes_new_versions(store, tmp_path, flight):
    st, url = store
    run, ep = new_run(st)
    agent_ep = st.start_episode(run_id=run, index=1, mode="intervention", seed=1, model_hash="hash", policy_version=None)
    ckpt_dir = tmp_path / "ck"
    sup = WorkerSupervisor(url, run, ckpt_dir)
    sup.start()
    try:
        wait_for(lambda: (heartbeat(ckpt_dir) or {}).get("status") == "idle", 30)
        add_steps(st, agent_ep, flight[:50], controller="agent")  # not D_H: must be ignored
        t_data = add_steps(st, ep, flight[:200])
        first = wait_for(lambda: st.latest_checkpoint(run), 60)
        latency = first.created_at - t_data  # printed; `col bench serve` reports the latency, not asserted
        print(f"\nsamples committed -> first checkpoint announced: {latency * 1000:.0f} ms")
        assert first.created_at >= t_data  # announced after the samples it learnt from
        # D_H pairs each step with the person's action 0.3 s (3 steps) later: 200 human steps, 197 pairs
        assert first.version == 1 and first.n_samples == 197

        # a version with a few hundred updates (the whole rule, 2000, is checked in-process below)
        trained = wait_for(lambda: latest(st, run, lambda ck: ck.metrics["updates"] >= 200), 60)
        actor, meta = load_checkpoint(trained.path)
        assert meta["version"] == trained.version and meta["run_id"] == run
        assert meta["n_samples"] == 197 and meta["data_time"] == pytest.approx(t_data)
        obs = np.stack([r[0] for r in flight[:200]])
        act = np.stack([r[1] for r in flight[:200]])
        fresh = BC(15, 4, BCConfig.realtime(), seed=0).actor  # the worker's initial actor
        fresh.set_obs_scaling(actor.obs_mean, actor.obs_std)
        with torch.no_grad():
            moved = (actor(torch.as_tensor(obs)) - fresh(torch.as_tensor(obs))).abs().max()
        assert moved > 0.05
        assert mse(actor, obs, act) < 0.5 * mse(fresh, obs, act)
        names = {m.name for m in st.metrics(run)}
        assert {"loss_bc", "updates", "n_samples", "train_seconds"} <= names

        # (b) more samples later -> a higher version that has learned from them
        t_more = add_steps(st, ep, flight[200:300])
        newer = wait_for(lambda: latest(st, run, lambda ck: ck.n_samples == 297), 60)  # 300 human steps, 297 pairs
        print(f"more samples -> new version announced: {(newer.created_at - t_more) * 1000:.0f} ms")
        assert newer.version > trained.version
        pid = sup.pid
    finally:
        sup.stop()
    assert sup.last_exit_code == 0  # SIGTERM is a clean exit
    assert not sup.alive and sup.restarts == 0
    with pytest.raises(ChildProcessError):  # reaped: no zombie left
        os.waitpid(pid, os.WNOHANG)
    assert heartbeat(ckpt_dir)["status"] == "stopped"


# ---------------------------------------------------------------------------- (c)
def test_killed_worker_is_restarted_and_resumes_without_losing_data(store, tmp_path, flight):
    st, url = store
    run, ep = new_run(st)
    ckpt_dir = tmp_path / "ck"
    sup = WorkerSupervisor(url, run, ckpt_dir, extra_args=("--delay-compensation", "0"))
    sup.start()
    try:
        add_steps(st, ep, flight[:150])
        wait_for(lambda: latest(st, run), 30)
        old_pid = sup.pid
        os.kill(old_pid, signal.SIGKILL)
        wait_for(lambda: sup.last_exit_code is not None, 5)
        assert sup.last_exit_code == -signal.SIGKILL
        before = st.checkpoints(run)  # all that the killed worker announced
        add_steps(st, ep, flight[150:250])  # flown while the worker is down
        wait_for(lambda: sup.restarts == 1 and sup.alive, 5)
        assert sup.pid != old_pid
        after = wait_for(lambda: latest(st, run, lambda ck: ck.n_samples == 250), 30)
        versions = [c.version for c in st.checkpoints(run)]
        assert len(versions) == len(set(versions))
        new = set(versions) - {c.version for c in before}
        assert new and min(new) > max(c.version for c in before)
        _, meta = load_checkpoint(after.path)
        assert meta["last_step_id"] == st.human_samples(run)[0]
        # resumed, not restarted from scratch: the update count went on from the last version
        assert meta["updates"] > max(c.metrics["updates"] for c in before)
        assert sup.restarts == 1
    finally:
        sup.stop()
    assert sup.last_exit_code == 0


# ---------------------------------------------------------------------------- (d)
def test_no_human_samples_no_checkpoint_but_worker_stays_up(store, tmp_path, flight):
    st, url = store
    run, ep = new_run(st)
    add_steps(st, ep, flight[:100], controller="agent")
    ckpt_dir = tmp_path / "ck"
    with WorkerSupervisor(url, run, ckpt_dir) as sup:
        wait_for(lambda: (heartbeat(ckpt_dir) or {}).get("status") == "idle", 30)
        time.sleep(2.0)
        beat = heartbeat(ckpt_dir)["time"]
        wait_for(lambda: (heartbeat(ckpt_dir) or {}).get("time", beat) > beat, 30)  # still beating
        assert st.latest_checkpoint(run) is None and not list(ckpt_dir.glob("v*.pt"))
        assert sup.alive and sup.restarts == 0


# ---------------------------------------------------------------------------- supervisor backoff
def test_supervisor_backs_off_between_restarts(tmp_path):
    sup = WorkerSupervisor("sqlite://", 1, tmp_path / "ck", python="/bin/false")
    waits = []  # the watcher's waits: its polls (POLL_S) and the backoffs before each restart
    halt_wait = sup._halt.wait
    sup._halt.wait = lambda timeout=None: waits.append(timeout) or halt_wait(timeout)
    backoffs = lambda: [w for w in waits if w != sup.POLL_S]
    sup.start()
    wait_for(lambda: len(backoffs()) >= 4, 60)  # exits at once, every time; the 4th exit is reaped
    sup.stop()
    assert backoffs()[:4] == [0.5, 1.0, 2.0, 4.0]  # doubling from BACKOFF_MIN (a fixed delay would repeat 0.5)
    assert sup.restarts == 3 and sup.last_exit_code == 1 and not sup.alive


# ---------------------------------------------------------------------------- (e)
def test_trainer_in_process_resumes_versions_after_the_files(store, tmp_path, flight):
    """A file written but never announced (crash between write and announce) is not reused."""
    st, _ = store
    run, ep = new_run(st)
    add_steps(st, ep, flight[:64])
    save_checkpoint(tmp_path / "ck" / "v7.pt", worker_checkpoint(run_id=run, version=7))
    (tmp_path / "ck" / "v8.pt.tmp").write_bytes(b"half")
    trainer = LiveTrainer(st, WorkerConfig("unused", run, tmp_path / "ck", actor_critic=ActorCriticSettings(delay_compensation=0.0)))
    trainer.resume()
    assert trainer.version == 7 and trainer.pending() and len(trainer.obs) == 64
    assert not (tmp_path / "ck" / "v8.pt.tmp").exists()
    trainer._chunk(trainer.bc.config)
    trainer._publish("final")
    assert not trainer.pending()
    # new data while D_H is small: new input scales, the same policy
    probe = torch.as_tensor(np.stack([r[0] for r in flight[300:340]]))
    with torch.no_grad():
        before, std = trainer.bc.actor(probe), trainer.bc.actor.obs_std.clone()
    add_steps(st, ep, flight[64:200])
    assert trainer.poll_store() == 136 and trainer.scaled_on == 200 and trainer.pending()
    with torch.no_grad():
        assert torch.allclose(trainer.bc.actor(probe), before, atol=1e-5)
    assert not torch.allclose(trainer.bc.actor.obs_std, std)
    assert st.latest_checkpoint(run).version == 8


def _trainer(st, tmp_path, flight, actions):
    run, ep = new_run(st)
    add_steps(st, ep, flight[:64], actions=actions)
    trainer = LiveTrainer(st, WorkerConfig("unused", run, tmp_path / "ck", publish_every=60.0,
                                        actor_critic=ActorCriticSettings(delay_compensation=0.0)))
    trainer.resume()
    return trainer, run


def test_the_rule_stops_after_max_updates_publishing_the_first_version_after_50(store, tmp_path, flight):
    st, _ = store
    actions = np.random.default_rng(0).uniform(-1, 1, (64, 4)).astype(np.float32)  # not learnable
    trainer, run = _trainer(st, tmp_path, flight, actions)
    assert trainer.bc.config == BCConfig.realtime() and trainer.bc.config.max_updates == 2000
    trainer.bc.config = dataclasses.replace(trainer.bc.config, max_updates=120)  # the same rule, shorter
    trainer.train()
    cks = st.checkpoints(run)
    assert [c.metrics["updates"] for c in cks] == [FIRST_PUBLISH_AFTER, 120]  # publish_every is 60 s
    assert [c.metrics["final"] for c in cks] == [0.0, 1.0]
    assert cks[-1].metrics["loss_bc"] >= 0.005 and not trainer.pending()


def test_the_rule_stops_when_the_loss_is_under_the_threshold(store, tmp_path, flight):
    st, _ = store
    trainer, run = _trainer(st, tmp_path, flight, np.zeros((64, 4), np.float32))  # near the initial output
    trainer.train()
    final = st.latest_checkpoint(run)
    assert final.metrics["final"] == 1.0 and final.metrics["loss_bc"] < 0.005
    assert final.metrics["updates"] < 2000


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-s"]))


def test_intermediate_files_of_earlier_workers_count_against_the_cap(store, tmp_path):
    from app.worker import KEEP_INTERMEDIATE

    store, _ = store
    run = store.create_run(name="t", env_id="col/QuadrotorLanding-v0", config={})
    cfg = WorkerConfig("unused", run, tmp_path / "ck", actor_critic=ActorCriticSettings(delay_compensation=0.0))
    state = {"algo": "BC"}

    def publish(trainer, n, final=False):
        for _ in range(n):
            trainer._write_version(state, "final" if final else "intermediate", 0, 1.0, {}, final=final)

    first = LiveTrainer(store, cfg)
    publish(first, 1, final=True)
    publish(first, KEEP_INTERMEDIATE + 2)
    again = LiveTrainer(store, cfg)  # a restarted worker (its files are the run's, not its own)
    again.resume()
    assert again.version == first.version
    publish(again, 3)
    kept = sorted(int(p.stem[1:]) for p in (tmp_path / "ck").glob("v*.pt"))
    assert kept[0] == 1  # the final version is kept
    assert len(kept) == 1 + KEEP_INTERMEDIATE and kept[-1] == first.version + 3
