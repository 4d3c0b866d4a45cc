"""Switching functions between the CoL's modalities (SPEC §1): manual, budget, performance, advantage.

Each is a ``SwitchingFunction``: its ``kind``, ``next_modality(current, history)`` (the modality
of the next episode, given the finished ones as ``EpisodeOutcome``s) and ``reason(current,
history)`` (why it moved on, as the store's ``add_switch`` records it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from col_core.cycle.modality import FULL_PROGRESSION, EpisodeOutcome, Modality, _next, _streak
from col_core.learn.col import CoL
from col_core.vocab import Switching


@runtime_checkable
class SwitchingFunction(Protocol):
    """What the sim and the offline cycle ask of a switching function."""

    kind: str
    """Its name ("manual", "budget", "performance", "advantage")."""

    def next_modality(self, current: Modality, history: Sequence[EpisodeOutcome]) -> Modality:
        """The modality of the next episode, given the finished episodes (oldest first)."""
        ...

    def reason(self, current: Modality, history: Sequence[EpisodeOutcome]) -> str:
        """Why it leaves (or would leave) ``current``, in words for the switch log."""
        ...


@dataclass(frozen=True)
class ManualSwitching:
    """The person switches by hand (SPEC §1 (a), second half): the modality never changes."""

    kind: str = "manual"

    def next_modality(self, current: Modality, history) -> Modality:
        return current


    def reason(self, current: Modality, history) -> str:
        return "manual"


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


SWITCHING = {Switching.MANUAL.value: ManualSwitching, Switching.BUDGET.value: BudgetSwitching,
             Switching.PERFORMANCE.value: PerformanceSwitching}
"""The switching functions ``make_switching`` builds by name (advantage needs a critic: the
offline cycle builds ``AdvantageSwitching`` itself, the live sim injects the worker's estimate)."""


def make_switching(kind: str, **params):
    """A switching function by name ("manual", "budget" or "performance")."""
    if kind not in SWITCHING:
        raise ValueError(f"unknown switching function {kind!r}; choose from {', '.join(SWITCHING)}")
    return SWITCHING[kind](**params)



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


    def reason(self, current: Modality, history) -> str:
        n = min(sum(len(ep.human_obs) for ep in history if ep.human_obs is not None), self.window)
        return f"advantage: mean A_H {self.human_advantage(history):.3f} over {n} human states (margin {self.margin:g})"
