"""The CoL's modalities, the seed's conditions and the order the switching functions follow.

``Modality`` (``col_core.vocab``) is how the person interacts in one episode; ``schedule`` gives the modalities of a
session (``CONDITIONS``); ``PROGRESSION`` is the whole cycle's order; ``EpisodeOutcome`` is what a
switching function (``switching.py``) sees of a finished episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from col_core.vocab import Modality

CONDITIONS = ("demo", "int", "col")
UPDATE_RULES = ("segment", "episode")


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


FULL_PROGRESSION = PROGRESSION
