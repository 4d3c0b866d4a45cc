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

from col_core.bench.runner import parallel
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
from col_core.cycle.actor_critic import ActorCritic, ActorCriticConfig, intervention_rewards
from col_core.learn.bc import BCConfig
from col_core.learn.history import DEFAULT_HISTORY, History
from col_core.learn.reward import CreditConfig, RewardData, add_evaluations
from col_core.learn.trainer import GaussianNoise, OUNoise, ZeroNoise
from col_core.pilots import EvaluatorConfig, SimulatedEvaluator


@dataclass(frozen=True)
class FullCycleConfig(ActorCriticConfig):
    """The four CoL stages with simulated people, on the quadrotor (sizes exposed for benches).

    The actor-critic's settings (``col``, ``reward``, ``refit_steps``, ``updates_per_step``,
    ``intervention_window_s``, ``intervention_reward_weight``) are ``ActorCriticConfig``'s, the
    live worker's too; ``refit_steps`` here: R_H updates after each evaluated episode."""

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
    evaluator: EvaluatorConfig = field(default_factory=EvaluatorConfig)
    credit: CreditConfig = field(default_factory=CreditConfig)
    """Credit window of live labels (uniform over 0.3-1.5 s)."""
    episode_label_s: float | None = 2.0
    """The whole-episode label is credited to the last this many seconds (None: all steps)."""
    episode_label_weight: float = 0.5
    """Per-step weight of the whole-episode label."""
    env_reward_weight: float = 0.0
    """Option: add this times the env's sparse reward to every transition's reward (0: the
    critic learns from human rewards only; the seed's RL stage "rewards from R_H (or the
    environment)")."""
    expert_fraction_override: float | None = None
    """Share of expert (D_H) samples in each batch (None: ``col.expert_fraction``, 25 %)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.demo_episodes < 1:
            raise ValueError("the cycle starts with at least one demonstration")
        if min(self.intervention_episodes, self.evaluation_episodes, self.rl_episodes) < 0:
            raise ValueError("episode counts must be >= 0")
        if self.eval_episodes < 1:
            raise ValueError("eval_episodes >= 1 required")
        History(self.history, OBS_DIM, ACT_DIM)  # validates k
        if self.reward_source != "good-bad":  # its simulated evaluator presses good / bad
            raise ValueError("the offline cycle learns R_H from good / bad labels; preferences: col bench preferences")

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
    learner: ActorCritic
    evaluator: SimulatedEvaluator
    noise: GaussianNoise | OUNoise
    labels: list = field(default_factory=list)
    outcomes: list = field(default_factory=list)


def _actor_critic(config: FullCycleConfig, session: SessionResult) -> _ActorCritic:
    """The CoL agent whose actor is the session's final policy, and its buffers."""
    c, seed = config, _seed(config.participant, config.env_seed_offset, 3)
    col = replace(c.col, hidden=c.bc.hidden, activation=c.bc.activation)
    if c.expert_fraction_override is not None:
        col = replace(col, expert_fraction=c.expert_fraction_override)
    h = History(c.history, OBS_DIM, ACT_DIM)
    learner = ActorCritic(h, col, c.reward, seed=seed, delay_steps=c.delay_steps)
    learner.start_from(session.final_model["actor"])
    noise_cls = {"ou": OUNoise, "gaussian": GaussianNoise, "none": ZeroNoise}[col.noise]
    return _ActorCritic(c, h, h.wrap(QuadrotorLandingEnv(gusts=c.gusts, n_actions=ACT_DIM)), learner,
                        SimulatedEvaluator(c.evaluator), noise_cls(ACT_DIM, col.noise_sigma, learner.rng))


def _load_session(ac: _ActorCritic, session: SessionResult) -> None:
    """Stages 1-2's data into the buffers and R_H's training set (``ActorCritic.add_steps``):
    stored rewards are R_I of each intervention episode (``intervention_rewards``) plus the
    env-reward option."""
    c, t, proposals = ac.config, session.trajectory, session.agent_actions
    env_r = c.env_reward_weight * t.reward
    r_exec, r_prop = env_r.copy(), env_r.copy()
    intervened = [e for e, m in enumerate(session.records) if m.modality is Modality.INTERVENTION]
    for e in intervened:
        idx = np.flatnonzero(t.episode == e)
        on_exec, on_prop = intervention_rewards(proposals[idx], t.action[idx], t.human[idx], c.intervention_window_s,
                                                c.credit.control_hz, c.intervention_reward_weight)
        r_exec[idx] += on_exec
        r_prop[idx] += on_prop
    ac.learner.add_steps(t.obs, t.action, r_exec, t.next_obs, t.done, t.human, proposals, r_prop, episode=t.episode)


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
        action = np.clip(ac.learner.algo.act(obs) + ac.noise(), -1.0, 1.0).astype(np.float32)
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
    c, learner = ac.config, ac.learner
    learner.agent.add_batch(ep["obs"], ep["action"], c.env_reward_weight * ep["reward"], ep["next_obs"], ep["done"])
    labels = ep.get("labels")
    if labels is not None:
        add_evaluations(learner.data, ep["obs"], ep["action"], labels.live, labels.episode, c.credit,
                        c.episode_label_s, c.episode_label_weight)
        ac.labels.extend(label for _, label in labels.live)
        ac.outcomes.append((labels.episode, success))
        learner.fit_reward(c.refit_steps)
    learner.train(round(c.updates_per_step * len(ep["obs"])))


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
    learner = ac.learner
    learner.fit_reward(c.reward.fit_steps)
    learner.train(c.col.pretrain_steps, pretraining=True)
    advantage = critic_advantage(learner.algo)
    human_obs, human_act = _intervention_states(session)
    pretrain_advantage = float(np.mean(advantage(human_obs, human_act)))
    pretrain_success = _success(learner.algo, c)["success_rate"]
    sched = c.schedule()
    for modality, count in ((Modality.EVALUATION, c.evaluation_episodes), (Modality.RL, c.rl_episodes)):
        if count == 0:
            continue
        successes = []
        for i in range(count):
            ep, success = _fly(ac, modality, c.env_seed_offset + sched.index(modality) + i)
            _learn_from_episode(ac, ep, success)
            successes.append(success)
        stages.append(_stage(modality.value, count, learner.algo, c, successes, session.human_samples,
                             len(ac.labels), learner.algo.updates, float(np.mean(advantage(human_obs, human_act))),
                             t0))
        log(stages[-1])
    return FullCycleResult(c, stages, session, pretrain_success, pretrain_advantage, _label_stats(ac),
                           learner.reward_fits, copy.deepcopy(learner.algo.state_dict()),
                           copy.deepcopy(learner.reward_model.state_dict()))


def _human_stages(c: FullCycleConfig, t0: float, log) -> tuple[SessionResult, list[StageResult]]:
    """Stages 1-2 (``run_session``) and the success of the policy after each."""
    n_human = c.demo_episodes + c.intervention_episodes
    session_cfg = SessionConfig(condition="col", episodes=n_human, participant=c.participant,
                                env_seed_offset=c.env_seed_offset, gusts=c.gusts, bc=c.bc, history=c.history,
                                delay_compensation=c.delay_compensation)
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
            "reward_samples": {s: ac.learner.data.count(s) for s in RewardData.SOURCES}}


def full_cycle_summary(result: FullCycleResult) -> dict:
    """One line of a benchmark table: success per stage and what it cost."""
    return {"participant": result.config.participant, "gusts": result.config.gusts, "history": result.config.history,
            "success": result.success(), "pretrain_success": result.pretrain_success,
            "baseline": result.baseline, "human_samples": result.session.human_samples,
            "live_labels": result.label_stats["live_labels"], "good_rate": result.label_stats["good_rate"],
            "pretrain_advantage": result.pretrain_advantage,
            "human_advantage": {s.stage: s.human_advantage for s in result.stages  # the actor-critic's stages
                                if s.stage in (Modality.EVALUATION.value, Modality.RL.value)},
            "updates": result.stages[-1].updates, "wall_s": result.stages[-1].wall_s}


def _full_cycle_job(config: FullCycleConfig) -> dict:
    return full_cycle_summary(run_full_cycle(config))


def run_full_cycles(configs, workers: int = 1, ray: str | None = None) -> list[dict]:
    """``full_cycle_summary`` of ``run_full_cycle`` for each config (a bench's rows), in this
    process, in a spawn pool of ``workers`` processes (one torch thread each) or as Ray tasks
    (``ray``: ``"local"`` or an address; ``bench.runner.parallel``)."""
    return parallel(_full_cycle_job, list(configs), workers, ray)
