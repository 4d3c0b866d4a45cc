"""Tables of the store (SQLAlchemy 2.0 declarative, ``Mapped[...]``).

Migrations ``0001_initial`` and ``0002_users_labels`` create exactly this schema;
``tests/component/test_store.py`` compares the two.
Per-step arrays are little-endian blobs (float32 for obs/actions/gusts, float64 for the MuJoCo
state), encoded and decoded only in ``repo.py``; BLOB on SQLite, BYTEA on PostgreSQL.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import JSON, BigInteger, Double, ForeignKey, Integer, Index, LargeBinary, MetaData, String, UniqueConstraint, column
from sqlalchemy import false as sa_false
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

# Deterministic constraint names, so that PostgreSQL and SQLite get the same schema as the migration.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    # Double: a float column is 8 bytes on every backend (wall times need the precision).
    type_annotation_map = {float: Double, dict[str, Any]: JSON, bytes: LargeBinary}


class Run(Base):
    """One training session: its config and every episode flown in it."""

    __tablename__ = "runs"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String)
    env_id: Mapped[str] = mapped_column(String)
    created_at: Mapped[float]
    config: Mapped[dict[str, Any]]
    status: Mapped[str] = mapped_column(String, default="active", server_default="active")


class Episode(Base):
    """One episode; the summary columns are filled by ``end_episode`` (or ``mark_interrupted``)."""

    __tablename__ = "episodes"
    __table_args__ = (UniqueConstraint("run_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    index: Mapped[int]
    mode: Mapped[str] = mapped_column(String)
    seed: Mapped[int] = mapped_column(BigInteger().with_variant(Integer(), "sqlite"))
    model_hash: Mapped[str] = mapped_column(String)
    policy_version: Mapped[int | None]
    started_at: Mapped[float]
    ended_at: Mapped[float | None]
    outcome: Mapped[str | None] = mapped_column(String)
    success: Mapped[bool | None]
    ret: Mapped[float | None]
    n_steps: Mapped[int] = mapped_column(default=0, server_default="0")
    human_steps: Mapped[int] = mapped_column(default=0, server_default="0")
    interventions: Mapped[int] = mapped_column(default=0, server_default="0")
    stalled_steps: Mapped[int] = mapped_column(default=0, server_default="0")
    """Steps the agent flew only because the person's held input went stale (``Step.stalled``)."""
    label: Mapped[str | None] = mapped_column(String)
    final_obs: Mapped[bytes | None]
    """float32[15] observation after the last step (migration 0006; NULL before it)."""
    final_mj_state: Mapped[bytes | None]
    """float64 MuJoCo state after the last step (migration 0006; NULL before it)."""


class Step(Base):
    """One control step; ``id`` is the global order the worker's feed follows."""

    __tablename__ = "steps"
    # The worker's feed: WHERE run_id = ? AND controller = 'human' AND id > ? ORDER BY id.
    __table_args__ = (Index("ix_steps_run_controller_id", "run_id", "controller", "id"),)

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id"), index=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)  # denormalised for the feed
    t: Mapped[int]
    wall_time: Mapped[float]
    obs: Mapped[bytes]  # float32[15]
    action: Mapped[bytes]  # float32[4], the executed action
    agent_action: Mapped[bytes | None]  # float32[4], the agent's proposal
    controller: Mapped[str] = mapped_column(String)  # "human" | "agent"
    reward: Mapped[float]
    terminated: Mapped[bool]
    truncated: Mapped[bool]
    handover: Mapped[bool]  # the controller changed at this step
    stalled: Mapped[bool] = mapped_column(default=False, server_default=sa_false())
    """The agent flew this step only because the person's held input went stale (dead-man: a page
    stall, a dropped connection); not a hand-back by the person."""
    requested: Mapped[bool] = mapped_column(default=False, server_default=sa_false())
    """The agent asked the person to take over at this step (requested interventions)."""
    mj_state: Mapped[bytes]  # float64[any]
    gust: Mapped[bytes | None]  # float32[3]


class Checkpoint(Base):
    """A policy file announced by the worker; ``version`` counts up per run."""

    __tablename__ = "checkpoints"
    __table_args__ = (UniqueConstraint("run_id", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    version: Mapped[int]
    path: Mapped[str] = mapped_column(String)
    created_at: Mapped[float]
    n_samples: Mapped[int]
    data_time: Mapped[float]  # wall time of the newest sample learned from
    metrics: Mapped[dict[str, Any]]


class Metric(Base):
    """One scalar of a run's learning curves."""

    __tablename__ = "metrics"
    __table_args__ = (Index("ix_metrics_run_id_id", "run_id", "id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    time: Mapped[float]
    version: Mapped[int | None]
    name: Mapped[str] = mapped_column(String)
    value: Mapped[float]


class Switch(Base):
    """A change of modality in a run (SPEC §1: the cycle's stages), by hand or by a switching
    function; ``reason`` says which and why ("manual", "budget: 4 of 4 demonstration episodes")."""

    __tablename__ = "switches"
    __table_args__ = (Index("ix_switches_run_id_id", "run_id", "id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    time: Mapped[float]
    episode_index: Mapped[int]
    """The first episode flown in the new modality."""
    from_mode: Mapped[str] = mapped_column(String)
    to_mode: Mapped[str] = mapped_column(String)
    reason: Mapped[str] = mapped_column(String)


class User(Base):
    """A person who may sign in when auth is on; ``role`` is "trainer", "labeler" or "viewer"."""

    __tablename__ = "users"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String, unique=True)
    role: Mapped[str] = mapped_column(String)
    created_at: Mapped[float]
    revoked_at: Mapped[float | None]


class Token(Base):
    """A sign-in token of a user. Only its SHA-256 is kept: the token itself is shown once."""

    __tablename__ = "tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    token_hash: Mapped[str] = mapped_column(String, unique=True)  # sha256 hex of the token
    prefix: Mapped[str] = mapped_column(String)  # its first 6 characters, to name it in listings
    created_at: Mapped[float]
    revoked_at: Mapped[float | None]
    last_used_at: Mapped[float | None]


class Label(Base):
    """A good/bad judgement of steps ``t_start..t_end`` (inclusive) of an episode.

    ``client_id`` is the browser's idempotency key: unique per user, so a retried POST stores one
    row. The local trainer (auth off) has ``user_id`` NULL, and NULLs never collide in a UNIQUE
    constraint, so a partial unique index covers that case on both SQLite and PostgreSQL.
    """

    __tablename__ = "labels"
    __table_args__ = (
        UniqueConstraint("user_id", "client_id"),
        Index("uq_labels_local_client_id", "client_id", unique=True,
              sqlite_where=column("user_id").is_(None), postgresql_where=column("user_id").is_(None)),
    )  # fmt: skip

    id: Mapped[int] = mapped_column(primary_key=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id"), index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))
    label: Mapped[str] = mapped_column(String)  # "good" | "bad"
    t_start: Mapped[int]
    t_end: Mapped[int]
    source: Mapped[str] = mapped_column(String)  # "live" | "replay" | "simulated"
    window_s: Mapped[float | None]  # credit window of a live label
    created_at: Mapped[float]
    client_id: Mapped[str] = mapped_column(String)


class PreferenceLabel(Base):
    """A labeler's answer to "A or B?" between two clips (an episode and a step range each,
    inclusive): "a", "b", "same" or "skip" (``vocab.Preference``; migration 0007).

    ``client_id`` is the idempotency key as in ``Label`` (unique per user; a partial unique index
    for the local trainer, whose ``user_id`` is NULL).
    """

    __tablename__ = "preferences"
    __table_args__ = (
        UniqueConstraint("user_id", "client_id"),
        Index("uq_preferences_local_client_id", "client_id", unique=True,
              sqlite_where=column("user_id").is_(None), postgresql_where=column("user_id").is_(None)),
    )  # fmt: skip

    id: Mapped[int] = mapped_column(primary_key=True)
    episode_a: Mapped[int] = mapped_column(ForeignKey("episodes.id"), index=True)
    a_start: Mapped[int]
    a_end: Mapped[int]
    episode_b: Mapped[int] = mapped_column(ForeignKey("episodes.id"), index=True)
    b_start: Mapped[int]
    b_end: Mapped[int]
    answer: Mapped[str] = mapped_column(String)  # "a" | "b" | "same" | "skip"
    user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"))
    created_at: Mapped[float]
    client_id: Mapped[str] = mapped_column(String)
