"""The Cycle-of-Learning with demonstrations and interventions, run offline with simulated people.

This is the seed's AAAI-19 chapter, "Combining Learning from Human Demonstrations and
Interventions" (SPEC §2): a BC policy ``pi`` (``BCConfig.realtime()``: MLP 130-72-40, RMSProp
1e-4) starts from random weights; a participant either demonstrates (flies whole episodes) or
supervises the agent and intervenes (takes over, corrects, hands back). Only human-controlled
steps are stored in the human dataset ``D_H`` and counted as human samples (the seed's count,
and the reason interventions need fewer samples). A model is saved after every episode.

Choices where the seed is vague or where offline use differs from the seed:

- **When the policy is updated.** The seed's *Update Policy* procedure is a separate thread that
  watches the size of ``D_H`` and, on new samples, trains on minibatches of 64 until the loss
  is below 0.005 or 2000 updates have run, concurrently with the control loop. Offline there is
  no wall clock to race, so we update at the end of every human segment instead
  (``update_rule="segment"``): when the person hands control back during an intervention, and
  at the end of every episode, provided ``D_H`` has grown since the last update. The update
  takes effect from the next control step on, as the thread's would after its first minibatch.
  ``update_rule="episode"`` updates only at episode ends (a slower thread).
- **Observation scaling.** The network scales its inputs by a fixed mean and std
  (``networks.py``). We take them from every observation seen in the session up to the first
  update (agent- and human-flown steps alike: what the sensors showed, not human samples) and
  never change them afterwards, so every saved model is self-contained. In a demonstration
  session this is the first demonstration; in an intervention session, the first episode up
  to the end of the first human segment. Before that the random policy sees raw inputs.
- **Gusts.** On by default (SPEC §3's task). The seed's demonstrations + interventions study
  predates its gust model, which arrives with the later CoL chapter ("a modified version of the
  environment ... in a simulated gusty environment"); ``gusts=False`` is that study's calm air.
- **Seeds.** Episode ``i`` of a session starts from env seed ``env_seed_offset + i``; the
  simulated person's noise and the policy's initial weights are derived from the participant
  and these seeds, so a session is a deterministic function of its config.

The last two modalities (learning from evaluation, then RL: SPEC §1) are run by the CoL
actor-critic, not by the BC session: ``run_full_cycle`` chains demonstrations -> interventions
(``run_session``) -> evaluations (the agent flies, ``SimulatedEvaluator`` presses good / bad,
the human reward model R_H is refitted) -> RL (rewards from R_H), and measures the success rate
after each stage. ``AdvantageSwitching`` is SPEC §1 (c). Design and measurements:
docs/learning.md, "Evaluations, the human reward model and RL".
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import math
import multiprocessing
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path

import numpy as np
import torch

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.learn.bc import BC, BCConfig
from col_core.learn.buffers import ExpertBuffer, MixedSampler, ReplayBuffer
from col_core.learn.checkpoint import checkpoint, history_of, learner_of
from col_core.learn.col import CoL, CoLConfig
from col_core.learn.demos import Transitions
from col_core.learn.history import DEFAULT_HISTORY, CurrentObservation, History
from col_core.learn.losses import LossWeights
from col_core.learn.reward import (
    CreditConfig,
    RelabelledSampler,
    RewardData,
    RewardModel,
    RewardModelConfig,
    add_demonstrations,
    add_evaluations,
    add_overrides,
    human_reward,
    intervention_reward,
)
from col_core.learn.trainer import GaussianNoise, OUNoise, ZeroNoise
from col_core.pilots import (
    EvaluatorConfig,
    SimulatedEvaluator,
    SimulatedHuman,
    quadrotor_human,
)

OBS_DIM, ACT_DIM = 15, 4
CONDITIONS = ("demo", "int", "col")
UPDATE_RULES = ("segment", "episode")
#: Evaluation episodes are reset from this seed on, far from every training seed.
EVAL_SEED = 1_000_000


class Modality(Enum):
    """How the person interacts in one episode (the CoL's four modalities, SPEC §1)."""

    DEMONSTRATION = "demonstration"
    INTERVENTION = "intervention"
    AUTONOMOUS = "autonomous"
    """The agent flies alone; a take-over is still possible and recorded as an intervention."""
    EVALUATION = "evaluation"
    RL = "rl"


def schedule(condition: str, episodes: int) -> list[Modality]:
    """The modality of each episode of a session.

    "col" runs ``episodes // 2`` demonstrations, then the rest as interventions (the seed: "an
    equal number of demonstrations and interventions"; 4 episodes = 2 + 2).
    """
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose from {CONDITIONS}")
    if condition == "demo":
        return [Modality.DEMONSTRATION] * episodes
    if condition == "int":
        return [Modality.INTERVENTION] * episodes
    half = episodes // 2
    return [Modality.DEMONSTRATION] * half + [Modality.INTERVENTION] * (episodes - half)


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
    save_dir: str | None = None
    """If set, each episode's model is also written there (``episode_NNN.pt``) plus ``D_H``."""

    def __post_init__(self) -> None:
        schedule(self.condition, 0)  # validates the condition
        if self.episodes < 1:
            raise ValueError("episodes must be >= 1")
        if self.update_rule not in UPDATE_RULES:
            raise ValueError(f"unknown update_rule {self.update_rule!r}; choose from {UPDATE_RULES}")
        History(self.history, OBS_DIM, ACT_DIM)  # validates k


@dataclass(frozen=True)
class EpisodeRecord:
    """What happened in one training episode."""

    episode: int
    modality: Modality
    steps: int
    human_steps: int
    """Human-controlled steps in this episode (samples added to D_H)."""
    human_samples: int
    """Size of D_H after this episode (human samples so far)."""
    takeovers: int
    success: bool
    updates: int
    """``train_until`` calls during this episode."""
    minibatches: int
    """Gradient steps taken by those calls (each stops at loss < 0.005 or 2000 steps)."""
    loss: float
    """Minibatch loss at the end of the last update (nan if none yet)."""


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
        return len(self.obs)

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
    obs: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    seen: list = field(default_factory=list)
    trained_on: int = 0
    scaled: bool = False
    updates: int = 0
    loss: float = float("nan")
    trace: list = field(default_factory=list)
    """(obs, action, reward, next_obs, terminated, truncated, episode, human, agent_action) per step."""
    proposal: np.ndarray | None = None
    """The agent's proposal at the current step (None in demonstrations)."""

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
        human=CurrentObservation(quadrotor_human(n_actions=ACT_DIM, seed=config.participant), history),
        bc=BC(history.feature_dim, ACT_DIM, config.bc, seed=policy_seed),
    )


def _control(s: _Session, modality: Modality, obs: np.ndarray) -> tuple[np.ndarray, bool]:
    """One step of the seed's main loop: who acts, and with what."""
    s.proposal = None
    if modality is Modality.DEMONSTRATION:
        return s.human.act(obs), True
    if modality is Modality.INTERVENTION:
        s.proposal = s.bc.act(obs)
        return s.human.supervise(obs, s.proposal)
    raise NotImplementedError(
        f"{modality.name}: learning from evaluation and RL are the later CoL stages (SPEC §1, §4), "
        "run by the CoL actor-critic (``run_full_cycle``), not by this demonstrations + "
        "interventions session, whose BC learner has no critic"
    )


def _episode(s: _Session, index: int, modality: Modality) -> EpisodeRecord:
    """One training episode; human-controlled steps go to D_H."""
    env_seed = s.config.env_seed_offset + index
    s.human.reset(_seed(s.config.participant, env_seed, 1))
    obs, _ = s.env.reset(seed=env_seed)
    updates_before, grads_before = s.updates, s.bc.updates
    steps, human_steps, was_human = 0, 0, False
    while True:
        if not s.scaled:
            s.seen.append(obs)
        action, human = _control(s, modality, obs)
        if human:
            s.add(obs, action)  # the seed stores (o, a_H) only when the human acts
            human_steps += 1
        elif was_human and s.config.update_rule == "segment":
            s.update()  # hand-back: the segment just ended
        was_human = human
        nxt, reward, terminated, truncated, info = s.env.step(action)
        proposal = np.full(ACT_DIM, np.nan, np.float32) if s.proposal is None else s.proposal
        s.trace.append((obs, np.asarray(action, np.float32), reward, nxt, float(terminated), truncated,
                        index, human, np.asarray(proposal, np.float32)))
        obs = nxt
        steps += 1
        if terminated or truncated:
            break
    s.update()
    return EpisodeRecord(index, modality, steps, human_steps, len(s.obs), s.human.takeovers,
                         bool(info["success"]), s.updates - updates_before,
                         s.bc.updates - grads_before, s.loss)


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


@dataclass(frozen=True)
class ProtocolRow:
    """One condition at one episode count, across participants."""

    condition: str
    episodes: int
    completion: tuple[float, ...]
    """Task completion % of each participant's final model."""
    samples: tuple[int, ...]
    """Human samples used by each participant."""
    completion_mean: float
    completion_se: float
    samples_mean: float
    samples_se: float


def mean_se(values) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for a single value)."""
    v = np.asarray(values, dtype=np.float64)
    se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0
    return float(v.mean()), se


def _row(condition: str, episodes: int, completion, samples) -> ProtocolRow:
    return ProtocolRow(condition, episodes, tuple(completion), tuple(samples),
                       *mean_se(completion), *mean_se(samples))


def _protocol_job(config: SessionConfig, eval_episodes: int) -> tuple[float, int]:
    """One session and the evaluation of its final model: (completion %, human samples)."""
    result = run_session(config)
    completion = evaluate_model(result.final_model, eval_episodes, gusts=config.gusts)["completion"]
    return completion, result.human_samples


def _worker_init() -> None:
    torch.set_num_threads(1)  # one process per core; torch's own threads would fight them


def _protocol_configs(participants, episode_counts, conditions, base: SessionConfig):
    """One session per (participant, condition, N), each from a random policy, like the seed.

    The conditions of a participant at one N share start positions (env seeds), so conditions
    are compared on the same flights; different N and participants get different ones.
    """
    return {(c, n, p): replace(base, condition=c, episodes=n, participant=p,
                               env_seed_offset=10_000 * (p + 1) + 100 * n)
            for p in range(participants) for n in episode_counts for c in conditions}


def run_protocol(participants: int = 4, episode_counts=(4, 8, 12, 20), conditions=CONDITIONS,
                 eval_episodes: int = 100, workers: int = 1, bc: BCConfig | None = None,
                 update_rule: str = "segment", gusts: bool = True, history: int = DEFAULT_HISTORY
                 ) -> list[ProtocolRow]:
    """The seed's experimental protocol with simulated participants (SPEC §2).

    Args:
        participants: simulated participants (the seed: 4).
        episode_counts: episodes per session (the seed: 4, 8, 12, 20).
        conditions: among "demo", "int", "col".
        eval_episodes: evaluation runs per final model (the seed: 100).
        workers: processes; >1 runs sessions in a ``ProcessPoolExecutor``.
        bc: policy and update rule (default ``BCConfig.realtime()``).
        update_rule: see ``SessionConfig.update_rule``.
        gusts: gusts in training and evaluation. The seed's demonstrations + interventions
            study ran in calm air; its gusts came with the later CoL chapter, whose task is "a
            modified version" of this one "in a simulated gusty environment".
        history: the policies' observation history k (``SessionConfig.history``).

    Returns:
        One row per (condition, N), in the order of ``conditions`` then ``episode_counts``.
    """
    if participants < 1 or eval_episodes < 1 or workers < 1:
        raise ValueError("participants, eval_episodes and workers must be >= 1")
    base = SessionConfig(bc=bc or BCConfig.realtime(), update_rule=update_rule, gusts=gusts, history=history)
    out = _run_jobs(_protocol_configs(participants, episode_counts, conditions, base), eval_episodes, workers)
    rows = []
    for c in conditions:
        for n in episode_counts:
            runs = [out[(c, n, p)] for p in range(participants)]
            rows.append(_row(c, n, [r[0] for r in runs], [r[1] for r in runs]))
    return rows


def _run_jobs(configs: dict, eval_episodes: int, workers: int) -> dict:
    """``_protocol_job`` for every config, in this process or in a pool of ``workers``."""
    if workers == 1:
        return {k: _protocol_job(cfg, eval_episodes) for k, cfg in configs.items()}
    # spawn, not fork: a forked child of a process that has used torch's threads can hang.
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init) as pool:
        futures = {k: pool.submit(_protocol_job, cfg, eval_episodes) for k, cfg in configs.items()}
        return {k: f.result() for k, f in futures.items()}


# ---------------------------------------------------------------------------- switching functions
#: The whole cycle's order (SPEC §1): demonstrations, interventions, evaluations, then RL. The
#: switching functions move a run along it; Autonomous (the agent flies, no labels) is a modality
#: a person picks by hand and no function leaves.
PROGRESSION = (Modality.DEMONSTRATION, Modality.INTERVENTION, Modality.EVALUATION, Modality.RL)


@dataclass(frozen=True)
class EpisodeOutcome:
    """What a switching function sees of a finished episode."""

    modality: Modality
    success: bool
    human_steps: int = 0
    human_obs: np.ndarray | None = field(default=None, compare=False)
    """Observations of the human-controlled steps (for ``AdvantageSwitching``; optional)."""
    human_actions: np.ndarray | None = field(default=None, compare=False)
    """The human's actions on those steps."""


def _next(modality: Modality) -> Modality:
    if modality not in PROGRESSION:
        return modality
    i = PROGRESSION.index(modality)
    return PROGRESSION[min(i + 1, len(PROGRESSION) - 1)]


def _streak(history, modality: Modality) -> list[EpisodeOutcome]:
    """The trailing episodes of ``history`` flown in ``modality`` (since it was entered)."""
    out = []
    for ep in reversed(history):
        if ep.modality != modality:
            break
        out.append(ep)
    return out[::-1]


@dataclass(frozen=True)
class ManualSwitching:
    """The person switches by hand (SPEC §1 (a), second half): the modality never changes."""

    kind: str = "manual"

    def next_modality(self, current: Modality, history) -> Modality:
        return current


@dataclass(frozen=True)
class BudgetSwitching:
    """SPEC §1 (b): each modality has an episode budget; when it is spent, move on.

    The defaults follow the seed's CoL condition at 8 episodes (4 demonstrations, then 4
    interventions), then 10 evaluated episodes, then RL for good.
    """

    demonstration_episodes: int = 4
    intervention_episodes: int = 4
    evaluation_episodes: int = 10
    kind: str = "budget"

    def __post_init__(self) -> None:
        if min(self.demonstration_episodes, self.intervention_episodes, self.evaluation_episodes) < 0:
            raise ValueError("episode budgets must be >= 0")

    def reason(self, current: Modality, history) -> str:
        return f"budget: {len(_streak(history, current))} {current.value} episodes"

    def next_modality(self, current: Modality, history) -> Modality:
        budget = {Modality.DEMONSTRATION: self.demonstration_episodes,
                  Modality.INTERVENTION: self.intervention_episodes,
                  Modality.EVALUATION: self.evaluation_episodes}.get(current)
        if budget is None:
            return current
        return _next(current) if len(_streak(history, current)) >= budget else current


@dataclass(frozen=True)
class PerformanceSwitching:
    """SPEC §1 (a): move on once the success rate over the last ``window`` episodes of the
    current modality reaches ``threshold``."""

    window: int = 5
    threshold: float = 0.8
    kind: str = "performance"

    def __post_init__(self) -> None:
        if self.window < 1 or not 0.0 <= self.threshold <= 1.0:
            raise ValueError("window >= 1 and threshold in [0, 1] required")

    def next_modality(self, current: Modality, history) -> Modality:
        streak = _streak(history, current)[-self.window:]
        if len(streak) < self.window:
            return current
        rate = sum(ep.success for ep in streak) / len(streak)
        return _next(current) if rate >= self.threshold else current

    def reason(self, current: Modality, history) -> str:
        streak = _streak(history, current)[-self.window:]
        wins = sum(ep.success for ep in streak)
        return f"performance: {wins} of the last {len(streak)} {current.value} episodes succeeded"


SWITCHING = {"manual": ManualSwitching, "budget": BudgetSwitching, "performance": PerformanceSwitching}


def make_switching(kind: str, **params):
    """A switching function by name ("manual", "budget" or "performance")."""
    if kind not in SWITCHING:
        raise ValueError(f"unknown switching function {kind!r}; choose from {', '.join(SWITCHING)}")
    return SWITCHING[kind](**params)


# ---------------------------------------------------------------------------- advantage switching
FULL_PROGRESSION = PROGRESSION


def critic_advantage(algo: CoL) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The human's advantage under ``algo``'s critic: ``A_H(s) = Q(s, a_H) - V(s)``, with
    ``V(s)`` estimated as ``Q(s, pi(s))`` (the value of following the agent's own policy).

    With that estimate the agent's advantage ``A(s, pi(s)) = Q(s, pi(s)) - V(s)`` is 0 by
    construction, so "the agent's advantage exceeds the human's" reads ``A_H(s) < 0``: the
    critic values the agent's action above the human's on the states the human flew.
    """
    @torch.no_grad()
    def advantage(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(-1, algo.obs_dim)
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32)).reshape(-1, algo.act_dim)
        return (algo.critic(o, a) - algo.critic(o, algo.actor(o))).numpy()
    return advantage


@dataclass(frozen=True)
class AdvantageSwitching:
    """SPEC §1 (c): leave a modality in which the human flies (demonstration, intervention) once
    the agent's advantage exceeds the human's on recent human-controlled states.

    ``advantage(obs, human_actions)`` gives ``A_H = Q(s, a_H) - V(s)`` per state (see
    ``critic_advantage``: V(s) = Q(s, pi(s)), so the agent's own advantage is 0). The rule
    moves on when ``mean(A_H) < -margin`` over the last ``window`` human-controlled states of
    the history (each ``EpisodeOutcome``'s ``human_obs`` / ``human_actions``), given at least
    ``min_states`` of them. It needs a critic, so it is built with one, not by name
    (``make_switching`` serves the interactive app, which has no critic yet).
    """

    advantage: Callable[[np.ndarray, np.ndarray], np.ndarray]
    window: int = 500
    min_states: int = 50
    margin: float = 0.0
    progression: tuple = FULL_PROGRESSION
    kind: str = "advantage"

    def __post_init__(self) -> None:
        if self.window < 1 or self.min_states < 1 or self.margin < 0:
            raise ValueError("window >= 1, min_states >= 1 and margin >= 0 required")

    def human_advantage(self, history) -> float:
        """Mean A_H over the recent human-controlled states (nan when too few)."""
        obs, acts = [], []
        for ep in reversed(history):
            if ep.human_obs is not None and len(ep.human_obs):
                obs.insert(0, np.asarray(ep.human_obs))
                acts.insert(0, np.asarray(ep.human_actions))
            if sum(len(o) for o in obs) >= self.window:
                break
        if not obs:
            return float("nan")
        o, a = np.concatenate(obs)[-self.window:], np.concatenate(acts)[-self.window:]
        return float(np.mean(self.advantage(o, a))) if len(o) >= self.min_states else float("nan")

    def next_modality(self, current: Modality, history) -> Modality:
        if current not in (Modality.DEMONSTRATION, Modality.INTERVENTION) or current not in self.progression:
            return current
        a_h = self.human_advantage(history)
        if math.isnan(a_h) or not a_h < -self.margin:
            return current
        i = self.progression.index(current)
        return self.progression[min(i + 1, len(self.progression) - 1)]


# ---------------------------------------------------------------------------- the full cycle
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
class FullCycleConfig:
    """The four CoL stages with simulated people, on the quadrotor (sizes exposed for benches)."""

    demo_episodes: int = 2
    """Stage 1: episodes the simulated person demonstrates."""
    intervention_episodes: int = 2
    """Stage 2: episodes the agent flies under supervision (the person takes over)."""
    evaluation_episodes: int = 10
    """Stage 3: episodes the agent flies while the simulated evaluator presses good / bad."""
    rl_episodes: int = 20
    """Stage 4: episodes the agent flies alone, rewarded by R_H."""
    eval_episodes: int = 50
    """Seeded evaluation landings after each stage (the success rate reported)."""
    participant: int = 0
    """Seed of the simulated people and of the networks."""
    env_seed_offset: int = 0
    """Training episode i (counted over all stages) is reset with env seed offset + i."""
    gusts: bool = False
    """Gusts in training and evaluation (calm air: the seed's demonstrations study)."""
    history: int = DEFAULT_HISTORY
    """Observation history k of every learner of the four stages (``learn/history.py``)."""
    bc: BCConfig = field(default_factory=BCConfig.realtime)
    """The policy of stages 1-2 (``run_session``)."""
    col: CoLConfig = field(default_factory=cycle_col)
    """The actor-critic of stages 3-4; ``hidden`` and ``activation`` are taken from ``bc``."""
    updates_per_step: float = 1.0
    """Actor-critic updates after each evaluation / RL episode, per step flown."""
    reward: RewardModelConfig = field(default_factory=RewardModelConfig)
    """R_H: network, what it learns from, ``fit_steps`` for its first fit."""
    refit_steps: int = 200
    """R_H updates after each evaluated episode (warm start)."""
    evaluator: EvaluatorConfig = field(default_factory=EvaluatorConfig)
    credit: CreditConfig = field(default_factory=CreditConfig)
    """Credit window of live labels (uniform over 0.3-1.5 s)."""
    episode_label_s: float | None = 2.0
    """The whole-episode label is credited to the last this many seconds (None: all steps)."""
    episode_label_weight: float = 0.5
    """Per-step weight of the whole-episode label."""
    intervention_window_s: float = 1.0
    """R_I also covers the agent's steps this long before each take-over."""
    intervention_reward_weight: float = 1.0
    """Weight of R_I in the critic's reward (0: R_H only)."""
    env_reward_weight: float = 0.0
    """Option: add this times the env's sparse reward to every transition's reward (0: the
    critic learns from human rewards only; the seed's RL stage "rewards from R_H (or the
    environment)")."""
    expert_fraction_override: float | None = None
    """Share of expert (D_H) samples in each batch (None: ``col.expert_fraction``, 25 %)."""

    def __post_init__(self) -> None:
        if self.demo_episodes < 1:
            raise ValueError("the cycle starts with at least one demonstration")
        if min(self.intervention_episodes, self.evaluation_episodes, self.rl_episodes) < 0:
            raise ValueError("episode counts must be >= 0")
        if self.eval_episodes < 1 or self.updates_per_step < 0 or self.refit_steps < 0:
            raise ValueError("eval_episodes >= 1, updates_per_step >= 0 and refit_steps >= 0 required")
        History(self.history, OBS_DIM, ACT_DIM)  # validates k

    def schedule(self) -> list[Modality]:
        return ([Modality.DEMONSTRATION] * self.demo_episodes + [Modality.INTERVENTION] * self.intervention_episodes
                + [Modality.EVALUATION] * self.evaluation_episodes + [Modality.RL] * self.rl_episodes)


@dataclass(frozen=True)
class StageResult:
    """The policy after one stage of the cycle."""

    stage: str
    """"demonstration", "intervention", "evaluation" or "rl"."""
    episodes: int
    """Training episodes of this stage."""
    success_rate: float
    """Success over ``eval_episodes`` seeded evaluation landings (the same for every stage)."""
    mean_return: float
    train_success: float
    """Success rate of the stage's own training episodes (nan if none)."""
    human_samples: int
    """Size of D_H at the end of the stage."""
    labels: int
    """Live evaluation labels so far."""
    updates: int
    """Actor-critic updates so far (critic pre-training included)."""
    human_advantage: float
    """Mean A_H = Q(s, a_H) - Q(s, pi(s)) over the intervention stage's human states (nan
    before a critic exists)."""
    wall_s: float


@dataclass
class FullCycleResult:
    config: FullCycleConfig
    stages: list[StageResult]
    session: SessionResult
    """Stages 1-2 (demonstrations, interventions)."""
    pretrain_success: float
    """Success of the actor-critic's policy right after the critic's pre-training (the actor
    learnt by BC only meanwhile): separates that phase from the evaluation stage."""
    pretrain_advantage: float
    """Mean A_H on the intervention stage's human states right after the critic's pre-training
    (what ``AdvantageSwitching`` would have seen when leaving the interventions)."""
    label_stats: dict
    """Live-label good rate and the whole-episode labels' agreement with the outcome."""
    reward_fits: list[dict]
    actor_critic: dict
    """``CoL.state_dict()`` at the end."""
    reward_model: dict
    """``RewardModel.state_dict()`` at the end."""

    def success(self) -> dict[str, float]:
        """Success rate after each stage."""
        return {s.stage: s.success_rate for s in self.stages}

    @property
    def baseline(self) -> float:
        """Success had the cycle stopped after the interventions (or the demonstrations)."""
        by = self.success()
        return by.get("intervention", by["demonstration"])


@dataclass
class _ActorCritic:
    """Mutable state of the evaluation and RL stages."""

    config: FullCycleConfig
    history: History
    env: QuadrotorLandingEnv
    algo: CoL
    reward_model: RewardModel
    reward_data: RewardData
    expert: ExpertBuffer
    agent: ReplayBuffer
    sampler: RelabelledSampler
    evaluator: SimulatedEvaluator
    noise: GaussianNoise | OUNoise
    rng: np.random.Generator
    labels: list = field(default_factory=list)
    outcomes: list = field(default_factory=list)
    reward_fits: list = field(default_factory=list)


def _actor_critic(config: FullCycleConfig, session: SessionResult) -> _ActorCritic:
    """The CoL agent whose actor is the session's final policy, and its buffers."""
    c, seed = config, _seed(config.participant, config.env_seed_offset, 3)
    col = replace(c.col, hidden=c.bc.hidden, activation=c.bc.activation)
    if c.expert_fraction_override is not None:
        col = replace(col, expert_fraction=c.expert_fraction_override)
    h = History(c.history, OBS_DIM, ACT_DIM)
    dim = h.feature_dim
    algo = CoL(dim, ACT_DIM, col, seed=seed)
    bc_actor = session.final_model["actor"]
    algo.set_obs_scaling(bc_actor["obs_mean"].numpy(), bc_actor["obs_std"].numpy())
    algo.actor.load_state_dict(bc_actor)
    algo.actor_target.load_state_dict(bc_actor)
    reward_model = RewardModel(dim, ACT_DIM, c.reward, seed=seed + 1)
    reward_model.set_obs_scaling(bc_actor["obs_mean"].numpy(), bc_actor["obs_std"].numpy())
    expert = ExpertBuffer(dim, ACT_DIM, seed=seed + 2)
    agent = ReplayBuffer(col.buffer_size, dim, ACT_DIM, seed=seed + 3)
    sampler = RelabelledSampler(MixedSampler(expert, agent, col.expert_fraction), human_reward(reward_model))
    rng = np.random.default_rng(seed + 4)
    noise_cls = {"ou": OUNoise, "gaussian": GaussianNoise, "none": ZeroNoise}[col.noise]
    return _ActorCritic(c, h, h.wrap(QuadrotorLandingEnv(gusts=c.gusts, n_actions=ACT_DIM)), algo, reward_model,
                        RewardData(dim, ACT_DIM), expert, agent, sampler,
                        SimulatedEvaluator(c.evaluator), noise_cls(ACT_DIM, col.noise_sigma, rng), rng)


def _load_session(ac: _ActorCritic, session: SessionResult) -> None:
    """Stages 1-2's data into the buffers and R_H's training set.

    Expert buffer: the human-flown steps (D_H). Agent buffer: every executed step, plus, at
    each take-over step, the agent's overridden proposal ``(s, a_agent, s')`` (HIRL-style: the
    blocked action is charged R_I and followed by the state the correction led to). Stored
    rewards hold R_I (of the agent's action) and the env-reward option; R_H is added when a
    batch is drawn. R_H learns human (s, a) good, overridden proposals bad.
    """
    c, t, proposals = ac.config, session.trajectory, session.agent_actions
    env_r = c.env_reward_weight * t.reward
    r_exec, r_prop = env_r.copy(), env_r.copy()
    intervened = [(e, m) for e, m in enumerate(session.records) if m.modality is Modality.INTERVENTION]
    for e, _ in intervened:
        idx = np.flatnonzero(t.episode == e)
        r_i = c.intervention_reward_weight * intervention_reward(
            proposals[idx], t.action[idx], t.human[idx], c.intervention_window_s, c.credit.control_hz)
        r_exec[idx] += np.where(t.human[idx], 0.0, r_i)
        r_prop[idx] += r_i
    h = t.human
    ac.expert.add_batch(t.obs[h], t.action[h], r_exec[h], t.next_obs[h], t.done[h])
    ac.agent.add_batch(t.obs, t.action, r_exec, t.next_obs, t.done)
    over = h & np.isfinite(proposals).all(axis=1)
    if over.any():
        ac.agent.add_batch(t.obs[over], proposals[over], r_prop[over], t.next_obs[over], t.done[over])
        add_overrides(ac.reward_data, t.obs[over], proposals[over], c.reward)
    add_demonstrations(ac.reward_data, t.obs[h], t.action[h], c.reward, ac.rng)


def _fit_reward(ac: _ActorCritic, steps: int) -> None:
    o, a, y, w, _ = ac.reward_data.arrays()
    fit = ac.reward_model.fit(o, a, y, w, steps=steps)
    ac.reward_fits.append({**fit, "updates": ac.reward_model.updates})


def _train(ac: _ActorCritic, n: int, pretraining: bool = False) -> None:
    batch_size = ac.algo.config.batch_size
    for _ in range(n):
        ac.algo.update(ac.sampler.sample(batch_size), pretraining=pretraining)


def _fly(ac: _ActorCritic, modality: Modality, env_seed: int) -> tuple[dict, bool]:
    """One episode flown by the agent (with exploration noise); in EVALUATION the simulated
    evaluator watches. Returns the episode's arrays (and labels) and its success."""
    evaluating = modality is Modality.EVALUATION
    if not evaluating and modality is not Modality.RL:
        raise ValueError(f"the actor-critic flies EVALUATION and RL episodes, not {modality.name}")
    if evaluating:
        ac.evaluator.reset(_seed(ac.config.participant, env_seed, 2))
    ac.noise.reset()
    obs, _ = ac.env.reset(seed=env_seed)
    rows = []
    while True:
        if evaluating:
            ac.evaluator.watch(ac.history.current(obs))  # the evaluator sees the screen
        action = np.clip(ac.algo.act(obs) + ac.noise(), -1.0, 1.0).astype(np.float32)
        nxt, reward, terminated, truncated, info = ac.env.step(action)
        rows.append((obs, action, reward, nxt, float(terminated)))
        obs = nxt
        if terminated or truncated:
            break
    o, a, r, n, d = (np.asarray(x, np.float32) for x in zip(*rows))
    ep = {"obs": o, "action": a, "reward": r, "next_obs": n, "done": d}
    if evaluating:
        ep["labels"] = ac.evaluator.finish(ac.history.current(obs), info)
    return ep, bool(info["success"])


def _learn_from_episode(ac: _ActorCritic, ep: dict, success: bool) -> None:
    """Store the episode; in EVALUATION add its labels to R_H's data and refit R_H; then
    ``updates_per_step`` actor-critic updates per step flown (combined CoL loss)."""
    c = ac.config
    ac.agent.add_batch(ep["obs"], ep["action"], c.env_reward_weight * ep["reward"], ep["next_obs"], ep["done"])
    labels = ep.get("labels")
    if labels is not None:
        add_evaluations(ac.reward_data, ep["obs"], ep["action"], labels.live, labels.episode, c.credit,
                        c.episode_label_s, c.episode_label_weight)
        ac.labels.extend(label for _, label in labels.live)
        ac.outcomes.append((labels.episode, success))
        _fit_reward(ac, c.refit_steps)
    _train(ac, round(c.updates_per_step * len(ep["obs"])))


def _success(policy, config: FullCycleConfig) -> dict:
    """``policy`` (acting on the config's history features) over the seeded evaluation landings."""
    env = History(config.history, OBS_DIM, ACT_DIM).wrap(QuadrotorLandingEnv(gusts=config.gusts, n_actions=ACT_DIM))
    return evaluate(env, policy, config.eval_episodes, EVAL_SEED)


def _intervention_states(session: SessionResult) -> tuple[np.ndarray, np.ndarray]:
    """(obs, human actions) of the human-controlled steps of intervention episodes."""
    t = session.trajectory
    episodes = [e for e, r in enumerate(session.records) if r.modality is Modality.INTERVENTION]
    mask = t.human & np.isin(t.episode, episodes)
    if not mask.any():  # no take-over: the demonstrations are the human's states
        mask = t.human
    return t.obs[mask], t.action[mask]


def _stage(name: str, episodes: int, policy, config, train_success, human_samples, labels,
           updates, advantage, t0) -> StageResult:
    res = _success(policy, config)
    rate = float(np.mean(train_success)) if len(train_success) else float("nan")
    return StageResult(name, episodes, res["success_rate"], res["mean_return"], rate, human_samples,
                       labels, updates, advantage, round(time.perf_counter() - t0, 2))


def run_full_cycle(config: FullCycleConfig | None = None, log: Callable[[StageResult], None] | None = None
                   ) -> FullCycleResult:
    """The four CoL stages with simulated people (SPEC §1), evaluated after each stage.

    1-2. Demonstrations then interventions: ``run_session`` (the seed's real-time BC).
    Then the actor-critic takes the BC policy as its actor; R_H is fitted on D_H vs the
    overridden proposals; the critic is pre-trained by TD on ``r = R_H + R_I`` while the actor
    learns by BC only.
    3. Evaluations: the agent flies; the simulated evaluator's labels, credited over their
       delay window, refit R_H after every episode; the actor-critic updates with the combined
       CoL loss (BC on D_H keeps what the demonstrations taught).
    4. RL: the agent flies alone; the actor-critic learns from the (now fixed) R_H.

    Args:
        config: stage sizes, seeds and the learners' settings.
        log: called with each ``StageResult`` as it is measured.
    """
    c = config or FullCycleConfig()
    log = log or (lambda row: None)
    t0 = time.perf_counter()
    session, stages = _human_stages(c, t0, log)
    ac = _actor_critic(c, session)
    _load_session(ac, session)
    _fit_reward(ac, c.reward.fit_steps)
    _train(ac, c.col.pretrain_steps, pretraining=True)
    advantage = critic_advantage(ac.algo)
    human_obs, human_act = _intervention_states(session)
    pretrain_advantage = float(np.mean(advantage(human_obs, human_act)))
    pretrain_success = _success(ac.algo, c)["success_rate"]
    sched = c.schedule()
    for modality, count in ((Modality.EVALUATION, c.evaluation_episodes), (Modality.RL, c.rl_episodes)):
        if count == 0:
            continue
        successes = []
        for i in range(count):
            ep, success = _fly(ac, modality, c.env_seed_offset + sched.index(modality) + i)
            _learn_from_episode(ac, ep, success)
            successes.append(success)
        stages.append(_stage(modality.value, count, ac.algo, c, successes, session.human_samples,
                             len(ac.labels), ac.algo.updates, float(np.mean(advantage(human_obs, human_act))), t0))
        log(stages[-1])
    return FullCycleResult(c, stages, session, pretrain_success, pretrain_advantage, _label_stats(ac),
                           ac.reward_fits, copy.deepcopy(ac.algo.state_dict()),
                           copy.deepcopy(ac.reward_model.state_dict()))


def _human_stages(c: FullCycleConfig, t0: float, log) -> tuple[SessionResult, list[StageResult]]:
    """Stages 1-2 (``run_session``) and the success of the policy after each."""
    n_human = c.demo_episodes + c.intervention_episodes
    session_cfg = SessionConfig(condition="col", episodes=n_human, participant=c.participant,
                                env_seed_offset=c.env_seed_offset, gusts=c.gusts, bc=c.bc, history=c.history)
    session = run_session(session_cfg, c.schedule()[:n_human])
    stages = []
    spans = ((Modality.DEMONSTRATION, session.records[:c.demo_episodes], session.models[c.demo_episodes - 1]),
             (Modality.INTERVENTION, session.records[c.demo_episodes:], session.final_model))
    for modality, records, model in spans:
        if not records:
            continue
        stages.append(_stage(modality.value, len(records), load_policy(model), c, [r.success for r in records],
                             records[-1].human_samples, 0, 0, float("nan"), t0))
        log(stages[-1])
    return session, stages


def _label_stats(ac: _ActorCritic) -> dict:
    labels = np.asarray(ac.labels)
    agree = [(label > 0) == success for label, success in ac.outcomes]
    return {"live_labels": len(labels),
            "good_rate": float(np.mean(labels > 0)) if len(labels) else float("nan"),
            "episode_labels": len(ac.outcomes),
            "episode_label_agreement": float(np.mean(agree)) if agree else float("nan"),
            "reward_samples": {s: ac.reward_data.count(s) for s in RewardData.SOURCES}}


def full_cycle_summary(result: FullCycleResult) -> dict:
    """One line of a benchmark table: success per stage and what it cost."""
    return {"participant": result.config.participant, "gusts": result.config.gusts, "history": result.config.history,
            "success": result.success(), "pretrain_success": result.pretrain_success,
            "baseline": result.baseline, "human_samples": result.session.human_samples,
            "live_labels": result.label_stats["live_labels"], "good_rate": result.label_stats["good_rate"],
            "pretrain_advantage": result.pretrain_advantage,
            "human_advantage": {s.stage: s.human_advantage for s in result.stages[2:]},
            "updates": result.stages[-1].updates, "wall_s": result.stages[-1].wall_s}


def _full_cycle_job(config: FullCycleConfig) -> dict:
    return full_cycle_summary(run_full_cycle(config))


def run_full_cycles(configs, workers: int = 1) -> list[dict]:
    """``full_cycle_summary`` of ``run_full_cycle`` for each config (a bench's rows), in this
    process or in a spawn pool of ``workers`` processes (one torch thread each)."""
    configs = list(configs)
    if workers < 1:
        raise ValueError("workers must be >= 1")
    if workers == 1:
        return [_full_cycle_job(c) for c in configs]
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init) as pool:
        return list(pool.map(_full_cycle_job, configs))
