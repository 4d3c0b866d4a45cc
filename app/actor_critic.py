"""The worker's actor-critic phase: the evaluation and RL stages of the cycle, live (SPEC §1, §4).

The live worker (``worker.py``) starts with the seed's real-time BC. When the store shows the
run's first Evaluation or RL episode, the worker hands its BC policy to ``ActorCriticPhase``
and never goes back: from then on the policy the sim flies is the CoL actor of the offline
cycle, the same learner (``col_core.cycle.actor_critic.ActorCritic``, which ``run_full_cycle``
uses too; docs/learning.md, "Evaluations, the human reward model and RL"); this module is its
adapter to the store's rows, learning from what the store holds:

- **Expert buffer R_E**: every human-flown step of the run (demonstrations, take-overs; later
  take-overs join it too, SPEC §4). **Agent buffer R**: every executed step, plus at each
  take-over step of a non-demonstration episode the agent's overridden proposal (HIRL-style,
  charged ``R_I``). Stored rewards hold ``R_I`` (``intervention_reward``); ``R_H`` is added
  when a batch is drawn (``RelabelledSampler``), so a refit reward model counts at once.
- **R_H** (``RewardModel``) learns human (s, a) as good, overridden proposals and random
  actions at human states as bad, and every stored label with its credit
  (``stored_label_credit``: a live press over its window, a replay range per step). It is fitted
  when the phase starts and refitted after each episode or batch of labels that brings new
  labels (remote labelers' too: labels are polled by id).
- **Start**: actor := the BC policy (same 130-72-40 net and input scales), critic pre-trained
  ``col.pretrain_steps`` updates with the actor learning by BC only (``pretrain_loss="bc+q1"``).
- **Each ended episode**: its steps join the buffers, then ``updates_per_step`` CoL updates per
  step flown (the combined loss with the cycle's documented weights, ``cycle_col``), with
  intermediate versions published while they run and a "final" one after.

Every input is the run's observation-history features (``History``, the worker's k):
``episode_data`` builds them per stored episode from all its steps (agent steps are the past of
a take-over), so the expert and agent buffers, R_H's data (demonstrations, the overridden
proposal at a take-over step with that step's features, credited labels) and the networks all
take ``history.feature_dim`` inputs; checkpoints carry the history.

A restarted worker rebuilds the buffers and R_H's data from the store and resumes the newest
actor-critic checkpoint (networks, optimisers, reward model), so nothing is lost and no
pre-training is repeated.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from col_core.cycle.actor_critic import ActorCritic, ActorCriticConfig, Progress, VersionSelection, intervention_rewards
from col_core.learn.bc import BCConfig
from col_core.learn.checkpoint import history_of, require_history
from col_core.learn.history import History
from col_core.envs.quadrotor.landing import ACT_DIM, CONTROL_HZ, OBS_DIM
from col_core.learn.reward import stored_label_credit
from col_core.vocab import ACTOR_CRITIC_MODALITIES, Label, Modality, Outcome

if TYPE_CHECKING:
    from app.store.rows import EpisodeRow, LabelRow, PreferenceRow, StepRow

log = logging.getLogger("col.worker")

#: Modalities whose first episode starts the actor-critic phase.
AC_MODES = tuple(m.value for m in ACTOR_CRITIC_MODALITIES)
LABEL_VALUE = {label.value: label.sign for label in Label}
__all__ = ["AC_MODES", "ActorCriticPhase", "ActorCriticSettings", "EpisodeData", "VersionSelection", "episode_data",
           "episode_score", "stored_rewards", "wants_actor_critic"]


@dataclass(frozen=True)
class ActorCriticSettings(ActorCriticConfig):
    """The live actor-critic's settings: the offline cycle's (``ActorCriticConfig``, the same
    defaults) and the live-only ones below."""

    replay_label_weight: float = 0.5
    """Per-step weight of a label marked on a replay (``stored_label_credit``)."""
    select_block: int = 5
    """Version selection (``VersionSelection``): episodes each new version flies between two
    looks of the sequential test (and the fewest it flies); 0 publishes every version unjudged."""
    select_tolerance: float = 0.0
    """A version is kept if its mean episode score is not below the kept one's minus this
    (0: at least as good; a larger value lets the bar drift down, ``VersionSelection``)."""
    select_max_episodes: int = 20
    """Episodes after which the sign of the difference decides (``SequentialTest``); equal to
    ``select_block``: one block decides, the rule before the sequential test."""
    select_z: float = 1.645
    """Standard errors the difference must clear at a look before ``select_max_episodes``."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.replay_label_weight < 0:
            raise ValueError("replay_label_weight must be >= 0")
        if self.select_block < 0 or not (math.isfinite(self.select_tolerance) and self.select_tolerance >= 0):
            raise ValueError("select_block and select_tolerance must be >= 0")
        self.selection()  # validates the selection's settings

    def selection(self) -> VersionSelection | None:
        """A fresh ``VersionSelection`` with these settings (None when ``select_block`` is 0)."""
        if not self.select_block:
            return None
        return VersionSelection(self.select_block, self.select_tolerance,
                                max(self.select_max_episodes, self.select_block), self.select_z)


@dataclass
class EpisodeData:
    """One stored episode as arrays (``episode_data``)."""

    id: int
    mode: str
    obs: np.ndarray
    """The learners' input at each step: the run's history features (``History``; with k = 0 the
    bare observation)."""
    action: np.ndarray
    proposal: np.ndarray
    human: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray
    valid: np.ndarray
    """Steps that form a transition (the last step of a cut-short episode has no next state)."""
    policy_version: int | None = None
    """The version the sim flew the episode with (at its start)."""
    ret: float | None = None
    """The environment's return (the quadrotor's: 1 / (1 + r^2) at the last step)."""
    outcome: str | None = None

    def __len__(self) -> int:
        return len(self.obs)


def episode_data(episode: EpisodeRow, steps: list[StepRow], history: History | None = None) -> EpisodeData:
    """Transitions of a stored episode, as ``history``'s features (None: k = 0, the bare
    observation): the features of every step from the stored observations and executed actions
    of all its steps, human and agent alike (``History.episode_features``: what the sim's buffer
    gave the agent at each step); next_obs is the next step's features; the last step
    bootstraps nowhere when the episode terminated, and is dropped when it was cut (timeout,
    abort), since the store keeps no state after it."""
    h = history or History(0, OBS_DIM, ACT_DIM)
    n = len(steps)
    raw = np.stack([s.obs for s in steps]).astype(np.float32) if n else np.zeros((0, h.obs_dim), np.float32)
    act = np.stack([s.action for s in steps]).astype(np.float32) if n else np.zeros((0, h.act_dim), np.float32)
    obs = h.episode_features(raw, act) if n else np.zeros((0, h.feature_dim), np.float32)
    prop = np.stack([s.agent_action if s.agent_action is not None else np.full(ACT_DIM, np.nan, np.float32)
                     for s in steps]).astype(np.float32) if n else np.zeros((0, ACT_DIM), np.float32)
    human = np.array([s.controller == "human" for s in steps], dtype=bool)
    done = np.array([bool(s.terminated) for s in steps], dtype=np.float32)
    next_obs = np.concatenate([obs[1:], obs[-1:]]) if n else obs
    valid = np.ones(n, dtype=bool)
    if n and not done[-1]:
        valid[-1] = False
    version, ret = episode.policy_version, episode.ret
    return EpisodeData(int(episode.id), str(episode.mode), obs, act, prop, human, next_obs, done, valid,
                       None if version is None else int(version), None if ret is None else float(ret),
                       episode.outcome)


def episode_score(ep: EpisodeData) -> float | None:
    """How well the agent's version flew one Evaluation / RL episode, for ``VersionSelection``:
    the environment's return (SPEC section 1: the RL stage's rewards come from R_H "or the
    environment"), and 0 when a person had to take over (the version erred). None for an
    episode that says nothing about a version (aborted, no version, no return, another mode)."""
    if (ep.mode not in AC_MODES or ep.policy_version is None or ep.ret is None or ep.outcome == Outcome.ABORTED.value
            or not math.isfinite(ep.ret) or len(ep) == 0):
        return None
    return 0.0 if ep.human.any() else float(ep.ret)


def stored_rewards(ep: EpisodeData, window_s: float = 1.0, weight: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(reward of each executed step, reward of each overridden proposal): R_I in a
    non-demonstration episode (``intervention_rewards``; the human's own steps are stored with
    0), 0 in demonstrations."""
    if ep.mode == Modality.DEMONSTRATION.value or not ep.human.any():
        zero = np.zeros(len(ep))
        return zero, zero
    # a take-over step without a stored proposal (no policy yet) counts as proposing 0
    prop = np.nan_to_num(np.where(ep.human[:, None], ep.proposal, 0.0))
    return intervention_rewards(prop, ep.action, ep.human, window_s, CONTROL_HZ, weight)


class ActorCriticPhase(ActorCritic):
    """The cycle's actor-critic (``col_core.cycle.actor_critic.ActorCritic``) on one run's
    store rows: ``add_episode``, ``add_labels``, ``pretrain``, ``update``, with the run's
    ``VersionSelection``."""

    def __init__(self, settings: ActorCriticSettings | None = None, seed: int = 0,
                 bc_actor: dict | None = None, resume: dict | None = None, history: History | None = None):
        """Build from the worker's BC policy (``bc_actor``: its actor state dict) or resume an
        actor-critic checkpoint (``resume``: a state written by ``state_dict``).

        ``history``: the run's observation history; every network, buffer and R_H's data take
        its features (None: the resumed checkpoint's, else k = 0). A resumed checkpoint of
        another history is refused (``HistoryMismatch``)."""
        s = self.settings = settings or ActorCriticSettings()
        if history is None:
            history = history_of(resume) if resume is not None else History(0, OBS_DIM, ACT_DIM)
        elif resume is not None:
            require_history(resume, history, "the actor-critic checkpoint")
        bc = BCConfig.realtime()
        super().__init__(history, replace(s.col, hidden=bc.hidden, activation=bc.activation), s.reward, seed=seed,
                         reward_source=s.reward_source, delay_steps=s.delay_steps)
        self.pretrained = False
        self.selection = s.selection()
        if resume is not None:
            self.load_state_dict(resume)
            if self.selection is not None and resume.get("selection"):
                self.selection.load_state_dict(resume["selection"])
            self.pretrained = True
        elif bc_actor is not None:
            self.start_from(bc_actor)
        else:
            raise ValueError("the actor-critic phase starts from a BC policy or a checkpoint")
        self.episodes: dict[int, EpisodeData] = {}
        self.label_ids: set[int] = set()
        self.preference_ids: set[int] = set()

    # ---------------------------------------------------------------- data
    def add_episode(self, ep: EpisodeData) -> None:
        """An ended episode into the buffers and R_H's data (no updates): ``add_steps`` with
        its stored rewards (R_I) and, outside demonstrations, its overridden proposals."""
        if ep.id in self.episodes or len(ep) == 0:
            return
        if ep.obs.shape[1] != self.history.feature_dim:
            raise ValueError(f"episode {ep.id}: inputs of size {ep.obs.shape[1]}, not history k={self.history.k}'s "
                             f"{self.history.feature_dim} (build it with episode_data(..., history))")
        self.episodes[ep.id] = ep
        s = self.settings
        r_exec, r_prop = stored_rewards(ep, s.intervention_window_s, s.intervention_reward_weight)
        proposal = None if ep.mode == Modality.DEMONSTRATION.value else ep.proposal
        self.add_steps(ep.obs, ep.action, r_exec, ep.next_obs, ep.done, ep.human, proposal, r_prop, valid=ep.valid)

    def add_labels(self, labels: list[LabelRow]) -> int:
        """Stored labels (``Store.labels_for_run`` rows) of known episodes into R_H's data; returns
        how many were new. A label of an episode not yet added waits for it (call again)."""
        by_episode: dict[int, list] = {}
        for lab in labels:
            if lab.id in self.label_ids or lab.episode_id not in self.episodes:
                continue
            self.label_ids.add(lab.id)
            by_episode.setdefault(lab.episode_id, []).append(
                (lab.t_start, lab.t_end, LABEL_VALUE[lab.label], lab.source))
        for episode_id, rows in by_episode.items():
            ep = self.episodes[episode_id]
            target, weight = stored_label_credit(rows, len(ep), self.settings.replay_label_weight)
            source = "evaluation" if all(r[3] == "live" for r in rows) else "outcome"
            self.data.add(ep.obs, ep.action, target, weight, source)
        return sum(len(r) for r in by_episode.values())

    def add_preferences(self, rows: list[PreferenceRow]) -> int:
        """Stored answers to "A or B?" (``Store.preferences_for_run`` rows) whose two episodes are
        known into R_H's answered pairs (``preferences``; skips are kept out); returns how many
        were new. An answer naming an episode not yet added waits for it (call again)."""
        new = 0
        for p in rows:
            if p.id in self.preference_ids or p.episode_a not in self.episodes or p.episode_b not in self.episodes:
                continue
            self.preference_ids.add(p.id)
            a, b = self.episodes[p.episode_a], self.episodes[p.episode_b]
            sa, sb = slice(p.a_start, p.a_end + 1), slice(p.b_start, p.b_end + 1)
            if len(a.obs[sa]) and len(b.obs[sb]):
                self.preferences.add(a.obs[sa], a.action[sa], b.obs[sb], b.action[sb], p.answer)
            new += 1
        return new

    # ---------------------------------------------------------------- learning
    def pretrain(self, should_stop: Callable[[], bool] = lambda: False, reward_progress: Progress | None = None,
                 progress: Progress | None = None) -> None:
        """Fit R_H, then pre-train the critic (the actor by BC only) on the data so far;
        ``reward_progress`` and ``progress`` are told ``(done, total)`` after each step of each."""
        if self.pretrained:
            return
        self.fit_reward(self.settings.reward.fit_steps, progress=reward_progress)
        n = self.algo.config.pretrain_steps
        if self.train(n, pretraining=True, should_stop=should_stop, progress=progress) < n and not self.empty():
            return  # stopped
        self.pretrained = True

    def critic_update(self) -> dict[str, float]:
        """One TD update of the critic (the actor also takes a BC step; callers re-sync it)."""
        return self.loss if self.train(1, pretraining=True) else {}

    def updates_for(self, ep: EpisodeData) -> int:
        return round(self.settings.updates_per_step * int(ep.valid.sum()))

    def update(self) -> dict[str, float]:
        return self.loss if self.train(1) else {}

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """The checkpoint's state: the CoL learner with its history (``checkpoint``), R_H, the selection."""
        out = super().state_dict()
        if self.selection is not None:
            out["selection"] = self.selection.state_dict()
        return out

    def metrics(self) -> dict[str, float]:
        # the losses keep their names ("loss_bc" continues the BC phase's curve on the dashboard)
        out = {k: float(v) for k, v in self.loss.items() if isinstance(v, (int, float))}
        out.update({"ac_updates": float(self.algo.updates), "expert_samples": float(len(self.expert)),
                    "agent_samples": float(len(self.agent)), "reward_samples": float(len(self.data)),
                    "labels_learned": float(len(self.label_ids)), "preferences_learned": float(len(self.preferences))})
        if "accuracy" in self.reward_fit:
            out["reward_accuracy"] = float(self.reward_fit["accuracy"])
        if self.selection is not None:
            out.update(self.selection.metrics())
        return {k: v for k, v in out.items() if math.isfinite(v)}


def wants_actor_critic(episodes: list[EpisodeRow]) -> bool:
    """Whether a run has reached the evaluation or RL stage (its phase then stays actor-critic)."""
    return any(e.mode in AC_MODES for e in episodes)
