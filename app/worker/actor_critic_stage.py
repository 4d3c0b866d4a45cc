"""The worker's actor-critic stage: after the BC stage, the evaluation and RL stages live.

``LiveTrainer`` (``trainer.py``) inherits it: when the store shows the run's first Evaluation or
RL episode, the worker hands its BC policy to ``ActorCriticPhase`` (``app/actor_critic.py``, the
adapter of the cycle's one actor-critic to the store's rows) and never goes back. After each
ended episode: its updates, then a version (every version unjudged, or under
``VersionSelection`` a candidate or the kept version again). With ``--advantage`` a critic is
trained beside BC from the start and the human's advantage published for the sim's switching
function; that learner later becomes the actor-critic phase.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from app.actor_critic import AC_MODES, ActorCriticPhase, episode_data, episode_score, wants_actor_critic
from app.worker.checkpoints import LEARNER_FILE
from app.worker.status import Task, WorkerStatus
from col_core.envs.quadrotor.landing import ACT_DIM
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import save_checkpoint
from col_core.vocab import RewardSource

log = logging.getLogger("col.worker")

ADVANTAGE_UPDATES = 300
"""Critic updates after each pass of the BC rule when the worker estimates the human's advantage."""
ADVANTAGE_WINDOW = 500
"""Recent human states the advantage is averaged over (``AdvantageSwitching``'s window)."""


class ActorCriticStage:
    """The actor-critic half of ``LiveTrainer`` (its state lives there: ``phase``, ``bc``,
    ``store``, ``cfg``, ``version``, ...)."""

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
        self._heartbeat(WorkerStatus.ADVANTAGE, force=True)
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
            self.store.add_metrics(run_id=self.cfg.run_id, rows=[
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
        self._heartbeat(WorkerStatus.AC_LOADING, force=True)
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
            self._heartbeat(WorkerStatus.AC_PRETRAINING, force=True)
            self.phase.pretrain(lambda: self.stop.is_set() or not self._parent_alive(),
                                reward_progress=self._progress(WorkerStatus.AC_PRETRAINING, Task.REWARD_MODEL),
                                progress=self._progress(WorkerStatus.AC_PRETRAINING, Task.PRETRAINING))
            self._heartbeat(WorkerStatus.AC_PRETRAINING, force=True)  # the bar goes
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
                self._heartbeat(WorkerStatus.AC_IDLE)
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
            if e.ended_at is not None and e.id not in ph.episodes and e.n_steps > 0:
                ep = episode_data(e, self.store.steps(e.id), self.history)
                ph.add_episode(ep)
                self._ended_at[ep.id] = float(e.ended_at)
                new.append(ep)
                self.data_time = max(float(e.ended_at), self.data_time or -math.inf)
        new_labels = ph.add_labels(self.store.labels_for_run(self.cfg.run_id))
        if ph.reward_source is RewardSource.PREFERENCES:  # R_H learns from the answers to "A or B?"
            new_labels = ph.add_preferences(self.store.preferences_for_run(self.cfg.run_id))
        if new_labels and ph.pretrained:
            ph.fit_reward(ph.settings.refit_steps, progress=self._progress(WorkerStatus.AC_TRAINING, Task.REWARD_MODEL))
        return new

    def _ac_updates(self, n: int) -> None:
        t0, last = time.perf_counter(), time.monotonic()
        self._heartbeat(WorkerStatus.AC_TRAINING, force=True)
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
