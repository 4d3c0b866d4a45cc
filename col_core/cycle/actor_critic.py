"""The CoL actor-critic of the cycle's last stages (evaluations, RL): one learner, offline and live.

``run_full_cycle`` (``full.py``, simulated people) and the live worker (``app/actor_critic.py``,
the store's rows) both learn with ``ActorCritic``: the CoL agent (``cycle_col``) whose actor
starts as the BC policy of the first two stages, the human reward model R_H, the expert buffer
R_E (D_H), the agent buffer R and the sampler that adds R_H to every drawn batch. What differs
between the two is only where the steps come from, so each keeps an adapter that turns its
data into ``add_steps`` calls and its labels into R_H's data.

- ``add_steps``: a chunk of steps (a session, an ended episode). Human steps go to R_E, every
  executed step to R, and at each take-over step the agent's overridden proposal joins R too,
  charged its R_I (HIRL-style: the blocked action is followed by the state the correction led
  to); R_H learns the human (s, a) as good (with random actions at those states as bad) and the
  overridden proposals as bad. Stored rewards hold R_I (and the env-reward option); R_H is
  added when a batch is drawn, so a refitted reward model counts at once.
- ``fit_reward``, ``train`` (pre-training: the actor learns by BC only while the critic learns
  the human rewards, ``pretrain_loss="bc+q1"``), ``sync_actor``, ``state_dict``; both take a
  ``progress(done, total)`` callback (the live worker's progress bar, ``app/worker/status.py``).
- ``VersionSelection``: which version the live sim flies (champion and challenger, judged by
  ``col_core.learn.selection.SequentialTest``). Pure bookkeeping; the live worker asks it.

Seeds: from one ``seed``, the CoL agent takes ``seed``, R_H ``seed + 1``, R_E ``seed + 2``, R
``seed + 3`` and the generator of R_H's random actions (and the offline cycle's exploration
noise) ``seed + 4``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from col_core.envs.quadrotor import CONTROL_HZ
from col_core.learn.buffers import ExpertBuffer, MixedSampler, ReplayBuffer
from col_core.learn.checkpoint import checkpoint
from col_core.learn.col import CoL, CoLConfig
from col_core.learn.delay import DEFAULT_DELAY_S, reaction_steps, shifted_pairs
from col_core.learn.history import History
from col_core.learn.losses import LossWeights
from col_core.learn.preferences import PreferenceData, PreferenceRewardConfig, PreferenceRewardModel
from col_core.learn.reward import (
    RelabelledSampler,
    RewardData,
    RewardModel,
    RewardModelConfig,
    add_demonstrations,
    add_overrides,
    human_reward,
    intervention_reward,
)
from col_core.learn.selection import KEPT, SequentialTest
from col_core.vocab import RewardSource

Progress = Callable[[int, int], None]
"""A long loop's progress callback: ``progress(done, total)`` after each of its ``total`` steps."""


def cycle_col() -> CoLConfig:
    """The actor-critic of the last stages: the seed's CoL loss with the documented remedies.

    Actor and critic take the session's BC architecture (130-72-40 ReLU) so the actor starts
    as the session's policy. ``pretrain_steps`` are the critic's pre-training updates on the
    data of the first two stages (``pretrain_loss="bc+q1"``: the actor learns by BC only while
    the critic learns the human rewards, "critic added as the human becomes supervisor").
    Measured remedies against losing what the demonstrations taught (docs/learning.md):
    ``q_scale="mean_abs"`` (actor Q term of order 1), actor weight **0.01** instead of 1 (at
    0.1 and above the critic's action gradient, learnt from ~1k agent steps, wrecks the policy),
    actor lr **1e-5** instead of 1e-3 (at 1e-4 BC alone over-fits the few hundred human samples
    and success falls). Gaussian exploration noise 0.1.
    """
    return CoLConfig(weights=LossWeights(actor=0.01), batch_size=256, actor_lr=1e-5, critic_lr=1e-4,
                     pretrain_steps=2000, pretrain_loss="bc+q1", q_scale="mean_abs", noise="gaussian",
                     noise_sigma=0.1, buffer_size=100_000)


@dataclass(frozen=True)
class ActorCriticConfig:
    """What the actor-critic learns with, offline (``FullCycleConfig``) and live
    (``ActorCriticSettings``) alike."""

    col: CoLConfig = field(default_factory=cycle_col)
    """The CoL agent; ``hidden`` and ``activation`` are taken from the BC policy it starts from."""
    reward: RewardModelConfig = field(default_factory=RewardModelConfig)
    """R_H: network, what it learns from, ``fit_steps`` for its first fit."""
    refit_steps: int = 200
    """R_H updates after new labels (warm start)."""
    updates_per_step: float = 1.0
    """Actor-critic updates after each evaluation / RL episode, per step flown."""
    intervention_window_s: float = 1.0
    """R_I also covers the agent's steps this long before each take-over."""
    intervention_reward_weight: float = 1.0
    """Weight of R_I in the critic's reward (0: R_H only)."""
    delay_compensation: float = DEFAULT_DELAY_S
    """The person's reaction delay the actor's L_BC undoes, s (``learn/delay.py``): R_E holds each
    step's features with the person's action d steps later (the critic's other buffer keeps the
    executed transitions); 0: the seed's pairs."""
    reward_source: str = RewardSource.GOOD_BAD.value
    """What R_H learns from (``vocab.RewardSource``): "good-bad" (``RewardModel``: good / bad
    labels, demonstrations, overridden proposals) or "preferences" (``PreferenceRewardModel``:
    answers to "A or B?", with ``reward``'s network, reward range and fit steps)."""

    def __post_init__(self) -> None:
        if self.reward_source not in {r.value for r in RewardSource}:
            raise ValueError(f"reward_source must be one of {[r.value for r in RewardSource]}, got {self.reward_source!r}")
        if self.refit_steps < 0 or self.updates_per_step < 0:
            raise ValueError("refit_steps and updates_per_step must be >= 0")
        if self.intervention_window_s < 0:
            raise ValueError("intervention_window_s must be >= 0")
        reaction_steps(self.delay_compensation, CONTROL_HZ)  # validates it

    @property
    def delay_steps(self) -> int:
        return reaction_steps(self.delay_compensation, CONTROL_HZ)


def intervention_rewards(proposal, action, human, window_s: float, control_hz: float,
                         weight: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """R_I of one intervention episode, as stored: (reward of each executed step, reward of each
    overridden proposal). The human's own steps are stored with 0; the agent's steps before a
    take-over and its overridden proposals with ``weight`` times ``intervention_reward``
    (``proposal`` is read on take-over steps only)."""
    human = np.asarray(human, dtype=bool)
    r_i = weight * intervention_reward(proposal, action, human, window_s, control_hz)
    return np.where(human, 0.0, r_i), r_i


class ActorCritic:
    """CoL with R_H on the cycle's data: ``start_from``, ``add_steps``, ``fit_reward``, ``train``."""

    def __init__(self, history: History, col: CoLConfig, reward: RewardModelConfig, seed: int = 0,
                 reward_source: str = RewardSource.GOOD_BAD.value, delay_steps: int = 0):
        self.history = history
        self.delay_steps = int(delay_steps)
        """R_E pairs a step with the person's action this many steps later (``learn/delay.py``)."""
        dim, act_dim = history.feature_dim, history.act_dim
        self.algo = CoL(dim, act_dim, col, seed=seed)
        self.reward_source = RewardSource(reward_source)
        if self.reward_source is RewardSource.PREFERENCES:  # R_H from answers to "A or B?"
            self.reward_model = PreferenceRewardModel(dim, act_dim, PreferenceRewardConfig.like(reward), seed=seed + 1)
        else:
            self.reward_model = RewardModel(dim, act_dim, reward, seed=seed + 1)
        self.preferences = PreferenceData(dim, act_dim)
        self.reward_config = reward
        self.expert = ExpertBuffer(dim, act_dim, seed=seed + 2)
        self.agent = ReplayBuffer(col.buffer_size, dim, act_dim, seed=seed + 3)
        self.sampler = RelabelledSampler(MixedSampler(self.expert, self.agent, col.expert_fraction),
                                         human_reward(self.reward_model))
        # Before the person has flown a step (a run that starts in Evaluation or RL) R_E is empty:
        # the batches come from R alone, relabelled alike, instead of failing on an empty R_E.
        self._agent_only = RelabelledSampler(MixedSampler(self.expert, self.agent, 0.0),
                                             human_reward(self.reward_model))
        self.data = RewardData(dim, act_dim)
        self.rng = np.random.default_rng(seed + 4)
        self.loss: dict[str, float] = {}
        self.reward_fit: dict[str, float] = {}
        self.reward_fits: list[dict] = []

    # ---------------------------------------------------------------- start
    def start_from(self, bc_actor: dict) -> None:
        """Actor and target actor := the BC policy (its weights and input scales); R_H takes
        the same input scales."""
        mean, std = bc_actor["obs_mean"].numpy(), bc_actor["obs_std"].numpy()
        self.algo.set_obs_scaling(mean, std)
        self.sync_actor(bc_actor)
        self.reward_model.set_obs_scaling(mean, std)

    def load_state_dict(self, state: dict) -> None:
        """Resume a checkpoint written by ``state_dict`` (networks, optimisers, R_H)."""
        kind = state["reward_model"].get("algo", type(self.reward_model).__name__)
        if kind != type(self.reward_model).__name__:
            raise ValueError(f"the checkpoint's R_H is a {kind}, this learner's a {type(self.reward_model).__name__} "
                             f"(reward_source {self.reward_source.value!r})")
        self.algo.load_state_dict(state)
        self.reward_model.load_state_dict(state["reward_model"])

    def state_dict(self, **extra) -> dict:
        """The checkpoint: the CoL learner with its history (``checkpoint``) and R_H."""
        return checkpoint(self.algo, self.history, reward_model=self.reward_model.state_dict(), **extra)

    def sync_actor(self, actor_state: dict) -> None:
        """Set actor and target actor to a policy; the critic, the optimisers and R_H keep what
        they learnt."""
        self.algo.actor.load_state_dict(actor_state)
        self.algo.actor_target.load_state_dict(actor_state)

    def actor_state(self) -> dict:
        return self.algo.actor.state_dict()

    # ---------------------------------------------------------------- data
    def add_steps(self, obs, action, reward, next_obs, done, human, proposal=None, proposal_reward=None,
                  valid=None, episode=None) -> None:
        """A chunk of executed steps (features, actions, stored rewards, next features, done,
        who flew) into R_E, R and R_H's data.

        ``proposal``: the agent's overridden proposal at each step (finite on the take-over
        steps whose proposal joins R with ``proposal_reward`` and R_H's data as bad; NaN
        elsewhere; None: none). ``valid``: the steps that form a transition (None: all); the
        others (a cut-short episode's last step, whose next state is unknown) stay out of the
        buffers, but their human (s, a) still teach R_H."""
        human = np.asarray(human, dtype=bool)
        valid = np.ones(len(human), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        m = human & valid
        if self.delay_steps and m.any():  # R_E: (features_t, the person's a_{t+d}), t's transition
            src, dst = shifted_pairs(np.zeros(len(human), int) if episode is None else episode, human, self.delay_steps)
            keep = valid[src]
            src, dst = src[keep], dst[keep]
            if len(src):
                self.expert.add_batch(obs[src], action[dst], reward[src], next_obs[src], done[src])
        elif m.any():
            self.expert.add_batch(obs[m], action[m], reward[m], next_obs[m], done[m])
        if valid.any():
            self.agent.add_batch(obs[valid], action[valid], reward[valid], next_obs[valid], done[valid])
        if proposal is not None:
            over = m & np.isfinite(proposal).all(axis=1)
            if over.any():
                self.agent.add_batch(obs[over], proposal[over], proposal_reward[over], next_obs[over], done[over])
                add_overrides(self.data, obs[over], proposal[over], self.reward_config)
        if human.any():
            add_demonstrations(self.data, obs[human], action[human], self.reward_config, self.rng)

    def empty(self) -> bool:
        return len(self.expert) == 0 and len(self.agent) == 0

    # ---------------------------------------------------------------- learning
    def fit_reward(self, steps: int, progress: Progress | None = None) -> dict[str, float]:
        """``steps`` updates of R_H on its data so far (nothing without data or steps): the good /
        bad data, or with ``reward_source`` "preferences" the answered pairs (``preferences``);
        ``progress(done, steps)`` after each."""
        if self.reward_source is RewardSource.PREFERENCES:
            if len(self.preferences) and steps:
                self.reward_fit = self.reward_model.fit(self.preferences, steps=steps, progress=progress)
                self.reward_fits.append({**self.reward_fit, "updates": self.reward_model.updates})
            return self.reward_fit
        o, a, y, w, _ = self.data.arrays()
        if len(o) and steps:
            self.reward_fit = self.reward_model.fit(o, a, y, w, steps=steps, progress=progress)
            self.reward_fits.append({**self.reward_fit, "updates": self.reward_model.updates})
        return self.reward_fit

    def train(self, n: int, pretraining: bool = False, should_stop: Callable[[], bool] | None = None,
              progress: Progress | None = None) -> int:
        """``n`` CoL updates on batches from R_E and R (``pretraining``: the actor by BC only);
        returns how many ran (fewer when ``should_stop`` says so; none on empty buffers).
        ``progress(done, n)`` after each update (the worker shows pre-training's progress)."""
        if self.empty():
            return 0
        batch_size = self.algo.config.batch_size
        sampler = self.sampler if len(self.expert) else self._agent_only
        for i in range(n):
            if should_stop is not None and should_stop():
                return i
            self.loss = self.algo.update(sampler.sample(batch_size), pretraining=pretraining)
            if progress is not None:
                progress(i + 1, n)
        return n


class VersionSelection:
    """Which actor-critic version the sim flies and the run keeps (champion and challenger).

    Live RL from a reward model learnt on ~100 labels can make the policy worse, and nothing
    in the losses says so (docs/learning.md). So every new version is judged by what it does:
    it flies Evaluation / RL episodes (the worker publishes nothing else meanwhile), scored by
    the live adapter's ``episode_score``, in blocks of ``block`` until
    ``col_core.learn.selection.SequentialTest`` decides: kept when its mean is clearly not
    below the champion's (minus ``tolerance``), rejected when clearly below, and after
    ``max_episodes`` by the sign of the difference (``max_episodes = block``: one block decides,
    the rule before; measured error rates in docs/learning.md). It becomes the kept version
    ("champion") if kept; otherwise the sim goes back to the champion's weights (published as a
    new version, whose episodes add to the champion's record, so a lucky first block does not
    stay the bar for ever) and the actor restarts from them, while the critic and R_H keep what
    they learnt. The first version (the BC policy after the critic's pre-training) is the first
    champion; its first block sets its record. A kept version's record is the block that beat
    the old one, so with ``tolerance`` 0 the bar never drifts down (with a tolerance > 0 it
    can, by up to that much per kept version: measured with 0.02, docs/learning.md).

    The worker asks ``record`` after each ended episode and publishes what the answer says
    (``"next"``: publish the learner's state as the new candidate; ``"revert"``: reset the
    actor to ``champion_actor`` and publish that).
    """

    def __init__(self, block: int, tolerance: float, max_episodes: int | None = None, z: float = 1.645):
        if block < 1 or not (math.isfinite(tolerance) and tolerance >= 0):
            raise ValueError("block must be >= 1 and tolerance >= 0")
        self.block, self.tolerance = int(block), float(tolerance)
        self.max_episodes = self.block if max_episodes is None else int(max_episodes)
        self.z = float(z)
        self.test = SequentialTest(self.block, self.max_episodes, self.z, self.tolerance)
        self.champion: int | None = None
        self.champion_scores: list[float] = []
        self.champion_actor: dict | None = None
        self.testing: int | None = None
        self.testing_actor: dict | None = None
        self.testing_is_champion = False
        self.scores: list[float] = []
        self.decisions: list[dict] = []

    @property
    def champion_score(self) -> float:
        return float(np.mean(self.champion_scores)) if self.champion_scores else math.nan

    def start(self, version: int, actor_state: dict) -> None:
        """The first version: the champion, whose first block sets its record."""
        self.champion_actor, self.champion_scores = _copy_state(actor_state), []
        self.candidate(version, actor_state, is_champion=True)

    def candidate(self, version: int, actor_state: dict, is_champion: bool = False) -> None:
        """A newly published version: it flies the next block (``is_champion``: the champion's
        weights again, under the newest number)."""
        self.testing, self.testing_actor, self.testing_is_champion = version, _copy_state(actor_state), is_champion
        self.scores = []
        if is_champion:
            self.champion = version

    def record(self, version: int | None, score: float | None) -> str | None:
        """One ended episode's score; returns None (keep flying), "next" or "revert"."""
        if score is None or self.testing is None or version != self.testing:
            return None  # flown (or begun) with another version: it judges neither
        self.scores.append(float(score))
        mean = float(np.mean(self.scores))
        if self.testing_is_champion:  # the champion's weights fly one block, which joins its record
            if len(self.scores) < self.block:
                return None
            self.champion_scores += self.scores
            self.decisions.append({"version": self.testing, "score": mean, "decision": "champion",
                                   "champion_score": self.champion_score, "episodes": len(self.scores)})
            return "next"
        decision = self.test.decide(self.scores, self.champion_scores)
        if decision is None:
            return None  # not clear yet: another block
        bar, keep = self.champion_score, decision == KEPT
        self.decisions.append({"version": self.testing, "score": mean, "decision": decision,
                               "champion_score": bar, "episodes": len(self.scores)})
        if keep:
            self.champion, self.champion_actor, self.champion_scores = self.testing, self.testing_actor, list(self.scores)
            return "next"
        return "revert"

    def state_dict(self) -> dict:
        return {"block": self.block, "tolerance": self.tolerance, "max_episodes": self.max_episodes, "z": self.z,
                "champion": self.champion,
                "champion_scores": list(self.champion_scores), "champion_actor": self.champion_actor,
                "testing": self.testing, "testing_actor": self.testing_actor,
                "testing_is_champion": self.testing_is_champion, "scores": list(self.scores),
                "decisions": list(self.decisions)}

    def load_state_dict(self, d: dict) -> None:
        self.champion, self.champion_scores = d["champion"], list(d["champion_scores"])
        self.champion_actor, self.testing, self.testing_actor = d["champion_actor"], d["testing"], d["testing_actor"]
        self.testing_is_champion, self.scores = bool(d["testing_is_champion"]), list(d["scores"])
        self.decisions = list(d.get("decisions", []))

    def metrics(self) -> dict[str, float]:
        out = {"champion_version": self.champion, "champion_score": self.champion_score,
               "champion_episodes": len(self.champion_scores),
               "selection_kept": sum(d["decision"] == "kept" for d in self.decisions),
               "selection_rejected": sum(d["decision"] == "rejected" for d in self.decisions)}
        return {k: float(v) for k, v in out.items() if v is not None and math.isfinite(float(v))}


def _copy_state(state: dict | None) -> dict | None:
    return None if state is None else {k: v.detach().clone() if isinstance(v, torch.Tensor) else v
                                       for k, v in state.items()}
