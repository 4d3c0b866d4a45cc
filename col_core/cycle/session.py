"""The BC session of the first two modalities: demonstrations and interventions (SPEC §2).

``run_session`` trains a BC policy from random weights with one simulated participant;
``evaluate_model`` measures a saved model's task completion. The design choices (update rule,
observation scaling, gusts, seeds) are in the package's docstring (``col_core.cycle``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from col_core.cycle.modality import UPDATE_RULES, Modality, schedule
from col_core.envs.quadrotor import ACT_DIM, CONTROL_HZ, OBS_DIM, QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import checkpoint, history_of, learner_of
from col_core.learn.delay import DEFAULT_DELAY_S, ReactionShift, reaction_steps
from col_core.learn.demos import Transitions
from col_core.learn.history import DEFAULT_HISTORY, CurrentObservation, History
from col_core.learn.uncertainty import (
    REQUEST_ESTIMATORS,
    HelpClassifier,
    RequestRule,
    policy_uncertainty,
    takeover_ahead,
)
from col_core.pilots import HumanConfig, SimulatedHuman, quadrotor_human

#: Evaluation episodes are reset from this seed on, far from every training seed.
EVAL_SEED = 1_000_000


@dataclass(frozen=True)
class SessionConfig:
    """One participant training one policy from scratch under one condition."""

    condition: str = "col"
    """"demo" (demonstrations only), "int" (interventions only) or "col" (half and half)."""
    episodes: int = 20
    """Number of episodes N (the seed: 4, 8, 12 or 20)."""
    participant: int = 0
    """Seed of the simulated participant (their noise) and of the policy's initial weights."""
    env_seed_offset: int = 0
    """Episode ``i`` is reset with env seed ``env_seed_offset + i``."""
    gusts: bool = True
    """Gusts during training (SPEC §3's task; see ``run_protocol`` on the seed's calm air)."""
    bc: BCConfig = field(default_factory=BCConfig.realtime)
    """The policy and its update rule (``train_until``)."""
    update_rule: str = "segment"
    """"segment": train on D_H at every hand-back and episode end; "episode": at episode ends."""
    history: int = DEFAULT_HISTORY
    """Observation history k of the policy (``learn/history.py``; 0: memoryless). The simulated
    person sees the current observation only; D_H holds the features."""
    delay_compensation: float = DEFAULT_DELAY_S
    """The person's reaction delay the BC learner undoes, s (``learn/delay.py``): D_H pairs the
    features of step t with the person's action of step t + d, d = delay x the control rate.
    0: the seed's pairs (o_t, a_t)."""
    save_dir: str | None = None
    """If set, each episode's model is also written there (``episode_NNN.pt``) plus ``D_H``."""
    request_rate: float = 0.05
    """Requested interventions: the target share of agent steps on which the agent asks for help
    (``uncertainty.RequestRule``; its uncertainty is ``policy_uncertainty`` of the BC policy)."""
    request_estimator: str = "auto"
    """The uncertainty the request rule reads (``uncertainty.REQUEST_ESTIMATORS``)."""
    human: HumanConfig | None = None
    """The simulated person's settings (None: ``HumanConfig()``; ``watches=False``: they take
    over only when asked)."""

    def __post_init__(self) -> None:
        schedule(self.condition, 0)  # validates the condition
        RequestRule(self.request_rate)  # validates the rate
        if self.request_estimator not in REQUEST_ESTIMATORS:
            raise ValueError(f"unknown request_estimator {self.request_estimator!r}; choose from {REQUEST_ESTIMATORS}")
        if self.episodes < 1:
            raise ValueError("episodes must be >= 1")
        if self.update_rule not in UPDATE_RULES:
            raise ValueError(f"unknown update_rule {self.update_rule!r}; choose from {UPDATE_RULES}")
        History(self.history, OBS_DIM, ACT_DIM)  # validates k
        reaction_steps(self.delay_compensation, CONTROL_HZ)  # validates the delay


@dataclass(frozen=True)
class EpisodeRecord:
    """What happened in one training episode."""

    episode: int
    modality: Modality
    steps: int
    human_steps: int
    """Human-controlled steps in this episode (samples added to D_H)."""
    human_samples: int
    """Human-controlled steps so far in the session (the person's cost; D_H holds as many
    pairs less the last d steps of each stretch the person flew, ``learn/delay.py``)."""
    takeovers: int
    success: bool
    updates: int
    """``train_until`` calls during this episode."""
    minibatches: int
    """Gradient steps taken by those calls (each stops at loss < 0.005 or 2000 steps)."""
    loss: float
    """Minibatch loss at the end of the last update (nan if none yet)."""
    requests: int = 0
    """Requests for help the agent made in this episode (requested interventions)."""
    requested_takeovers: int = 0
    """Take-overs that answered a request (a subset of ``takeovers``)."""


@dataclass
class SessionResult:
    """A finished session: per-episode records, a model per episode and the human dataset."""

    config: SessionConfig
    records: list[EpisodeRecord]
    models: list[dict]
    """The BC checkpoint (``learn/checkpoint.py``: state and history) after each episode (the
    seed saves a model per episode)."""
    obs: np.ndarray
    """D_H inputs (history features; the observations when k = 0), [human_samples, feature_dim]."""
    actions: np.ndarray
    """D_H actions, [human_samples, 4]."""
    trajectory: Transitions | None = None
    """Every step of the session (human- and agent-flown), in order; ``human`` marks D_H's."""
    agent_actions: np.ndarray | None = None
    """The agent's proposal at every step of ``trajectory`` (NaN in demonstrations), [n, 4]:
    on take-over steps, the action the human overrode."""

    @property
    def human_samples(self) -> int:
        """Human-controlled steps of the session (the person's cost)."""
        if self.trajectory is not None:
            return int(self.trajectory.human.sum())
        return self.records[-1].human_samples if self.records else len(self.obs)

    @property
    def final_model(self) -> dict:
        return self.models[-1]


@dataclass
class _Session:
    """Mutable state of a running session (the learner, D_H and what the sensors showed)."""

    config: SessionConfig
    history: History
    env: QuadrotorLandingEnv
    """The task with ``history``'s features as observations."""
    human: SimulatedHuman
    """Sees the current observation of the features only."""
    bc: BC
    shift: ReactionShift
    """Pairs each step's features with the person's answer d steps later (``learn/delay.py``)."""
    obs: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    seen: list = field(default_factory=list)
    human_steps: int = 0
    trained_on: int = 0
    scaled: bool = False
    updates: int = 0
    loss: float = float("nan")
    trace: list = field(default_factory=list)
    """(obs, action, reward, next_obs, terminated, truncated, episode, human, agent_action) per step."""
    proposal: np.ndarray | None = None
    """The agent's proposal at the current step (None in demonstrations)."""
    rule: RequestRule | None = None
    """When the agent asks for help (requested interventions; one rule for the whole session)."""
    requests: int = 0
    classifier: HelpClassifier | None = None
    """"Will need help" (``request_estimator="classifier"``), refitted after supervised episodes."""
    asked: list = field(default_factory=list)
    """Per step of ``trace``: the person's take-over began here in answer to a request."""

    def add(self, obs: np.ndarray, action: np.ndarray) -> None:
        self.obs.append(np.asarray(obs, dtype=np.float32).copy())
        self.actions.append(np.asarray(action, dtype=np.float32).copy())

    def update(self) -> None:
        """The seed's *Update Policy*: on new samples, ``train_until`` on the whole of D_H."""
        if len(self.obs) <= self.trained_on:
            return
        if not self.scaled:
            seen = np.asarray(self.seen, dtype=np.float64)
            self.bc.set_obs_scaling(seen.mean(axis=0), seen.std(axis=0))
            self.scaled = True
        out = self.bc.train_until(np.stack(self.obs), np.stack(self.actions))
        self.trained_on, self.loss = len(self.obs), out["loss_bc"]
        self.updates += 1


def _seed(*parts: int) -> int:
    """A 32-bit seed derived from several integers (independent streams per purpose)."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


def _new_session(config: SessionConfig) -> _Session:
    policy_seed = _seed(config.participant, config.env_seed_offset, 0)
    history = History(config.history, OBS_DIM, ACT_DIM)
    return _Session(
        config=config,
        history=history,
        env=history.wrap(QuadrotorLandingEnv(gusts=config.gusts, n_actions=ACT_DIM)),
        human=CurrentObservation(quadrotor_human(n_actions=ACT_DIM, seed=config.participant, config=config.human),
                                 history),
        bc=BC(history.feature_dim, ACT_DIM, config.bc, seed=policy_seed),
        shift=ReactionShift(reaction_steps(config.delay_compensation, CONTROL_HZ)),
        rule=RequestRule(config.request_rate),
    )


def _control(s: _Session, modality: Modality, obs: np.ndarray) -> tuple[np.ndarray, bool]:
    """One step of the seed's main loop: who acts, and with what."""
    s.proposal = None
    if modality is Modality.DEMONSTRATION:
        return s.human.act(obs), True
    if modality is Modality.INTERVENTION:
        s.proposal = s.bc.act(obs)
        return s.human.supervise(obs, s.proposal)
    if modality is Modality.REQUESTED_INTERVENTION:
        s.proposal = s.bc.act(obs)
        if not s.human.in_control and s.rule.update(_uncertainty(s, obs)) and s.human.request():
            s.requests += 1
        return s.human.supervise(obs, s.proposal)
    raise NotImplementedError(
        f"{modality.name}: learning from evaluation and RL are the later CoL stages (SPEC §1, §4), "
        "run by the CoL actor-critic (``run_full_cycle``), not by this demonstrations + "
        "interventions session, whose BC learner has no critic"
    )


def _uncertainty(s: _Session, obs: np.ndarray) -> float:
    if s.classifier is not None:
        return float(s.classifier(obs)[0])
    estimator = "auto" if s.config.request_estimator == "classifier" else s.config.request_estimator
    return policy_uncertainty(s.bc.actor, obs, estimator)


def _refit_classifier(s: _Session, horizon: int = 10) -> None:
    """Fit "will need help" on every supervised step so far, labelled by the unasked take-overs."""
    supervised = [i for i, row in enumerate(s.trace) if np.isfinite(row[8]).all()]
    if not supervised:
        return
    obs = np.stack([s.trace[i][0] for i in supervised])
    human = np.array([s.trace[i][7] for i in supervised])
    episode = np.array([s.trace[i][6] for i in supervised])
    label, scored = takeover_ahead(human, episode, horizon, np.array([s.asked[i] for i in supervised]))
    if label[scored].any():
        if s.classifier is None:  # the rule's recent values were on the policy's scale
            s.rule = RequestRule(s.config.request_rate)
        s.classifier = HelpClassifier(obs.shape[1], seed=s.config.participant).fit(obs[scored], label[scored])


def _episode(s: _Session, index: int, modality: Modality) -> EpisodeRecord:
    """One training episode; human-controlled steps go to D_H."""
    env_seed = s.config.env_seed_offset + index
    s.human.reset(_seed(s.config.participant, env_seed, 1))
    obs, _ = s.env.reset(seed=env_seed)
    updates_before, grads_before, requests_before = s.updates, s.bc.updates, s.requests
    steps, human_steps, was_human = 0, 0, False
    answered = s.human.requested_takeovers
    while True:
        if not s.scaled:
            s.seen.append(obs)
        action, human = _control(s, modality, obs)
        pair = s.shift.push(index, obs, action, human)
        if pair is not None:
            s.add(*pair)  # the seed stores (o, a_H) when the human acts; here a_H answers o d steps back
        if human:
            human_steps += 1
            s.human_steps += 1
        elif was_human and s.config.update_rule == "segment":
            s.update()  # hand-back: the segment just ended
        was_human = human
        nxt, reward, terminated, truncated, info = s.env.step(action)
        s.asked.append(s.human.requested_takeovers > answered)
        answered = s.human.requested_takeovers
        proposal = np.full(ACT_DIM, np.nan, np.float32) if s.proposal is None else s.proposal
        s.trace.append((obs, np.asarray(action, np.float32), reward, nxt, float(terminated), truncated,
                        index, human, np.asarray(proposal, np.float32)))
        obs = nxt
        steps += 1
        if terminated or truncated:
            break
    s.shift.end(index)
    s.update()
    if s.config.request_estimator == "classifier" and modality is not Modality.DEMONSTRATION:
        _refit_classifier(s)
    return EpisodeRecord(index, modality, steps, human_steps, s.human_steps, s.human.takeovers,
                         bool(info["success"]), s.updates - updates_before,
                         s.bc.updates - grads_before, s.loss, s.requests - requests_before,
                         s.human.requested_takeovers)


def _save(s: _Session, index: int, models: list[dict]) -> None:
    # state_dict() holds references to live tensors: copy, or every snapshot is the last model.
    models.append(copy.deepcopy(checkpoint(s.bc, s.history)))
    if s.config.save_dir is not None:
        out = Path(s.config.save_dir)
        out.mkdir(parents=True, exist_ok=True)
        torch.save(models[-1], out / f"episode_{index:03d}.pt")


def run_session(config: SessionConfig, modalities: list[Modality] | None = None) -> SessionResult:
    """Train a BC policy from random weights with one participant under one condition.

    Args:
        config: condition, number of episodes, seeds and the update rule.
        modalities: the modality of each episode (demonstration or intervention); default
            ``schedule(config.condition, config.episodes)``.

    Returns:
        The per-episode records, a model after each episode, the human dataset D_H and the
        trajectory of every step with the agent's proposals.
    """
    s = _new_session(config)
    records, models = [], []
    for i, modality in enumerate(schedule(config.condition, config.episodes) if modalities is None else modalities):
        records.append(_episode(s, i, modality))
        _save(s, i, models)
    obs = np.stack(s.obs) if s.obs else np.zeros((0, s.history.feature_dim), np.float32)
    actions = np.stack(s.actions) if s.actions else np.zeros((0, ACT_DIM), np.float32)
    if config.save_dir is not None:
        np.savez(Path(config.save_dir) / "human_data.npz", obs=obs, actions=actions)
    trajectory, proposals = _trajectory(s.trace, s.history.feature_dim)
    return SessionResult(config, records, models, obs, actions, trajectory, proposals)


def _trajectory(trace: list, obs_dim: int = OBS_DIM) -> tuple[Transitions, np.ndarray]:
    """The session's steps as ``Transitions`` and the agent's proposals beside them."""
    cols = list(zip(*trace)) if trace else [[]] * 9
    o, a, r, nxt, done, trunc, ep, human, prop = cols
    empty_obs, empty_act = np.zeros((0, obs_dim), np.float32), np.zeros((0, ACT_DIM), np.float32)
    t = Transitions(
        obs=np.asarray(o, np.float32) if trace else empty_obs,
        action=np.asarray(a, np.float32) if trace else empty_act,
        reward=np.asarray(r, np.float32), next_obs=np.asarray(nxt, np.float32) if trace else empty_obs,
        done=np.asarray(done, np.float32), truncated=np.asarray(trunc, bool),
        episode=np.asarray(ep, np.int64), human=np.asarray(human, bool))
    return t, np.asarray(prop, np.float32) if trace else empty_act


def load_policy(state_dict: dict) -> BC:
    """A BC policy rebuilt from a saved checkpoint; it acts on its history's features."""
    return learner_of(state_dict, "session model")


def evaluate_model(state_dict: dict, episodes: int = 100, seed: int = EVAL_SEED, gusts: bool = True) -> dict:
    """Task completion of a saved model: the seed's 100 evaluation runs, gusts on.

    Args:
        state_dict: a model saved by ``run_session`` (flown with the history it was trained on).
        episodes: evaluation runs (the seed: 100).
        seed: run ``i`` is reset with ``seed + i`` (the same runs for every model).
        gusts: gusts during evaluation.

    Returns:
        ``evaluate``'s dict plus ``completion``, the percentage of successful landings.
    """
    env = history_of(state_dict).wrap(QuadrotorLandingEnv(gusts=gusts, n_actions=ACT_DIM))
    result = evaluate(env, load_policy(state_dict), episodes, seed)
    result["completion"] = 100.0 * result["success_rate"]
    return result
