"""The worker's actor-critic phase: the evaluation and RL stages of the cycle, live (SPEC §1, §4).

The live worker (``worker.py``) starts with the seed's real-time BC. When the store shows the
run's first Evaluation or RL episode, the worker hands its BC policy to ``ActorCriticPhase``
and never goes back: from then on the policy the sim flies is the CoL actor of the offline
cycle (``col_core.cycle.run_full_cycle``; docs/learning.md, "Evaluations, the human reward model
and RL"), learning from what the store holds:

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

A restarted worker rebuilds the buffers and R_H's data from the store and resumes the newest
actor-critic checkpoint (networks, optimisers, reward model), so nothing is lost and no
pre-training is repeated.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from col_core.cycle import cycle_col
from col_core.learn.bc import BCConfig
from col_core.learn.buffers import ExpertBuffer, MixedSampler, ReplayBuffer
from col_core.learn.col import CoL, CoLConfig
from col_core.learn.reward import (
    RelabelledSampler,
    RewardData,
    RewardModel,
    RewardModelConfig,
    add_demonstrations,
    add_overrides,
    human_reward,
    intervention_reward,
    stored_label_credit,
)

log = logging.getLogger("col.worker")

OBS_DIM, ACT_DIM = 15, 4
CONTROL_HZ = 10.5
#: Modalities whose first episode starts the actor-critic phase.
AC_MODES = ("evaluation", "rl")
LABEL_VALUE = {"good": 1.0, "bad": -1.0}


@dataclass(frozen=True)
class ActorCriticSettings:
    """The live actor-critic's settings (the offline cycle's defaults)."""

    col: CoLConfig = field(default_factory=cycle_col)
    reward: RewardModelConfig = field(default_factory=RewardModelConfig)
    refit_steps: int = 200
    """R_H updates after new labels (warm start)."""
    updates_per_step: float = 1.0
    """CoL updates per step of each ended episode."""
    intervention_window_s: float = 1.0
    intervention_reward_weight: float = 1.0
    replay_label_weight: float = 0.5
    """Per-step weight of a label marked on a replay (``stored_label_credit``)."""

    def __post_init__(self) -> None:
        if self.refit_steps < 0 or self.updates_per_step < 0 or self.replay_label_weight < 0:
            raise ValueError("refit_steps, updates_per_step and replay_label_weight must be >= 0")


@dataclass
class EpisodeData:
    """One stored episode as arrays (``episode_data``)."""

    id: int
    mode: str
    obs: np.ndarray
    action: np.ndarray
    proposal: np.ndarray
    human: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray
    valid: np.ndarray
    """Steps that form a transition (the last step of a cut-short episode has no next state)."""

    def __len__(self) -> int:
        return len(self.obs)


def episode_data(episode: dict, steps: list[dict]) -> EpisodeData:
    """Transitions of a stored episode: next_obs is the next step's obs; the last step bootstraps
    nowhere when the episode terminated, and is dropped when it was cut (timeout, abort), since
    the store keeps no state after it."""
    n = len(steps)
    obs = np.stack([s["obs"] for s in steps]).astype(np.float32) if n else np.zeros((0, OBS_DIM), np.float32)
    act = np.stack([s["action"] for s in steps]).astype(np.float32) if n else np.zeros((0, ACT_DIM), np.float32)
    prop = np.stack([s["agent_action"] if s["agent_action"] is not None else np.full(ACT_DIM, np.nan, np.float32)
                     for s in steps]).astype(np.float32) if n else np.zeros((0, ACT_DIM), np.float32)
    human = np.array([s["controller"] == "human" for s in steps], dtype=bool)
    done = np.array([bool(s["terminated"]) for s in steps], dtype=np.float32)
    next_obs = np.concatenate([obs[1:], obs[-1:]]) if n else obs
    valid = np.ones(n, dtype=bool)
    if n and not done[-1]:
        valid[-1] = False
    return EpisodeData(int(episode["id"]), str(episode["mode"]), obs, act, prop, human, next_obs, done, valid)


def stored_rewards(ep: EpisodeData, window_s: float = 1.0, weight: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(reward of each executed step, reward of each overridden proposal): R_I in a
    non-demonstration episode (the human's own steps are stored with 0), 0 in demonstrations."""
    zero = np.zeros(len(ep))
    if ep.mode == "demonstration" or not ep.human.any():
        return zero, zero
    prop = np.where(ep.human[:, None], ep.proposal, 0.0)
    r_i = weight * intervention_reward(np.nan_to_num(prop), ep.action, ep.human, window_s, CONTROL_HZ)
    return np.where(ep.human, 0.0, r_i), r_i


class ActorCriticPhase:
    """CoL on the store's data, for one run (``start``, ``learn_episode``, ``learn_labels``)."""

    def __init__(self, settings: ActorCriticSettings | None = None, seed: int = 0,
                 bc_actor: dict | None = None, resume: dict | None = None):
        """Build from the worker's BC policy (``bc_actor``: its actor state dict) or resume an
        actor-critic checkpoint (``resume``: a state written by ``state_dict``)."""
        s = self.settings = settings or ActorCriticSettings()
        bc = BCConfig.realtime()
        col = replace(s.col, hidden=bc.hidden, activation=bc.activation)
        self.algo = CoL(OBS_DIM, ACT_DIM, col, seed=seed)
        self.reward_model = RewardModel(OBS_DIM, ACT_DIM, s.reward, seed=seed + 1)
        self.rng = np.random.default_rng(seed + 4)
        self.pretrained = False
        if resume is not None:
            self.algo.load_state_dict(resume)
            self.reward_model.load_state_dict(resume["reward_model"])
            self.pretrained = True
        elif bc_actor is not None:
            mean, std = bc_actor["obs_mean"].numpy(), bc_actor["obs_std"].numpy()
            self.algo.set_obs_scaling(mean, std)
            self.algo.actor.load_state_dict(bc_actor)
            self.algo.actor_target.load_state_dict(bc_actor)
            self.reward_model.set_obs_scaling(mean, std)
        else:
            raise ValueError("the actor-critic phase starts from a BC policy or a checkpoint")
        self.expert = ExpertBuffer(OBS_DIM, ACT_DIM, seed=seed + 2)
        self.agent = ReplayBuffer(col.buffer_size, OBS_DIM, ACT_DIM, seed=seed + 3)
        self.sampler = RelabelledSampler(MixedSampler(self.expert, self.agent, col.expert_fraction),
                                         human_reward(self.reward_model))
        self.data = RewardData(OBS_DIM, ACT_DIM)
        self.episodes: dict[int, EpisodeData] = {}
        self.label_ids: set[int] = set()
        self.loss: dict[str, float] = {}
        self.reward_fit: dict[str, float] = {}

    # ---------------------------------------------------------------- data
    def add_episode(self, ep: EpisodeData) -> None:
        """An ended episode into the buffers and R_H's data (no updates)."""
        if ep.id in self.episodes or len(ep) == 0:
            return
        self.episodes[ep.id] = ep
        s, v, h = self.settings, ep.valid, ep.human
        r_exec, r_prop = stored_rewards(ep, s.intervention_window_s, s.intervention_reward_weight)
        if (h & v).any():
            m = h & v
            self.expert.add_batch(ep.obs[m], ep.action[m], r_exec[m], ep.next_obs[m], ep.done[m])
        if v.any():
            self.agent.add_batch(ep.obs[v], ep.action[v], r_exec[v], ep.next_obs[v], ep.done[v])
        over = h & v & np.isfinite(ep.proposal).all(axis=1) & (ep.mode != "demonstration")
        if over.any():
            self.agent.add_batch(ep.obs[over], ep.proposal[over], r_prop[over], ep.next_obs[over], ep.done[over])
            add_overrides(self.data, ep.obs[over], ep.proposal[over], s.reward)
        if h.any():
            add_demonstrations(self.data, ep.obs[h], ep.action[h], s.reward, self.rng)

    def add_labels(self, labels: list[dict]) -> int:
        """Stored labels (``Store.labels_for_run`` rows) of known episodes into R_H's data; returns
        how many were new. A label of an episode not yet added waits for it (call again)."""
        by_episode: dict[int, list] = {}
        for lab in labels:
            if lab["id"] in self.label_ids or lab["episode_id"] not in self.episodes:
                continue
            self.label_ids.add(lab["id"])
            by_episode.setdefault(lab["episode_id"], []).append(
                (lab["t_start"], lab["t_end"], LABEL_VALUE[lab["label"]], lab["source"]))
        for episode_id, rows in by_episode.items():
            ep = self.episodes[episode_id]
            target, weight = stored_label_credit(rows, len(ep), self.settings.replay_label_weight)
            source = "evaluation" if all(r[3] == "live" for r in rows) else "outcome"
            self.data.add(ep.obs, ep.action, target, weight, source)
        return sum(len(r) for r in by_episode.values())

    # ---------------------------------------------------------------- learning
    def fit_reward(self, steps: int) -> None:
        o, a, y, w, _ = self.data.arrays()
        if len(o) and steps:
            self.reward_fit = self.reward_model.fit(o, a, y, w, steps=steps)

    def pretrain(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        """Fit R_H, then pre-train the critic (the actor by BC only) on the data so far."""
        if self.pretrained:
            return
        self.fit_reward(self.settings.reward.fit_steps)
        for _ in range(self.algo.config.pretrain_steps):
            if should_stop():
                return
            self.loss = self.algo.update(self.sampler.sample(self.algo.config.batch_size), pretraining=True)
        self.pretrained = True

    def sync_actor(self, actor_state: dict) -> None:
        """Set actor and target actor to a (BC) policy: the critic then values that policy."""
        self.algo.actor.load_state_dict(actor_state)
        self.algo.actor_target.load_state_dict(actor_state)

    def critic_update(self) -> dict[str, float]:
        """One TD update of the critic (the actor also takes a BC step; callers re-sync it)."""
        if len(self.expert) == 0 and len(self.agent) == 0:
            return {}
        self.loss = self.algo.update(self.sampler.sample(self.algo.config.batch_size), pretraining=True)
        return self.loss

    def updates_for(self, ep: EpisodeData) -> int:
        return round(self.settings.updates_per_step * int(ep.valid.sum()))

    def update(self) -> dict[str, float]:
        if len(self.expert) == 0 and len(self.agent) == 0:
            return {}
        self.loss = self.algo.update(self.sampler.sample(self.algo.config.batch_size))
        return self.loss

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        return {**self.algo.state_dict(), "reward_model": self.reward_model.state_dict()}

    def metrics(self) -> dict[str, float]:
        # the losses keep their names ("loss_bc" continues the BC phase's curve on the dashboard)
        out = {k: float(v) for k, v in self.loss.items() if isinstance(v, (int, float))}
        out.update({"ac_updates": float(self.algo.updates), "expert_samples": float(len(self.expert)),
                    "agent_samples": float(len(self.agent)), "reward_samples": float(len(self.data)),
                    "labels_learned": float(len(self.label_ids))})
        if "accuracy" in self.reward_fit:
            out["reward_accuracy"] = float(self.reward_fit["accuracy"])
        return {k: v for k, v in out.items() if math.isfinite(v)}


def wants_actor_critic(episodes: list[dict]) -> bool:
    """Whether a run has reached the evaluation or RL stage (its phase then stays actor-critic)."""
    return any(e["mode"] in AC_MODES for e in episodes)
