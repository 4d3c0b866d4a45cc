"""The live trainer: the seed's real-time BC update beside the simulation (SPEC §2).

``python -m app.worker --db URL --run-id N --ckpt-dir DIR`` runs in its own process (one torch
thread, ``nice`` 5, so the 10.5 Hz sim keeps real time on the same cores). It polls the store for
new human-controlled steps; ``D_H`` is every human step of the run, and the store is its only
source of truth, so a restarted worker reloads all of them and loses nothing. On new samples it
applies the seed's rule: minibatches of 64 (uniform over ``D_H``) until the minibatch loss is
below 0.005 or 2000 updates have run (``BCConfig.realtime()``). Samples that arrive while it
trains are folded in (the store is checked between chunks of updates) and the count restarts.

Observation history. A run has one history k (its config in the store, ``run_history``; the
worker reads it there at start, as the sim does): every learner input is ``History(k)``'s
feature vector ``[o_t, o_{t-1}..o_{t-k}, a_{t-1}..a_{t-k}]`` of the episode's stored bare
observations and executed actions (``col_core.learn.history``). A human step of an intervention
episode has agent steps in its past, so the feed is every new step of the run
(``Store.step_feed``), in id order; each episode's features continue from its last k steps
(``_features``; the sim commits an episode's steps in order), and only the human steps join
``D_H``. Every version is written with its history (``col_core.learn.checkpoint.checkpoint``);
a checkpoint of another k in the run's folder is never resumed.

Publishing cadence. The sim should fly what was just taught as soon as possible, without a file
per update. A checkpoint is published (1) ``FIRST_PUBLISH_AFTER`` (50) updates after new data was
folded in, at most one such per ``MIN_PUBLISH_GAP`` s, so a first version that has seen the new
samples reaches the sim ~0.1 s after the worker notices them; (2) every ``publish_every`` s
(0.25) while training goes on; (3) when the rule stops (``phase: "final"``); (4) on SIGTERM if
updates since the last one would be lost. Each is ``<ckpt-dir>/v<version>.pt`` (tmp file +
``os.replace``), then announced with ``Store.add_checkpoint`` and ``Store.add_metrics`` rows.
Versions are monotonic across restarts: a new worker continues after the largest version in
the store or on disk, so even a file written but not announced before a crash is never reused.
Retention: every "final" version (the end of one pass of the rule, the seed's per-update model)
is kept; intermediate versions are deleted once ``KEEP_INTERMEDIATE`` (10) newer ones exist
(those an earlier worker of the run left count too), so a worker training non-stop (4 files/s,
~120 KB each) does not fill the disk, nor do restarts. The store keeps the
row of every version (its metrics stay plotted); resume skips rows whose file is gone.

Observation scaling (``col_core.learn.scaling``). The scales come from ``D_H``: set from the
first samples, then refreshed at each fold-in until they have been computed from
``SCALE_REFRESH_UNTIL`` (2000) samples, and frozen after (late data moves the statistics little,
and a frozen map keeps the optimiser's state meaningful; the count is saved, so a restart does
not refresh them again). A refresh is *function preserving* (``rescale_inputs``), so the policy
the sim flies does not jump; each std is floored (``std_floor``).

The actor-critic phase that follows the BC stage is ``actor_critic_stage.py``; the heartbeat
``<ckpt-dir>/worker.json`` is ``status.py``.
"""

from __future__ import annotations

import io
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from app.actor_critic import ActorCriticPhase, ActorCriticSettings
from app.store.rows import StepFeed
from app.worker.actor_critic_stage import ActorCriticStage
from app.worker.checkpoints import LEARNER_FILE, VERSION_FILE, run_history
from app.worker.status import HEARTBEAT_EVERY, Heartbeat, Task, TaskProgress, WorkerStatus, progress_reporter
from col_core.envs.quadrotor.landing import ACT_DIM, OBS_DIM  # the store's feed
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import (
    CheckpointError,
    checkpoint,
    config_from_dict,
    read_checkpoint,
    require_history,
    save_checkpoint,
)
from col_core.learn.delay import ReactionShift
from col_core.learn.history import HistoryMismatch
from col_core.learn.scaling import obs_scales, rescale_inputs
from col_core.learn.types import Batch

log = logging.getLogger("col.worker")

FIRST_PUBLISH_AFTER = 50
"""Updates between checks of the store, and before the first publish on new data."""
MIN_PUBLISH_GAP = 0.1
"""Seconds between two "new data" publishes (bounds the file rate when data streams in)."""
SCALE_REFRESH_UNTIL = 2000
"""Observation scales are refreshed until they come from at least this many samples."""
KEEP_INTERMEDIATE = 10
"""Intermediate checkpoint files kept on disk (final versions are all kept)."""


def _warm_up(seed: int, obs_dim: int = OBS_DIM) -> None:
    """Pay torch's lazy imports (the optimiser's first construction takes seconds) before data comes."""
    bc = BC(obs_dim, ACT_DIM, BCConfig.realtime(), seed=seed)
    o, a, z = torch.zeros(2, obs_dim), torch.zeros(2, ACT_DIM), torch.zeros(2)
    bc.update(Batch(o, a, z, o, z, torch.ones(2, dtype=torch.bool), torch.ones(2), torch.zeros(2, dtype=torch.long)))
    torch.save(bc.state_dict(), io.BytesIO())


@dataclass(frozen=True)
class WorkerConfig:
    """One worker process."""

    db_url: str
    """SQLAlchemy URL of the store."""
    run_id: int
    """The run whose steps it learns from (a row of the store)."""
    ckpt_dir: Path
    """Where its versions (checkpoints) are written."""
    poll: float = 0.1
    """Seconds between polls of the store when idle (and the least between two while training)."""
    publish_every: float = 0.25
    """Seconds between intermediate checkpoints while training."""
    seed: int = 0
    """Seed of the networks and of the batches."""
    parent_pid: int | None = None
    """Exit when this process is no longer our parent (the server died without stopping us)."""
    actor_critic: ActorCriticSettings = field(default_factory=ActorCriticSettings)
    """The evaluation / RL stages' learner (``actor_critic.py``)."""
    advantage: bool = False
    """Train a critic beside BC and publish the human's advantage (advantage switching)."""

    def __post_init__(self) -> None:
        if self.poll <= 0 or self.publish_every <= 0:
            raise ValueError("poll and publish_every must be > 0")


class LiveTrainer(ActorCriticStage):
    """D_H, the BC learner and the publishing of versions for one run (``run()`` is the loop)."""

    def __init__(self, store, config: WorkerConfig, stop: threading.Event | None = None):
        self.store, self.cfg = store, config
        self.stop = stop or threading.Event()
        self.dir = Path(config.ckpt_dir)
        self._intermediate: list[Path] = []
        self.dir.mkdir(parents=True, exist_ok=True)
        self.history = run_history(store.get_run(config.run_id))
        """The run's observation history (its config in the store): every version is trained on
        these features and says so in its file."""
        self.obs = np.zeros((0, self.history.feature_dim), np.float32)  # D_H's features
        self.act = np.zeros((0, ACT_DIM), np.float32)
        self.last_id, self.data_time = 0, None  # last step id read from the feed (any controller)
        self.last_human_id = 0  # id of the newest human step in D_H
        self.human_seen = 0  # human steps read from the store (D_H: as many pairs less d per stretch)
        self.trained_id = 0  # last human step id that a published version has learned from
        self.shift = ReactionShift(config.actor_critic.delay_steps)
        """Pairs each step with the person's answer d steps later, across feed chunks (the run's
        one delay setting, ``ActorCriticConfig.delay_compensation``: BC's D_H and the
        actor-critic's R_E pair alike)."""
        self._tails: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        """Per episode, its last k raw observations and actions (all of them while fewer than k):
        the past that the features of its next steps need."""
        self.bc: BC | None = None
        self.rng = np.random.default_rng(config.seed)
        self.version = 0
        self.train_seconds = 0.0
        self.loss = math.nan
        self.scaled_on = 0  # how many samples the actor's input scales were computed from
        self._tensors = None
        self._last_publish = -math.inf
        self._since_publish = 0
        self._beat = (-math.inf, None)
        self._rate_mark: tuple[float, int, tuple] = (time.monotonic(), 0, (id(None), id(None)))
        """(when, total updates, which learners) at the heartbeat the updates a second are counted from."""
        self._last_rate: float | None = None
        self.ac_resume: dict | None = None
        self._ended_at: dict[int, float] = {}  # episode id -> when it ended (episodes in the phase)
        self.phase: ActorCriticPhase | None = None
        self._ac_checked = -math.inf

    # ---------------------------------------------------------------- start-up
    def resume(self) -> None:
        """Latest announced checkpoint (if any) + every human sample of the run."""
        for f in self.dir.glob("v*.pt.tmp"):  # a write cut short by a crash
            f.unlink(missing_ok=True)
        self._adopt_intermediate()
        self.version = self._largest_version()
        state = self._latest_state()
        learner = self._learner_state()
        if learner is not None and (state is None or int(learner["version"]) >= int(state["version"])):
            state = learner  # version selection: the learner went on after the last judged version
        if state is not None and state["algo"] == "CoL":
            self.ac_resume = state  # the run is in its actor-critic phase: resume that
            log.info("run %d: resuming the actor-critic phase from v%d", self.cfg.run_id, state["version"])
            state = None
        if state is not None:
            self.bc = BC(int(state["obs_dim"]), int(state["act_dim"]), config_from_dict(BCConfig, state["config"]),
                         seed=self.cfg.seed + self.version)
            self.bc.load_state_dict(state)
            self.trained_id = int(state.get("last_step_id", 0))
            self.train_seconds = float(state.get("train_seconds", 0.0))
            self.loss = float(state.get("loss_bc", math.nan))
            self.scaled_on = int(state.get("scaled_on", 0))
            log.info("resumed run %d from v%d (%d samples)", self.cfg.run_id, state["version"], state["n_samples"])
        if self.bc is None:
            _warm_up(self.cfg.seed, self.history.feature_dim)
        self.poll_store()
        log.info("run %d: %d human samples in the store, history k=%d, next version v%d",
                 self.cfg.run_id, len(self.obs), self.history.k, self.version + 1)

    def _largest_version(self) -> int:
        versions = [int(r.version) for r in self.store.checkpoints(self.cfg.run_id)]
        versions += [int(m.group(1)) for f in self.dir.iterdir() if (m := VERSION_FILE.match(f.name))]
        return max(versions, default=0)

    def _latest_state(self) -> dict | None:
        """The newest announced checkpoint of this run that can be read (older ones if not)."""
        rows = sorted(self.store.checkpoints(self.cfg.run_id), key=lambda r: -int(r.version))
        for row in rows:
            try:
                state = read_checkpoint(row.path)
                require_history(state, self.history, f"checkpoint {row.path}")
            except (CheckpointError, HistoryMismatch) as e:
                log.warning("skipping checkpoint: %s", e)
                continue
            if int(state.get("run_id", -1)) == self.cfg.run_id and ("opt" in state or "actor_opt" in state):
                return state
            log.warning("skipping %s: not a checkpoint of run %d", row.path, self.cfg.run_id)
        return None

    def _learner_state(self) -> dict | None:
        path = self.dir / LEARNER_FILE
        if not path.exists():
            return None
        try:
            state = read_checkpoint(path)
            require_history(state, self.history, f"learner snapshot {path}")
        except (CheckpointError, HistoryMismatch) as e:
            log.warning("ignoring the learner snapshot: %s", e)
            return None
        return state if int(state.get("run_id", -1)) == self.cfg.run_id and state["algo"] == "CoL" else None

    # ---------------------------------------------------------------- data
    def poll_store(self) -> int:
        """Fold new human samples into D_H as history features; returns how many arrived.

        The feed is every new step of the run (``Store.step_feed``: agent steps too, since a
        human step's past may be the agent's), in id order; the features of each episode's new
        steps continue from its tail (``_features``) and only the human steps join D_H."""
        feed = self.store.step_feed(self.cfg.run_id, after_id=self.last_id)
        if len(feed.id) == 0:
            return 0
        feats = self._features(feed)
        self.last_id = int(feed.id[-1])
        human = feed.human
        self.human_seen += int(human.sum())
        # every step goes through the shift (an agent step can be the past a take-over answers)
        pairs = [p for eid, f, a, h in zip(feed.episode_id, feats, feed.action, human)
                 if (p := self.shift.push(int(eid), f, a, bool(h))) is not None]
        n = len(pairs)
        if n == 0:
            return 0
        obs = np.stack([f for f, _ in pairs]).astype(np.float32)
        act = np.stack([a for _, a in pairs]).astype(np.float32)
        if self.bc is not None and (obs.shape[1], act.shape[1]) != (self.bc.obs_dim, self.bc.act_dim):
            raise ValueError(f"run {self.cfg.run_id}: samples of sizes {obs.shape[1]}/{act.shape[1]} do not "
                             f"fit the checkpoint's {self.bc.obs_dim}/{self.bc.act_dim}")
        self.obs = np.concatenate([self.obs, obs]) if len(self.obs) else obs
        self.act = np.concatenate([self.act, act]) if len(self.act) else act
        self.last_human_id = int(feed.id[human][-1])
        self.data_time = max(float(feed.wall_time[human].max()), self.data_time or -math.inf)
        if self.bc is None:
            self.bc = BC(obs.shape[1], act.shape[1], BCConfig.realtime(), seed=self.cfg.seed)
        if self.bc.config.obs_scaling and self.scaled_on < SCALE_REFRESH_UNTIL:
            mean, std = obs_scales(self.obs, self.history)
            if self.bc.updates == 0:
                self.bc.actor.set_obs_scaling(mean, std)  # an untrained net: nothing to preserve
            else:
                rescale_inputs(self.bc.actor, mean, std)
            self.scaled_on = len(self.obs)
        self._tensors = (torch.from_numpy(self.obs), torch.from_numpy(self.act))
        return n

    def _features(self, feed: StepFeed) -> np.ndarray:
        """History features of every step in a feed chunk (``History.episode_features``, so the
        same as the sim's ``HistoryBuffer`` and ``episode_data``). An episode's steps are committed
        in order, so its new steps continue from its tail: the features are computed over
        ``tail + new`` and the rows of the new steps kept (the tail holds the whole episode so
        far while it is shorter than k, so the fill rule at its start holds)."""
        h, k = self.history, self.history.k
        out = np.empty((len(feed.id), h.feature_dim), np.float32)
        ep = feed.episode_id
        starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
        for s, e in zip(starts, np.r_[starts[1:], len(ep)]):
            eid = int(ep[s])
            obs, act = feed.obs[s:e], feed.action[s:e]
            tail = self._tails.get(eid)
            if tail is None:
                tail = self._episode_tail(eid, int(feed.t[s]), int(feed.id[s]))
            o = np.concatenate([tail[0], obs])
            a = np.concatenate([tail[1], act])
            out[s:e] = h.episode_features(o, a)[len(tail[0]):]
            self._tails[eid] = (o[-k:] if k else o[:0], a[-k:] if k else a[:0])
        return out

    def _episode_tail(self, episode_id: int, t: int, before_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The past of an episode first seen at step ``t`` > 0 (not expected: the feed is read
        from the run's first step; kept for robustness): its stored steps before ``before_id``."""
        empty = (np.zeros((0, OBS_DIM), np.float32), np.zeros((0, ACT_DIM), np.float32))
        if t == 0 or self.history.k == 0:
            return empty
        steps = [s for s in self.store.steps(episode_id) if s.id < before_id]
        log.warning("run %d: episode %d first read at step %d; its history is rebuilt from %d stored steps",
                    self.cfg.run_id, episode_id, t, len(steps))
        if not steps:
            return empty
        k = self.history.k
        return (np.stack([s.obs for s in steps[-k:]]).astype(np.float32),
                np.stack([s.action for s in steps[-k:]]).astype(np.float32))

    def _batch(self) -> Batch:
        o, a = self._tensors
        idx = torch.from_numpy(self.rng.integers(0, len(o), size=self.bc.config.batch_size))
        b = len(idx)
        return Batch(o[idx], a[idx], torch.zeros(b), o[idx], torch.zeros(b),
                     torch.ones(b, dtype=torch.bool), torch.ones(b), idx)

    # ---------------------------------------------------------------- training
    def train(self) -> None:
        """The seed's rule on D_H, restarted whenever new samples arrive; publishes on the way."""
        cfg, rule = self.cfg, self.bc.config
        count, fresh, last_poll = 0, True, time.monotonic()
        self._heartbeat(WorkerStatus.TRAINING, force=True)
        while not self.stop.is_set() and self._parent_alive():
            count += self._chunk(rule, min(FIRST_PUBLISH_AFTER, rule.max_updates - count))
            now = time.monotonic()
            if self.loss < rule.loss_threshold or count >= rule.max_updates:
                self._publish("final")
                return
            if now - last_poll >= cfg.poll:
                last_poll = now
                if self.poll_store():
                    count, fresh = 0, True  # the seed's rule starts again on the grown D_H
            gap = now - self._last_publish
            if gap >= cfg.publish_every or (fresh and gap >= MIN_PUBLISH_GAP):
                self._publish("intermediate")
                fresh = False
            self._heartbeat(WorkerStatus.TRAINING)
        if self._since_publish:
            self._publish("stopped")  # SIGTERM: keep what was learned since the last version

    def _chunk(self, rule: BCConfig, limit: int = FIRST_PUBLISH_AFTER) -> int:
        """Up to ``limit`` updates; stops early on a loss under the threshold or on a stop."""
        t0, n = time.perf_counter(), 0
        while n < limit and not self.stop.is_set():
            self.loss = self.bc.update(self._batch())["loss_bc"]
            n += 1
            if self.loss < rule.loss_threshold:
                break
        self.train_seconds += time.perf_counter() - t0
        self._since_publish += n
        return n

    def pending(self) -> bool:
        """D_H holds samples that no published version has learned from."""
        return self.last_human_id > self.trained_id and len(self.obs) > 0

    # ---------------------------------------------------------------- publishing
    def _publish(self, phase: str) -> None:
        metrics = {"loss_bc": self.loss, "updates": float(self.bc.updates),
                   "n_samples": float(len(self.obs)), "human_steps": float(self.human_seen),
                   "train_seconds": self.train_seconds}
        v = self._write_version(checkpoint(self.bc, self.history, loss_bc=self.loss, scaled_on=self.scaled_on),
                                phase, len(self.obs), self.data_time, metrics, final=phase == "final")
        self.trained_id, self._since_publish = self.last_human_id, 0
        (log.info if phase != "intermediate" else log.debug)(
            "v%d %s: loss %.4g, %d samples, %d updates", v, phase, self.loss, len(self.obs), self.bc.updates)

    def _write_version(self, state: dict, phase: str, n_samples: int, data_time: float | None,
                       metrics: dict[str, float], final: bool) -> int:
        """Write the next version's file (tmp + rename), announce it in the store with its metrics,
        and apply the retention of intermediate files; returns the version."""
        self.version += 1
        v, now = self.version, time.time()
        path = (self.dir / f"v{v}.pt").resolve()
        save_checkpoint(path, {**state, **self._file_meta(phase, v, n_samples, now)})
        metrics = {k: val for k, val in metrics.items() if math.isfinite(val)}  # the store refuses NaN
        self.store.add_checkpoint(run_id=self.cfg.run_id, version=v, path=str(path), n_samples=n_samples,
                                  data_time=data_time, metrics={**metrics, "final": float(final)})
        self.store.add_metrics(run_id=self.cfg.run_id, rows=[{"time": now, "version": v, "name": k, "value": val}
                                                             for k, val in metrics.items()])
        self._last_publish = time.monotonic()
        if phase == "intermediate":
            self._intermediate.append(path)
            self._trim_intermediate()
        return v

    def _trim_intermediate(self) -> None:
        """Delete the oldest intermediate files beyond ``KEEP_INTERMEDIATE``."""
        while len(self._intermediate) > KEEP_INTERMEDIATE:
            try:
                self._intermediate.pop(0).unlink()
            except OSError:
                pass

    def _adopt_intermediate(self) -> None:
        """The intermediate files earlier worker processes of this run left count against the cap
        too (else each restart would leave up to ``KEEP_INTERMEDIATE`` more on disk)."""
        rows = sorted(self.store.checkpoints(self.cfg.run_id), key=lambda r: int(r.version))
        paths = [Path(r.path) for r in rows if not (r.metrics or {}).get("final")]
        self._intermediate = [p for p in paths if p.exists()] + self._intermediate
        self._trim_intermediate()

    def _file_meta(self, phase: str, version: int, n_samples: int, now: float) -> dict:
        """What every checkpoint file (a version, or the learner snapshot) says besides its state."""
        return {"version": version, "run_id": self.cfg.run_id, "n_samples": n_samples, "last_step_id": self.last_human_id,
                "data_time": self.data_time, "time": now, "phase": phase, "train_seconds": self.train_seconds}

    def _heartbeat(self, status: WorkerStatus, force: bool = False, progress: TaskProgress | None = None) -> None:
        now = time.monotonic()
        if not force and status == self._beat[1] and now - self._beat[0] < HEARTBEAT_EVERY:
            return
        self._beat = (now, status)
        Heartbeat(os.getpid(), time.time(), self.cfg.run_id, self.version, status.value, len(self.obs),
                  self.history.k, self.loss, progress=progress.to_json() if progress is not None else None,
                  updates_per_s=self._updates_per_s(now)).write(self.dir)

    def _updates_per_s(self, now: float) -> float | None:
        """Learner updates a second since the last heartbeat that counted them (at most every
        ``HEARTBEAT_EVERY``; None before a first interval)."""
        total = (self.bc.updates if self.bc is not None else 0) + (
            self.phase.algo.updates + self.phase.reward_model.updates if self.phase is not None else 0)
        since, before, learners = self._rate_mark
        if now - since < HEARTBEAT_EVERY:
            return self._last_rate
        ours = (id(self.bc), id(self.phase))  # a learner built or resumed meanwhile brings its own count
        rate = max(0, total - before) / (now - since) if learners == ours else self._last_rate
        self._rate_mark, self._last_rate = (now, total, ours), rate
        return rate

    def _progress(self, status: WorkerStatus, task: Task):
        """A ``progress(done, total)`` callback that reports ``task`` in the heartbeat (at most
        once a second, and at its last step)."""
        def report(p: TaskProgress) -> None:
            self._heartbeat(status, force=p.done == p.total, progress=p)
        return progress_reporter(task, report)

    def _parent_alive(self) -> bool:
        return self.cfg.parent_pid is None or os.getppid() == self.cfg.parent_pid

    # ---------------------------------------------------------------- the loop
    def run(self) -> None:
        """Resume, then poll / train until stopped (BC, then the actor-critic phase for good)."""
        self._heartbeat(WorkerStatus.STARTING, force=True)
        self.resume()
        while not self.stop.is_set() and self._parent_alive():
            if self.ac_resume is not None or self._actor_critic_due():
                if self.ac_resume is None and (self.pending() or self.poll_store()):
                    self.train()  # the actor starts from a BC policy that has learnt all of D_H
                    continue
                self.run_actor_critic()
                break
            if self.pending() or self.poll_store():
                self.train()
                if self.cfg.advantage and not self.stop.is_set():
                    self.estimate_advantage()
                continue
            self._heartbeat(WorkerStatus.IDLE)
            self.stop.wait(self.cfg.poll)
        self._heartbeat(WorkerStatus.STOPPED, force=True)
