"""The full cycle with simulated people: demonstrations -> interventions -> evaluations -> RL.

``run_full_cycle`` runs stages 1-2 as a BC session (``session.py``), then the CoL actor-critic
(``cycle_col``) for the evaluations (``SimulatedEvaluator``'s labels refit R_H) and RL (rewards
from R_H), and measures the success rate after each stage. Design and measurements:
docs/learning.md, "Evaluations, the human reward model and RL".
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from col_core.bench.runner import process_pool
from col_core.cycle.modality import Modality
from col_core.cycle.session import (
    ACT_DIM,
    EVAL_SEED,
    OBS_DIM,
    SessionConfig,
    SessionResult,
    _seed,
    load_policy,
    run_session,
)
from col_core.cycle.switching import critic_advantage
from col_core.envs.quadrotor import QuadrotorLandingEnv
from col_core.evaluate import evaluate
from col_core.learn.bc import BCConfig
from col_core.learn.buffers import ExpertBuffer, MixedSampler, ReplayBuffer
from col_core.learn.col import CoL, CoLConfig
from col_core.learn.history import DEFAULT_HISTORY, History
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
from col_core.pilots import EvaluatorConfig, SimulatedEvaluator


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
    with process_pool(workers) as pool:
        return list(pool.map(_full_cycle_job, configs))
