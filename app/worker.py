"""The live training worker: the seed's real-time BC update beside the simulation (SPEC §2).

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
is kept; intermediate versions are deleted once ``KEEP_INTERMEDIATE`` (10) newer ones exist, so
a worker training non-stop (4 files/s, ~120 KB each) does not fill the disk. The store keeps the
row of every version (its metrics stay plotted); resume skips rows whose file is gone.

Observation scaling. The actor scales its input with fixed buffers ``(obs - mean) / std``
saved in the weights (networks.py). The env's observation bounds are far too loose for this
(x in [-200, 200] m where flights stay within a few metres), so the scales come from ``D_H``:
set from the first samples, then refreshed at each fold-in until they have been computed from
``SCALE_REFRESH_UNTIL`` (2000) samples, and frozen after (late data moves the statistics little,
and a frozen map keeps the optimiser's state meaningful; the count is saved, so a restart does
not refresh them again). A refresh is *function preserving*: the
first layer is re-expressed for the new scales (``W' = W diag(s_new / s_old)``,
``b' = b + W (m_new - m_old) / s_old``), so the policy the sim flies does not jump. Each std is
floored (``STD_FLOOR``): a person's first seconds barely move some values (yaw, body rates),
and dividing by that tiny spread would blow up every later input. On features the floor is
``STD_FLOOR`` for the current and each past observation and ``ACTION_STD_FLOOR`` (0.2) for each
past stick axis (``std_floor``).

Also here: ``load_checkpoint`` (the sim swaps policies with it: col_core's loader, with the
history check), ``run_history`` and ``WorkerSupervisor``, which
starts the process, restarts it with backoff when it dies, and stops it without leaving zombies.
A heartbeat ``<ckpt-dir>/worker.json`` (pid, time, run, version, status) is rewritten at most
once a second, and at once when the status changes.
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Self

import numpy as np
import torch

from app.actor_critic import (
    AC_MODES,
    ActorCriticPhase,
    ActorCriticSettings,
    episode_data,
    episode_score,
    wants_actor_critic,
)
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import (
    CheckpointError,
    actor_of,
    checkpoint,
    config_from_dict,
    history_of,
    read_checkpoint,
    require_history,
    save_checkpoint,
)
from col_core.envs.quadrotor.landing import ACT_DIM, OBS_DIM  # the store's feed
from col_core.learn.history import History, HistoryMismatch
from col_core.learn.networks import Actor
from col_core.learn.types import Batch

log = logging.getLogger("col.worker")

FIRST_PUBLISH_AFTER = 50
"""Updates between checks of the store, and before the first publish on new data."""
MIN_PUBLISH_GAP = 0.1
"""Seconds between two "new data" publishes (bounds the file rate when data streams in)."""
SCALE_REFRESH_UNTIL = 2000
"""Observation scales are refreshed until they come from at least this many samples."""
ADVANTAGE_UPDATES = 300
"""Critic updates after each pass of the BC rule when the worker estimates the human's advantage."""
ADVANTAGE_WINDOW = 500
"""Recent human states the advantage is averaged over (``AdvantageSwitching``'s window)."""
KEEP_INTERMEDIATE = 10
"""Intermediate checkpoint files kept on disk (final versions are all kept)."""
HEARTBEAT_EVERY = 1.0
#: Smallest std of each input (the quadrotor's OBS_NAMES order): m, rad, m/s, rad/s, pixels.
STD_FLOOR = np.array([0.5, 0.5, 0.5, 0.05, 0.05, 0.1, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 10.0, 10.0, 5.0],
                     dtype=np.float32)
ACTION_STD_FLOOR = 0.2
"""Smallest std of a past stick axis in the features (axes are in [-1, 1])."""
_VERSION_FILE = re.compile(r"^v(\d+)\.pt$")
LEARNER_FILE = "learner.pt"
"""The actor-critic learner between two judged versions (version selection), for restarts."""


# ---------------------------------------------------------------------------- checkpoints
# The one format and loader is col_core's (``col_core.learn.checkpoint``); these names stay here
# because the sim, the benchmarks and the tests import them from the worker.
def run_history(run: dict | None) -> History:
    """The observation history of a run's policies: ``config["history"]`` as the run was created
    with it (``SimLoop._create_run``); k = 0 for a run created before history existed. The sim and
    the worker both take it from here, so one run has one k."""
    config = (run or {}).get("config") or {}
    return History(int(config.get("history", 0)), OBS_DIM, ACT_DIM)


def load_checkpoint(path: str | os.PathLike, history: History | None = None) -> tuple[Actor, dict]:
    """Rebuild the policy of a checkpoint file for flying.

    Args:
        path: a ``v<version>.pt`` file.
        history: the history the caller flies with; a file trained with another (other k, or
            other observation / action sizes) is refused with ``HistoryMismatch``. None: accept any.

    Returns:
        The actor (eval mode) and the metadata: everything in the file but the weights and the
        optimiser state (version, run_id, n_samples, last_step_id, data_time, time, ...), with
        ``"history"`` as a ``History``.

    Raises:
        CheckpointError (a ValueError): unreadable file, not a policy; HistoryMismatch (a
        ValueError): another history than ``history``.
    """
    state = read_checkpoint(path)
    got = require_history(state, history, f"checkpoint {path}") if history is not None else history_of(state)
    actor = actor_of(state, f"checkpoint {path}")
    meta = {k: v for k, v in state.items() if k in _META}
    meta["history"] = got
    return actor, meta


#: What ``load_checkpoint`` hands back besides the actor (never weights or optimiser states).
_META = ("algo", "version", "run_id", "n_samples", "last_step_id", "data_time", "time", "phase", "loss_bc",
         "train_seconds", "scaled_on", "stage", "obs_dim", "act_dim", "config", "updates")


def _field(row, name: str):
    """A field of a store row, whether the store hands back dicts or objects."""
    return row[name] if isinstance(row, dict) else getattr(row, name)


# ---------------------------------------------------------------------------- observation scaling
def std_floor(history: History | None, width: int) -> np.ndarray:
    """The std floor of each input: ``STD_FLOOR`` for the current and each past observation, then
    ``ACTION_STD_FLOOR`` for each past action (``History``'s feature order)."""
    if history is not None and history.obs_dim == len(STD_FLOOR) and history.feature_dim == width:
        return np.concatenate([np.tile(STD_FLOOR, history.k + 1),
                               np.full(history.k * history.act_dim, ACTION_STD_FLOOR, np.float32)]).astype(np.float32)
    if width == len(STD_FLOOR):
        return STD_FLOOR
    return np.full(width, 1e-2, np.float32)


def obs_scales(obs: np.ndarray, history: History | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean and floored std of the inputs in ``D_H`` (bare observations, or ``history``'s features)."""
    mean = obs.mean(0).astype(np.float32)
    std = obs.std(0).astype(np.float32)
    return mean, np.maximum(std, std_floor(history, obs.shape[1]))


@torch.no_grad()
def rescale_inputs(actor: Actor, mean: np.ndarray, std: np.ndarray) -> None:
    """Set new input scales and re-express the first layer so that ``actor(obs)`` is unchanged."""
    m0, s0 = actor.obs_mean.clone(), actor.obs_std.clone()
    actor.set_obs_scaling(mean, std)
    m1, s1 = actor.obs_mean, actor.obs_std
    first = actor.net[0]
    first.bias += first.weight @ ((m1 - m0) / s0)
    first.weight *= (s1 / s0)[None, :]


# ---------------------------------------------------------------------------- the worker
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
    run_id: int
    ckpt_dir: Path
    poll: float = 0.1
    """Seconds between polls of the store when idle (and the least between two while training)."""
    publish_every: float = 0.25
    """Seconds between intermediate checkpoints while training."""
    seed: int = 0
    parent_pid: int | None = None
    """Exit when this process is no longer our parent (the server died without stopping us)."""
    actor_critic: ActorCriticSettings = field(default_factory=ActorCriticSettings)
    """The evaluation / RL stages' learner (``actor_critic.py``)."""
    advantage: bool = False
    """Train a critic beside BC and publish the human's advantage (advantage switching)."""

    def __post_init__(self) -> None:
        if self.poll <= 0 or self.publish_every <= 0:
            raise ValueError("poll and publish_every must be > 0")


class LiveTrainer:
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
        self.trained_id = 0  # last human step id that a published version has learned from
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
        self.ac_resume: dict | None = None
        self._ended_at: dict[int, float] = {}  # episode id -> when it ended (episodes in the phase)
        self.phase: ActorCriticPhase | None = None
        self._ac_checked = -math.inf

    # ---------------------------------------------------------------- start-up
    def resume(self) -> None:
        """Latest announced checkpoint (if any) + every human sample of the run."""
        for f in self.dir.glob("v*.pt.tmp"):  # a write cut short by a crash
            f.unlink(missing_ok=True)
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
        versions = [int(_field(r, "version")) for r in self.store.checkpoints(self.cfg.run_id)]
        versions += [int(m.group(1)) for f in self.dir.iterdir() if (m := _VERSION_FILE.match(f.name))]
        return max(versions, default=0)

    def _latest_state(self) -> dict | None:
        """The newest announced checkpoint of this run that can be read (older ones if not)."""
        rows = sorted(self.store.checkpoints(self.cfg.run_id), key=lambda r: -int(_field(r, "version")))
        for row in rows:
            try:
                state = read_checkpoint(_field(row, "path"))
                require_history(state, self.history, f"checkpoint {_field(row, 'path')}")
            except (CheckpointError, HistoryMismatch) as e:
                log.warning("skipping checkpoint: %s", e)
                continue
            if int(state.get("run_id", -1)) == self.cfg.run_id and ("opt" in state or "actor_opt" in state):
                return state
            log.warning("skipping %s: not a checkpoint of run %d", _field(row, "path"), self.cfg.run_id)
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
        if len(feed["id"]) == 0:
            return 0
        feats = self._features(feed)
        self.last_id = int(feed["id"][-1])
        human = feed["human"]
        n = int(human.sum())
        if n == 0:
            return 0
        obs, act = feats[human], feed["action"][human]
        if self.bc is not None and (obs.shape[1], act.shape[1]) != (self.bc.obs_dim, self.bc.act_dim):
            raise ValueError(f"run {self.cfg.run_id}: samples of sizes {obs.shape[1]}/{act.shape[1]} do not "
                             f"fit the checkpoint's {self.bc.obs_dim}/{self.bc.act_dim}")
        self.obs = np.concatenate([self.obs, obs]) if len(self.obs) else obs
        self.act = np.concatenate([self.act, act]) if len(self.act) else act
        self.last_human_id = int(feed["id"][human][-1])
        self.data_time = max(float(feed["wall_time"][human].max()), self.data_time or -math.inf)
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

    def _features(self, feed: dict) -> np.ndarray:
        """History features of every step in a feed chunk (``History.episode_features``, so the
        same as the sim's ``HistoryBuffer`` and ``episode_data``). An episode's steps are committed
        in order, so its new steps continue from its tail: the features are computed over
        ``tail + new`` and the rows of the new steps kept (the tail holds the whole episode so
        far while it is shorter than k, so the fill rule at its start holds)."""
        h, k = self.history, self.history.k
        out = np.empty((len(feed["id"]), h.feature_dim), np.float32)
        ep = feed["episode_id"]
        starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
        for s, e in zip(starts, np.r_[starts[1:], len(ep)]):
            eid = int(ep[s])
            obs, act = feed["obs"][s:e], feed["action"][s:e]
            tail = self._tails.get(eid)
            if tail is None:
                tail = self._episode_tail(eid, int(feed["t"][s]), int(feed["id"][s]))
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
        steps = [s for s in self.store.steps(episode_id) if s["id"] < before_id]
        log.warning("run %d: episode %d first read at step %d; its history is rebuilt from %d stored steps",
                    self.cfg.run_id, episode_id, t, len(steps))
        if not steps:
            return empty
        k = self.history.k
        return (np.stack([s["obs"] for s in steps[-k:]]).astype(np.float32),
                np.stack([s["action"] for s in steps[-k:]]).astype(np.float32))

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
        self._heartbeat("training", force=True)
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
            self._heartbeat("training")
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
                   "n_samples": float(len(self.obs)), "train_seconds": self.train_seconds}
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
        self.store.add_checkpoint(self.cfg.run_id, v, str(path), n_samples, data_time,
                                  {**metrics, "final": float(final)})
        self.store.add_metrics(self.cfg.run_id, [{"time": now, "version": v, "name": k, "value": val}
                                                 for k, val in metrics.items()])
        self._last_publish = time.monotonic()
        if phase == "intermediate":
            self._intermediate.append(path)
            while len(self._intermediate) > KEEP_INTERMEDIATE:
                try:
                    self._intermediate.pop(0).unlink()
                except OSError:
                    pass
        return v

    def _file_meta(self, phase: str, version: int, n_samples: int, now: float) -> dict:
        """What every checkpoint file (a version, or the learner snapshot) says besides its state."""
        return {"version": version, "run_id": self.cfg.run_id, "n_samples": n_samples, "last_step_id": self.last_human_id,
                "data_time": self.data_time, "time": now, "phase": phase, "train_seconds": self.train_seconds}

    def _heartbeat(self, status: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and status == self._beat[1] and now - self._beat[0] < HEARTBEAT_EVERY:
            return
        self._beat = (now, status)
        beat = {"pid": os.getpid(), "time": time.time(), "run_id": self.cfg.run_id, "version": self.version,
                "status": status, "n_samples": len(self.obs), "history": self.history.k,
                "loss_bc": self.loss if math.isfinite(self.loss) else None}  # strict JSON: no NaN
        tmp = self.dir / "worker.json.tmp"
        tmp.write_text(json.dumps(beat))
        os.replace(tmp, self.dir / "worker.json")

    def _parent_alive(self) -> bool:
        return self.cfg.parent_pid is None or os.getppid() == self.cfg.parent_pid

    # ---------------------------------------------------------------- the loop
    def run(self) -> None:
        """Resume, then poll / train until stopped (BC, then the actor-critic phase for good)."""
        self._heartbeat("starting", force=True)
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
            self._heartbeat("idle")
            self.stop.wait(self.cfg.poll)
        self._heartbeat("stopped", force=True)

    # ---------------------------------------------------------------- advantage switching
    def estimate_advantage(self) -> float:
        """A critic beside BC (``--advantage``): after each pass of the BC rule, the ended episodes
        join it, the actor is set to the BC policy, R_H is refitted briefly and the critic does
        ``ADVANTAGE_UPDATES`` TD updates; then ``human_advantage`` = mean ``Q(s, a_H) - Q(s, pi(s))``
        over the last ``ADVANTAGE_WINDOW`` human states is published for the sim's switching
        function (``sim.LiveAdvantageSwitching``). The same learner later becomes the
        actor-critic phase, so its critic is not learnt twice."""
        from col_core.cycle import critic_advantage

        if self.phase is None:
            self.phase = ActorCriticPhase(self.cfg.actor_critic, self.cfg.seed, bc_actor=self.bc.actor.state_dict(),
                                          history=self.history)
        ph = self.phase
        self._heartbeat("training a critic (advantage)", force=True)
        self._ac_poll()
        ph.sync_actor(self.bc.actor.state_dict())
        ph.fit_reward(ph.settings.refit_steps)
        t0 = time.perf_counter()
        for _ in range(ADVANTAGE_UPDATES):
            if self.stop.is_set():
                break
            ph.critic_update()
        ph.sync_actor(self.bc.actor.state_dict())
        self.train_seconds += time.perf_counter() - t0
        obs, act = self.obs[-ADVANTAGE_WINDOW:], self.act[-ADVANTAGE_WINDOW:]
        value = float(np.mean(critic_advantage(ph.algo)(obs, act))) if len(obs) else math.nan
        if math.isfinite(value):
            self.store.add_metrics(self.cfg.run_id, [
                {"time": time.time(), "version": self.version, "name": "human_advantage", "value": value},
                {"time": time.time(), "version": self.version, "name": "advantage_states", "value": float(len(obs))}])
        log.info("run %d: mean A_H %.4f over %d human states", self.cfg.run_id, value, len(obs))
        return value

    # ---------------------------------------------------------------- the actor-critic phase
    def _actor_critic_due(self) -> bool:
        """The run has an Evaluation or RL episode (checked at most once a second)."""
        now = time.monotonic()
        if now - self._ac_checked < 1.0:
            return False
        self._ac_checked = now
        return wants_actor_critic(self.store.episodes(self.cfg.run_id))

    def run_actor_critic(self) -> None:
        """CoL from the BC policy (or the newest actor-critic checkpoint) on the store's data;
        after each ended episode, its updates, then a "final" version (``actor_critic.py``)."""
        settings = self.cfg.actor_critic
        learned_until = None  # resumed: the newest data the checkpoint had learnt from
        if self.phase is not None:  # the advantage critic: it already holds the data and a critic
            self.phase.sync_actor(self.bc.actor.state_dict())
        elif self.ac_resume is not None:
            learned_until = self.ac_resume.get("data_time")
            self.phase = ActorCriticPhase(settings, self.cfg.seed, resume=self.ac_resume, history=self.history)
            self.train_seconds = float(self.ac_resume.get("train_seconds", 0.0))
        else:
            if self.bc is None:  # an evaluation before any demonstration: start from the untrained net
                self.bc = BC(self.history.feature_dim, ACT_DIM, BCConfig.realtime(), seed=self.cfg.seed)
            self.phase = ActorCriticPhase(settings, self.cfg.seed, bc_actor=self.bc.actor.state_dict(),
                                          history=self.history)
        self._heartbeat("actor-critic: loading", force=True)
        sel = self.phase.selection
        if sel is not None and self.phase.pretrained and sel.testing is None:
            # resumed from a checkpoint written without selection: its version is the champion
            sel.start(int(self.ac_resume["version"]) if self.ac_resume else self.version, self.phase.actor_state())
        loaded = self._ac_poll()
        # resumed: episodes that ended after the checkpoint's data (while no worker ran, or while
        # this one started) get their updates as if they were new
        missed = [] if learned_until is None else [
            ep for ep in loaded if self._ended_at.get(ep.id, -math.inf) > float(learned_until)]
        if not self.phase.pretrained:
            t0 = time.perf_counter()
            self._heartbeat("actor-critic: pre-training", force=True)
            self.phase.pretrain(lambda: self.stop.is_set() or not self._parent_alive())
            self.train_seconds += time.perf_counter() - t0
            if not self.phase.pretrained:
                return
            if self.phase.selection is not None:  # the state written with the version says so
                self.phase.selection.start(self.version + 1, self.phase.actor_state())
            self._publish_ac("pretrained")
            # evaluation / RL episodes that ended before the phase began get their updates now
            # (they flew the BC policy, not a version under selection: they judge nothing)
            n = sum(self.phase.updates_for(ep) for ep in loaded if ep.mode in AC_MODES)
            if n:
                self._ac_updates(n)
                if self.phase.selection is None:
                    self._publish_ac("final")
                else:
                    self._save_learner()
        while not self.stop.is_set() and self._parent_alive():
            new, missed = missed or self._ac_poll(), []
            if not new:
                self._heartbeat("actor-critic: idle")
                self.stop.wait(self.cfg.poll)
                continue
            if self.phase.selection is None:
                self._ac_updates(sum(self.phase.updates_for(ep) for ep in new))
                self._publish_ac("final")
                continue
            for ep in new:
                self._ac_updates(self.phase.updates_for(ep))
                self._select(ep)
            self._save_learner()

    def _save_learner(self) -> None:
        """The learner's state between judged versions (``LEARNER_FILE``; not a version the sim
        flies): a restarted worker resumes from it, so no update or label is learnt twice or lost."""
        ph = self.phase
        save_checkpoint(self.dir / LEARNER_FILE, {
            **ph.state_dict(), **self._file_meta("learner", self.version, len(ph.expert), time.time()),
            "stage": "actor-critic", "metrics": {**ph.metrics(), "n_samples": float(len(ph.expert))}})

    def _select(self, ep) -> None:
        """``VersionSelection`` after one ended episode: publish the next candidate, or go back
        to the kept version."""
        ph = self.phase
        sel = ph.selection
        before = sel.champion
        decision = sel.record(ep.policy_version, episode_score(ep))
        if decision is None:
            return
        last = sel.decisions[-1]
        v = self.version + 1  # the state written with the version already says it is on trial
        if decision == "revert":
            ph.sync_actor(sel.champion_actor)
            sel.candidate(v, ph.actor_state(), is_champion=True)
            self._publish_ac("reverted")
        else:
            sel.candidate(v, ph.actor_state())
            self._publish_ac("candidate")
        log.info("run %d: v%d scored %.3f over %d episodes (kept before: v%d, %.3f): %s; the sim now flies v%d",
                 self.cfg.run_id, last["version"], last["score"], sel.block, before, last["champion_score"],
                 last["decision"], v)

    def _ac_poll(self) -> list:
        """New ended episodes and labels into the phase (R_H refitted on new labels); returns the
        new episodes."""
        ph, new = self.phase, []
        for e in self.store.episodes(self.cfg.run_id):
            if e["ended_at"] is not None and e["id"] not in ph.episodes and e["n_steps"] > 0:
                ep = episode_data(e, self.store.steps(e["id"]), self.history)
                ph.add_episode(ep)
                self._ended_at[ep.id] = float(e["ended_at"])
                new.append(ep)
                self.data_time = max(float(e["ended_at"]), self.data_time or -math.inf)
        if ph.add_labels(self.store.labels_for_run(self.cfg.run_id)) and ph.pretrained:
            ph.fit_reward(ph.settings.refit_steps)
        return new

    def _ac_updates(self, n: int) -> None:
        t0, last = time.perf_counter(), time.monotonic()
        self._heartbeat("actor-critic: training", force=True)
        for i in range(n):
            if self.stop.is_set():
                break
            self.phase.update()
            # under version selection only judged versions reach the sim (``_select``)
            if self.phase.selection is None and time.monotonic() - last >= self.cfg.publish_every:
                self._publish_ac("intermediate")
                last = time.monotonic()
        self.train_seconds += time.perf_counter() - t0

    def _publish_ac(self, phase: str) -> int:
        ph, n = self.phase, len(self.phase.expert)
        metrics = {**ph.metrics(), "train_seconds": self.train_seconds, "n_samples": float(n)}
        v = self._write_version({**ph.state_dict(), "stage": "actor-critic"}, phase, n,
                                self.data_time or time.time(), metrics,
                                final=phase in ("final", "pretrained", "candidate", "reverted"))
        (log.info if phase != "intermediate" else log.debug)(
            "v%d actor-critic %s: %d updates, %d expert / %d agent samples, %d labels", v, phase,
            ph.algo.updates, n, len(ph.agent), len(ph.label_ids))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.worker", description="live BC training worker")
    p.add_argument("--db", required=True, help="SQLAlchemy URL of the store")
    p.add_argument("--run-id", type=int, required=True)
    p.add_argument("--ckpt-dir", type=Path, required=True)
    p.add_argument("--poll", type=float, default=0.1, help="seconds between store polls")
    p.add_argument("--publish-every", type=float, default=0.25, help="seconds between intermediate versions")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--parent-pid", type=int, default=None, help="exit when this process is gone")
    p.add_argument("--ac-pretrain-steps", type=int, default=None,
                   help="critic pre-training updates when the actor-critic phase starts (default: the cycle's 2000)")
    p.add_argument("--advantage", action="store_true",
                   help="train a critic beside BC and publish human_advantage (for --switching advantage)")
    p.add_argument("--ac-updates-per-step", type=float, default=None,
                   help="actor-critic updates per step of each ended episode (default 1)")
    p.add_argument("--select-block", type=int, default=None,
                   help="version selection: Evaluation / RL episodes each new version flies before it is judged "
                        "against the kept one (default 5; 0: publish every version unjudged)")
    p.add_argument("--select-max-episodes", type=int, default=None,
                   help="version selection: episodes after which the sign of the difference decides (default 20; "
                        "equal to --select-block: one block decides)")
    p.add_argument("--select-z", type=float, default=None,
                   help="version selection: standard errors a difference must clear to decide early (default 1.645)")
    p.add_argument("--select-tolerance", type=float, default=None,
                   help="a version is kept if its mean episode return is at least the kept one's minus this "
                        "(default 0: at least as good)")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker[%(process)d] %(levelname)s %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    try:
        os.nice(5)  # the sim's real time comes first on shared cores
    except OSError:
        pass
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    from app.store import Store

    ac = ActorCriticSettings()
    if a.ac_pretrain_steps is not None:
        ac = replace(ac, col=replace(ac.col, pretrain_steps=a.ac_pretrain_steps))
    if a.ac_updates_per_step is not None:
        ac = replace(ac, updates_per_step=a.ac_updates_per_step)
    if a.select_block is not None:
        ac = replace(ac, select_block=a.select_block)
    if a.select_tolerance is not None:
        ac = replace(ac, select_tolerance=a.select_tolerance)
    if a.select_max_episodes is not None:
        ac = replace(ac, select_max_episodes=a.select_max_episodes)
    if a.select_z is not None:
        ac = replace(ac, select_z=a.select_z)
    cfg = WorkerConfig(a.db, a.run_id, a.ckpt_dir, a.poll, a.publish_every, a.seed, a.parent_pid, ac, a.advantage)
    LiveTrainer(Store(a.db), cfg, stop).run()
    log.info("stopped")
    return 0


# ---------------------------------------------------------------------------- supervision
class WorkerSupervisor:
    """Runs ``python -m app.worker`` for one run; restarts it when it dies; stops it cleanly.

    A daemon thread polls the process every 0.2 s. Any exit the supervisor did not ask for is
    restarted after a backoff of 0.5 s, doubling to 5 s, back to 0.5 s once a process has stayed
    up 30 s. ``restarts`` counts restarts for the current run (``switch_run`` resets it). The
    worker's output goes to ``<ckpt_dir>/worker.log``. All methods are thread-safe.
    """

    POLL_S, BACKOFF_MIN, BACKOFF_MAX, STABLE_S, TERM_WAIT_S = 0.2, 0.5, 5.0, 30.0, 3.0

    def __init__(self, db_url: str, run_id: int, ckpt_dir: str | os.PathLike,
                 python: str = sys.executable, extra_args=()):
        self.db_url, self.run_id, self.ckpt_dir = db_url, int(run_id), Path(ckpt_dir)
        self.python, self.extra_args = python, tuple(str(x) for x in extra_args)
        self.restarts, self.last_exit_code = 0, None
        self._ctl = threading.RLock()  # serialises start / stop / switch_run
        self._lock = threading.Lock()  # the process handle and counters (shared with the watcher)
        self._proc: subprocess.Popen | None = None
        self._logf = None
        self._started_at = 0.0
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None

    # ---------------------------------------------------------------- public
    def command(self) -> list[str]:
        return [self.python, "-m", "app.worker", "--db", self.db_url, "--run-id", str(self.run_id),
                "--ckpt-dir", str(self.ckpt_dir), "--parent-pid", str(os.getpid()), *self.extra_args]

    def start(self) -> None:
        """Start the worker and its watcher (no-op if running)."""
        with self._ctl:
            if self._thread is not None:
                return
            self._halt.clear()
            with self._lock:
                self._spawn()
            self._thread = threading.Thread(target=self._watch, name="worker-supervisor", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """SIGTERM, wait up to 3 s, then SIGKILL; always reaps the process."""
        with self._ctl:
            self._halt.set()  # first, so that the watcher restarts nothing
            thread, self._thread = self._thread, None
            if thread is not None:
                thread.join()
            with self._lock:
                proc, self._proc = self._proc, None
                if proc is not None:
                    self.last_exit_code = _terminate(proc, self.TERM_WAIT_S)
                self._close_log()

    def switch_run(self, run_id: int, ckpt_dir: str | os.PathLike) -> None:
        """Stop the worker of the current run and start one for ``run_id``."""
        with self._ctl:
            self.stop()
            with self._lock:
                self.run_id, self.ckpt_dir = int(run_id), Path(ckpt_dir)
                self.restarts, self.last_exit_code = 0, None
            self.start()

    @property
    def alive(self) -> bool:
        with self._lock:
            return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        with self._lock:
            return None if self._proc is None else self._proc.pid

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- internals
    def _spawn(self) -> None:
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self._close_log()
        self._logf = open(self.ckpt_dir / "worker.log", "ab")  # noqa: SIM115 (open while the child runs)
        env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        root = str(Path(__file__).resolve().parents[1])  # so that `-m app.worker` imports uninstalled
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            # Own session: a Ctrl-C in the server's terminal reaches the server, which stops us.
            self._proc = subprocess.Popen(self.command(), stdin=subprocess.DEVNULL, stdout=self._logf,
                                          stderr=subprocess.STDOUT, env=env, start_new_session=True)
        except OSError as e:
            self._logf.write(f"supervisor: cannot start the worker: {e}\n".encode())
            self._proc = None
        self._started_at = time.monotonic()

    def _watch(self) -> None:
        backoff = self.BACKOFF_MIN
        while not self._halt.wait(self.POLL_S):
            with self._lock:
                if self._halt.is_set():
                    return
                proc = self._proc
                code = None if proc is None else proc.poll()  # poll() reaps: no zombie
                if proc is not None and code is None:
                    if time.monotonic() - self._started_at >= self.STABLE_S:
                        backoff = self.BACKOFF_MIN
                    continue
                self.last_exit_code, self._proc = code, None
                self._close_log()
                delay, backoff = backoff, min(2 * backoff, self.BACKOFF_MAX)
            if self._halt.wait(delay):
                return
            with self._lock:
                if self._halt.is_set():
                    return
                self.restarts += 1
                self._spawn()

    def _close_log(self) -> None:
        if self._logf is not None:
            self._logf.close()
            self._logf = None


def _terminate(proc: subprocess.Popen, wait_s: float) -> int | None:
    if proc.poll() is None:
        proc.terminate()
        try:
            return proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()


if __name__ == "__main__":
    sys.exit(main())
