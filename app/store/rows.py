"""The rows ``Store`` hands back: one frozen dataclass per kind, with the names of the table's
columns (``models.py``) and the extras a query adds (a run's counts, an episode's votes, a
label's user name). A route that returns a row as JSON converts it with ``public`` (the same keys
in the same order as the row's fields), so the browser sees what it always saw.

Rows are read-only snapshots: a caller that needs another shape builds it
(``public(row) | {...}``); nothing writes through them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np


def public(row: Any) -> dict[str, Any]:
    """A row as the JSON object the API sends: its fields in order, nested rows as objects."""
    return dataclasses.asdict(row)


def _columns(cls: type, obj: Any, **extra: Any):
    """``cls`` from the ORM object ``obj`` (each field read by its name) and ``extra`` fields."""
    return cls(**{f.name: getattr(obj, f.name) for f in dataclasses.fields(cls) if f.name not in extra}, **extra)


# ----------------------------------------------------------------------------- runs and episodes


@dataclass(frozen=True, slots=True)
class RunCounts:
    """Episodes, steps and human-flown steps of a run."""

    episodes: int
    steps: int
    human_steps: int


@dataclass(frozen=True, slots=True)
class RunRow:
    """A run (``models.Run``) with its counts."""

    id: int
    name: str
    env_id: str
    created_at: float
    config: dict[str, Any]
    """The run's settings as it was created (``history``, ``gusts``, ...)."""
    status: str
    episodes: int
    steps: int
    human_steps: int


@dataclass(frozen=True, slots=True)
class EpisodeRow:
    """An episode (``models.Episode``) without its final-state blobs (``Store.final_states``
    reads those); the summary fields are filled at its end (``Store.end_episode``)."""

    id: int
    run_id: int
    index: int
    mode: str
    seed: int
    model_hash: str
    policy_version: int | None
    started_at: float
    ended_at: float | None
    """None while it is being flown."""
    outcome: str | None
    success: bool | None
    ret: float | None
    n_steps: int
    human_steps: int
    interventions: int
    stalled_steps: int
    label: str | None


@dataclass(frozen=True, slots=True)
class EpisodeWithVotes(EpisodeRow):
    """An episode with its count of good and bad labels (live, replay and simulated alike)."""

    good: int
    bad: int


@dataclass(frozen=True, slots=True, eq=False)
class StepRow:
    """A recorded step (``models.Step``), arrays decoded. ``eq=False``: rows holding arrays are
    compared by identity (compare the arrays themselves)."""

    id: int
    episode_id: int
    run_id: int
    t: int
    wall_time: float
    obs: np.ndarray
    """float32[15]."""
    action: np.ndarray
    """float32[4], the executed action."""
    agent_action: np.ndarray | None
    """float32[4], the agent's proposal; None when no agent was consulted."""
    controller: str
    reward: float
    terminated: bool
    truncated: bool
    handover: bool
    stalled: bool
    requested: bool
    mj_state: np.ndarray
    """float64, any length."""
    gust: np.ndarray | None
    """float32[3], or None."""


@dataclass(frozen=True, slots=True, eq=False)
class StepFeed:
    """New steps of a run (both controllers) in id order, as columns (``Store.step_feed``)."""

    id: np.ndarray
    """int64[N]."""
    episode_id: np.ndarray
    """int64[N]."""
    t: np.ndarray
    """int64[N]."""
    wall_time: np.ndarray
    """float64[N]."""
    human: np.ndarray
    """bool[N]: flown by the person."""
    obs: np.ndarray
    """float32[N, 15]."""
    action: np.ndarray
    """float32[N, 4]."""

    def __len__(self) -> int:
        return len(self.id)


# ----------------------------------------------------------------------------- what the worker writes


@dataclass(frozen=True, slots=True)
class CheckpointRow:
    """A policy version (``models.Checkpoint``)."""

    id: int
    run_id: int
    version: int
    path: str
    created_at: float
    n_samples: int
    data_time: float
    """Wall time of the newest sample learned from."""
    metrics: dict[str, Any]


@dataclass(frozen=True, slots=True)
class MetricRow:
    """One scalar of a run's learning curves (``models.Metric``)."""

    id: int
    run_id: int
    time: float
    version: int | None
    name: str
    value: float


@dataclass(frozen=True, slots=True)
class SwitchRow:
    """A change of modality (``models.Switch``)."""

    id: int
    run_id: int
    time: float
    episode_index: int
    """The first episode flown in ``to_mode``."""
    from_mode: str
    to_mode: str
    reason: str


# ----------------------------------------------------------------------------- users and tokens


@dataclass(frozen=True, slots=True)
class TokenRow:
    """A token as listings show it: never its hash."""

    id: int
    prefix: str
    created_at: float
    revoked_at: float | None
    last_used_at: float | None


@dataclass(frozen=True, slots=True)
class UserRow:
    """A user (``models.User``) with their tokens, oldest first."""

    id: int
    name: str
    role: str
    created_at: float
    revoked_at: float | None
    tokens: tuple[TokenRow, ...]


@dataclass(frozen=True, slots=True)
class TokenUser:
    """The active user a token signs in (``Store.user_for_token``)."""

    user_id: int
    name: str
    role: str
    token_id: int


# ----------------------------------------------------------------------------- labels and preferences


@dataclass(frozen=True, slots=True)
class LabelRow:
    """A good/bad label of steps ``t_start..t_end`` (inclusive) of an episode (``models.Label``)."""

    id: int
    episode_id: int
    user_id: int | None
    """None: the local trainer (sign-in off)."""
    label: str
    t_start: int
    t_end: int
    source: str
    window_s: float | None
    created_at: float
    client_id: str


@dataclass(frozen=True, slots=True)
class LabelWithUser(LabelRow):
    """A label with its user's name (None: the local trainer)."""

    user: str | None


@dataclass(frozen=True, slots=True)
class Agreement:
    """Votes on an episode (each label row is one vote)."""

    good: int
    bad: int
    agreement: float | None
    """The majority's share; None without votes."""


@dataclass(frozen=True, slots=True)
class PreferenceRow:
    """An answer to "A or B?" between two clips (``models.PreferenceLabel``)."""

    id: int
    episode_a: int
    a_start: int
    a_end: int
    episode_b: int
    b_start: int
    b_end: int
    answer: str
    user_id: int | None
    created_at: float
    client_id: str


@dataclass(frozen=True, slots=True)
class PreferenceWithUser(PreferenceRow):
    """An answer with its user's name (None: the local trainer)."""

    user: str | None


__all__ = ["Agreement", "CheckpointRow", "EpisodeRow", "EpisodeWithVotes", "LabelRow", "LabelWithUser", "MetricRow",
           "PreferenceRow", "PreferenceWithUser", "RunCounts", "RunRow", "StepFeed", "StepRow", "SwitchRow", "TokenRow",
           "TokenUser", "UserRow", "public"]

