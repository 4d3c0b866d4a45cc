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

Only the first two modalities of the CoL run here. ``Modality.EVALUATION`` and ``Modality.RL``
are seams for the later CoL stages (learning from evaluation, actor-critic RL: SPEC §1, §4).
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import math
import multiprocessing
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path

import numpy as np
import torch

from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.learn.bc import BC, BCConfig
from col_core.pilots import SimulatedHuman, quadrotor_human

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
    save_dir: str | None = None
    """If set, each episode's model is also written there (``episode_NNN.pt``) plus ``D_H``."""

    def __post_init__(self) -> None:
        schedule(self.condition, 0)  # validates the condition
        if self.episodes < 1:
            raise ValueError("episodes must be >= 1")
        if self.update_rule not in UPDATE_RULES:
            raise ValueError(f"unknown update_rule {self.update_rule!r}; choose from {UPDATE_RULES}")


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
    """``BC.state_dict()`` after each episode (the seed saves a model per episode)."""
    obs: np.ndarray
    """D_H observations, [human_samples, 15]."""
    actions: np.ndarray
    """D_H actions, [human_samples, 4]."""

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
    env: QuadrotorLandingEnv
    human: SimulatedHuman
    bc: BC
    obs: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    seen: list = field(default_factory=list)
    trained_on: int = 0
    scaled: bool = False
    updates: int = 0
    loss: float = float("nan")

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
    return _Session(
        config=config,
        env=QuadrotorLandingEnv(gusts=config.gusts, n_actions=ACT_DIM),
        human=quadrotor_human(n_actions=ACT_DIM, seed=config.participant),
        bc=BC(OBS_DIM, ACT_DIM, config.bc, seed=policy_seed),
    )


def _control(s: _Session, modality: Modality, obs: np.ndarray) -> tuple[np.ndarray, bool]:
    """One step of the seed's main loop: who acts, and with what."""
    if modality is Modality.DEMONSTRATION:
        return s.human.act(obs), True
    if modality is Modality.INTERVENTION:
        return s.human.supervise(obs, s.bc.act(obs))
    raise NotImplementedError(
        f"{modality.name}: learning from evaluation and RL are the later CoL stages (SPEC §1, §4), "
        "run by the CoL actor-critic trainer, not by this demonstrations + interventions session"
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
        obs, _, terminated, truncated, info = s.env.step(action)
        steps += 1
        if terminated or truncated:
            break
    s.update()
    return EpisodeRecord(index, modality, steps, human_steps, len(s.obs), s.human.takeovers,
                         bool(info["success"]), s.updates - updates_before,
                         s.bc.updates - grads_before, s.loss)


def _save(s: _Session, index: int, models: list[dict]) -> None:
    # state_dict() holds references to live tensors: copy, or every snapshot is the last model.
    models.append(copy.deepcopy(s.bc.state_dict()))
    if s.config.save_dir is not None:
        out = Path(s.config.save_dir)
        out.mkdir(parents=True, exist_ok=True)
        torch.save(models[-1], out / f"episode_{index:03d}.pt")


def run_session(config: SessionConfig) -> SessionResult:
    """Train a BC policy from random weights with one participant under one condition.

    Args:
        config: condition, number of episodes, seeds and the update rule.

    Returns:
        The per-episode records, a model after each episode and the human dataset D_H.
    """
    s = _new_session(config)
    records, models = [], []
    for i, modality in enumerate(schedule(config.condition, config.episodes)):
        records.append(_episode(s, i, modality))
        _save(s, i, models)
    obs = np.stack(s.obs) if s.obs else np.zeros((0, OBS_DIM), np.float32)
    actions = np.stack(s.actions) if s.actions else np.zeros((0, ACT_DIM), np.float32)
    if config.save_dir is not None:
        np.savez(Path(config.save_dir) / "human_data.npz", obs=obs, actions=actions)
    return SessionResult(config, records, models, obs, actions)


def load_policy(state_dict: dict) -> BC:
    """A BC policy rebuilt from a saved ``BC.state_dict()``."""
    bc = BC(state_dict["obs_dim"], state_dict["act_dim"], BCConfig(**state_dict["config"]))
    bc.load_state_dict(state_dict)
    return bc


def evaluate_model(state_dict: dict, episodes: int = 100, seed: int = EVAL_SEED, gusts: bool = True) -> dict:
    """Task completion of a saved model: the seed's 100 evaluation runs, gusts on.

    Args:
        state_dict: a model saved by ``run_session``.
        episodes: evaluation runs (the seed: 100).
        seed: run ``i`` is reset with ``seed + i`` (the same runs for every model).
        gusts: gusts during evaluation.

    Returns:
        ``evaluate``'s dict plus ``completion``, the percentage of successful landings.
    """
    env = QuadrotorLandingEnv(gusts=gusts, n_actions=ACT_DIM)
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
                 update_rule: str = "segment", gusts: bool = True) -> list[ProtocolRow]:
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

    Returns:
        One row per (condition, N), in the order of ``conditions`` then ``episode_counts``.
    """
    if participants < 1 or eval_episodes < 1 or workers < 1:
        raise ValueError("participants, eval_episodes and workers must be >= 1")
    base = SessionConfig(bc=bc or BCConfig.realtime(), update_rule=update_rule, gusts=gusts)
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
#: The order in which the interactive modalities hand over to one another (SPEC §1). Evaluation
#: and RL follow once the later CoL stages exist.
PROGRESSION = (Modality.DEMONSTRATION, Modality.INTERVENTION, Modality.AUTONOMOUS)


@dataclass(frozen=True)
class EpisodeOutcome:
    """What a switching function sees of a finished episode."""

    modality: Modality
    success: bool
    human_steps: int = 0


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

    The defaults follow the seed's CoL condition at 8 episodes: 4 demonstrations, then 4
    interventions, then the agent flies alone.
    """

    demonstration_episodes: int = 4
    intervention_episodes: int = 4
    kind: str = "budget"

    def __post_init__(self) -> None:
        if self.demonstration_episodes < 0 or self.intervention_episodes < 0:
            raise ValueError("episode budgets must be >= 0")

    def next_modality(self, current: Modality, history) -> Modality:
        budget = {Modality.DEMONSTRATION: self.demonstration_episodes,
                  Modality.INTERVENTION: self.intervention_episodes}.get(current)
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


SWITCHING = {"manual": ManualSwitching, "budget": BudgetSwitching, "performance": PerformanceSwitching}


def make_switching(kind: str, **params):
    """A switching function by name ("manual", "budget" or "performance")."""
    if kind not in SWITCHING:
        raise ValueError(f"unknown switching function {kind!r}; choose from {', '.join(SWITCHING)}")
    return SWITCHING[kind](**params)
