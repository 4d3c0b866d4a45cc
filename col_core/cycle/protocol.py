"""The seed's experimental protocol with simulated participants (SPEC §2): ``run_protocol``.

The tables and the seed's numbers beside ours are ``col_core.bench.protocol``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from col_core.bench.runner import mean_se, parallel
from col_core.cycle.modality import CONDITIONS
from col_core.cycle.session import SessionConfig, SessionResult, evaluate_model, run_session
from col_core.envs.quadrotor.landing import CONTROL_HZ
from col_core.learn.bc import BCConfig
from col_core.learn.history import DEFAULT_HISTORY
from col_core.learn.human_time import HumanTime, episode_time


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
    human_s: tuple[float, ...] = ()
    """Human time of each participant's session, s (``learn/human_time.py``: every step of a
    demonstration or intervention episode is flown or watched)."""


def _row(condition: str, episodes: int, completion, samples, human_s=()) -> ProtocolRow:
    return ProtocolRow(condition, episodes, tuple(completion), tuple(samples),
                       *mean_se(completion), *mean_se(samples), tuple(human_s))


def session_human_time(result: SessionResult) -> HumanTime:
    """A session's human time: each episode's steps flown or watched, at the task's ``CONTROL_HZ``."""
    return sum((episode_time(r.modality, r.steps, r.human_steps, CONTROL_HZ) for r in result.records), HumanTime())


def _protocol_job(config: SessionConfig, eval_episodes: int) -> tuple[float, int, float]:
    """One session and the evaluation of its final model: (completion %, human samples, human s)."""
    result = run_session(config)
    completion = evaluate_model(result.final_model, eval_episodes, gusts=config.gusts)["completion"]
    return completion, result.human_samples, session_human_time(result).total_s


def _protocol_task(job: tuple[SessionConfig, int]) -> tuple[float, int, float]:
    """``_protocol_job`` of one ``(config, eval_episodes)`` (what ``parallel`` hands a worker)."""
    return _protocol_job(*job)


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
                 update_rule: str = "segment", gusts: bool = True, history: int = DEFAULT_HISTORY,
                 ray: str | None = None) -> list[ProtocolRow]:
    """The seed's experimental protocol with simulated participants (SPEC §2).

    Args:
        participants: simulated participants (the seed: 4).
        episode_counts: episodes per session (the seed: 4, 8, 12, 20).
        conditions: among "demo", "int", "col".
        eval_episodes: evaluation runs per final model (the seed: 100).
        workers: processes; >1 runs sessions in a ``ProcessPoolExecutor`` (or local Ray CPUs).
        bc: policy and update rule (default ``BCConfig.realtime()``).
        update_rule: see ``SessionConfig.update_rule``.
        gusts: gusts in training and evaluation. The seed's demonstrations + interventions
            study ran in calm air; its gusts came with the later CoL chapter, whose task is "a
            modified version" of this one "in a simulated gusty environment".
        history: the policies' observation history k (``SessionConfig.history``).
        ray: None (processes), or sessions as Ray tasks: ``"local"`` or a cluster's address
            (``bench.runner.parallel``); the same rows either way (every session is seeded).

    Returns:
        One row per (condition, N), in the order of ``conditions`` then ``episode_counts``.
    """
    if participants < 1 or eval_episodes < 1 or workers < 1:
        raise ValueError("participants, eval_episodes and workers must be >= 1")
    base = SessionConfig(bc=bc or BCConfig.realtime(), update_rule=update_rule, gusts=gusts, history=history)
    configs = _protocol_configs(participants, episode_counts, conditions, base)
    results = parallel(_protocol_task, [(cfg, eval_episodes) for cfg in configs.values()], workers, ray)
    out = dict(zip(configs, results))
    rows = []
    for c in conditions:
        for n in episode_counts:
            runs = [out[(c, n, p)] for p in range(participants)]
            rows.append(_row(c, n, [r[0] for r in runs], [r[1] for r in runs], [r[2] for r in runs]))
    return rows

