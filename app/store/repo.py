"""The store: the only code that reads or writes the database.

It holds the trainer's runs, episodes, steps, checkpoints and metrics, and (from migration 0002)
the users who may sign in, their tokens (as SHA-256 only) and the good/bad labels of steps.

Every step flown in the trainer goes through ``Store.add_steps``; it is the source of truth for all
human data, so writes are validated before anything is written and each call is one transaction.
Per-step arrays are serialised here and nowhere else: little-endian float32 blobs for
observations, actions and gusts, float64 for the MuJoCo state, so SQLite (BLOB) and PostgreSQL
(BYTEA) hold the same bytes.

Concurrency: one engine per process and a session (or connection) per call, so a ``Store`` may be
shared by threads; construct one in each process (the sim writes steps while the training worker
reads them and writes checkpoints and metrics). On SQLite, WAL lets readers run beside the one
writer, and every write transaction starts with ``BEGIN IMMEDIATE`` so that two writers queue on
the busy timeout instead of failing with "database is locked" when a read would upgrade to a write.
Step ids follow commit order because only the sim inserts steps; the worker's feed
(``human_samples(after_id=...)``) relies on that.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import logging
import math
import operator
import re
import secrets
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from numpy.typing import ArrayLike
from sqlalchemy import (Double, Engine, and_, case, cast, create_engine, event, exists, func, insert, select, text,
                        update)
from sqlalchemy.engine import make_url
from sqlalchemy.exc import IntegrityError, SQLAlchemyError
from sqlalchemy.orm import Session, aliased, sessionmaker
from sqlalchemy.pool import StaticPool

from col_core import vocab

from app.store.models import Base, Checkpoint, Episode, Label, Metric, Run, Step, Switch, Token, User

log = logging.getLogger("col.store")

OBS_DIM, ACT_DIM, GUST_DIM = 15, 4, 3
CONTROLLERS = vocab.values(vocab.Controller)
MODES = vocab.values(vocab.Modality)
OUTCOMES = vocab.values(vocab.Outcome)
BUSY_TIMEOUT_MS = 5000
CSV_CHUNK = 2000  # rows fetched and written at a time by export_steps_csv
ROLES = ("trainer", "labeler", "viewer")
LABELS = vocab.values(vocab.Label)
LABEL_SOURCES = vocab.values(vocab.LabelSource)
TOKEN_BYTES = 32
TOKEN_PREFIX_CHARS = 6
LAST_USED_EVERY_S = 60.0  # user_for_token writes last_used_at at most this often per token
LIVE_SLACK_STEPS = 64  # an open episode's label may reach this far past its committed steps (~6 s)
_USER_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}")

_F32, _F64 = np.dtype("<f4"), np.dtype("<f8")
_MIGRATIONS = Path(__file__).resolve().parent / "migrations"



MIGRATION_LOCK_KEY = 0x636F6C5F6D6967
"""PostgreSQL advisory lock held while migrating (two servers opening one new database)."""

class StoreError(ValueError):
    """A refused write or an unknown id; nothing was written."""


@dataclass(frozen=True)
class StepRecord:
    """One control step as the sim hands it to ``Store.add_steps``."""

    t: int
    """Step index within the episode."""
    wall_time: float
    """Unix time at which the step was taken."""
    obs: ArrayLike
    """float32[15] observation the action was chosen from."""
    action: ArrayLike
    """float32[4] action executed."""
    agent_action: ArrayLike | None
    """float32[4] the agent's proposal (None when no agent was consulted)."""
    controller: str
    """Who flew the step: "human" or "agent"."""
    reward: float
    terminated: bool
    truncated: bool
    handover: bool
    """The controller changed at this step."""
    mj_state: ArrayLike
    """float64 MuJoCo state vector (any length)."""
    gust: ArrayLike | None
    """float32[3] wind gust, or None."""
    stalled: bool = False
    """The agent flew it only because the person's held input went stale (a page stall)."""


# ----------------------------------------------------------------------------- serialisation


def _vector(x: ArrayLike, dtype: np.dtype, n: int | None, what: str, i: int) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise StoreError(f"step {i}: {what} is not numeric: {e}") from None
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        want = f"({n},)" if n is not None else "1-D"
        raise StoreError(f"step {i}: {what} must have shape {want}, got {a.shape}")
    return a


def _require_finite(rows: list[np.ndarray], what: str, index: list[int] | None = None) -> None:
    """One vectorised check; ``index`` maps rows to step numbers when some steps have none."""
    finite = np.isfinite(np.stack(rows)).all(axis=1)
    if not finite.all():
        i = int(np.argmin(finite))
        raise StoreError(f"step {i if index is None else index[i]}: {what} has a non-finite value")


def _encode_steps(steps: Sequence[StepRecord]) -> list[dict[str, Any]]:
    """Validate every record, then return the row dicts (episode_id/run_id still to be set)."""
    obs, act, agent, agent_at = [], [], [], []
    rows = []
    for i, r in enumerate(steps):
        if r.controller not in CONTROLLERS:
            raise StoreError(f"step {i}: controller must be one of {CONTROLLERS}, got {r.controller!r}")
        try:
            t = operator.index(r.t)
        except TypeError:
            raise StoreError(f"step {i}: t must be an integer, got {r.t!r}") from None
        try:
            reward, wall = float(r.reward), float(r.wall_time)
        except (TypeError, ValueError):
            raise StoreError(f"step {i}: reward and wall_time must be numbers") from None
        if not (math.isfinite(reward) and math.isfinite(wall)):
            raise StoreError(f"step {i}: reward and wall_time must be finite, got {reward}, {wall}")
        obs.append(_vector(r.obs, _F32, OBS_DIM, "obs", i))
        act.append(_vector(r.action, _F32, ACT_DIM, "action", i))
        a = None if r.agent_action is None else _vector(r.agent_action, _F32, ACT_DIM, "agent_action", i)
        if a is not None:
            agent.append(a)
            agent_at.append(i)
        gust = None if r.gust is None else _vector(r.gust, _F32, GUST_DIM, "gust", i).tobytes()
        rows.append({
            "t": t, "wall_time": wall, "controller": r.controller, "reward": reward,
            "terminated": bool(r.terminated), "truncated": bool(r.truncated), "handover": bool(r.handover),
            "stalled": bool(r.stalled), "obs": obs[-1].tobytes(), "action": act[-1].tobytes(),
            "agent_action": None if a is None else a.tobytes(),
            "mj_state": _vector(r.mj_state, _F64, None, "mj_state", i).tobytes(), "gust": gust,
        })  # fmt: skip
    _require_finite(obs, "obs")
    _require_finite(act, "action")
    if agent:
        _require_finite(agent, "agent_action", agent_at)
    return rows


def _decode(blob: bytes | None, dtype: np.dtype) -> np.ndarray | None:
    """Bytes -> a writable native-order array (None stays None)."""
    return None if blob is None else np.frombuffer(blob, dtype).astype(dtype.newbyteorder("="))


def _decode_many(blobs: Sequence[bytes], width: int) -> np.ndarray:
    """Equal-length float32 blobs -> float32[N, width] in one pass."""
    return np.frombuffer(b"".join(blobs), _F32).reshape(-1, width).astype(np.float32)


def _as_dict(obj: Base) -> dict[str, Any]:
    return {c.key: getattr(obj, c.key) for c in obj.__table__.columns}


# ----------------------------------------------------------------------------- engine


def _sqlite_on_connect(dbapi_connection, _record) -> None:
    # Let SQLAlchemy emit BEGIN itself (see _sqlite_on_begin): the sqlite3 module would otherwise
    # begin lazily at the first write, so a read followed by a write could fail with "locked".
    dbapi_connection.isolation_level = None
    cur = dbapi_connection.cursor()
    cur.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    cur.execute("PRAGMA journal_mode = WAL")
    cur.execute("PRAGMA synchronous = NORMAL")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()


def _sqlite_on_begin(conn) -> None:
    conn.exec_driver_sql(f"BEGIN {conn.get_execution_options().get('sqlite_begin', '')}")


def _make_engine(url: str) -> tuple[Engine, Engine]:
    """The engine for reads and a copy of it (same pool) whose transactions are writes."""
    u = make_url(url)
    if u.get_backend_name() != "sqlite":
        engine = create_engine(url, pool_pre_ping=True)
        return engine, engine
    memory = u.database in (None, "", ":memory:") or u.query.get("mode") == "memory"
    kw: dict[str, Any] = {"connect_args": {"check_same_thread": False}}
    if memory:
        kw["poolclass"] = StaticPool  # one connection, so every thread sees the same database
    else:
        Path(u.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, **kw)
    event.listen(engine, "connect", _sqlite_on_connect)
    event.listen(engine, "begin", _sqlite_on_begin)
    return engine, engine.execution_options(sqlite_begin="IMMEDIATE")


def default_url(data_dir: str | Path) -> str:
    """The SQLite file ``<data_dir>/col.db`` that ``col serve`` and ``col users`` use by default."""
    return f"sqlite:///{(Path(data_dir) / 'col.db').as_posix()}"


def hash_token(token: str) -> str:
    """SHA-256 hex of a token: tokens are 32 random bytes, so a fast hash is enough (no salt)."""
    return hashlib.sha256(token.encode()).hexdigest()


def alembic_config(connection=None) -> Config:
    """Alembic configuration of the store's migrations, built in code (no alembic.ini)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(_MIGRATIONS).replace("%", "%%"))
    cfg.attributes["connection"] = connection
    return cfg


# ----------------------------------------------------------------------------- the store


class Store:
    """Runs, episodes, steps, checkpoints and metrics of the trainer.

    Args:
        url: SQLAlchemy URL, e.g. ``sqlite:///data/col.db`` or ``postgresql+psycopg://...``.
            The parent folder of a SQLite file is created if missing. The schema is migrated to
            the newest revision on construction (a no-op when it already is).
    """

    def __init__(self, url: str):
        self.url = url
        self._engine, self._write_engine = _make_engine(url)
        self._read = sessionmaker(self._engine, expire_on_commit=False)
        self._writer = sessionmaker(self._write_engine, expire_on_commit=False)
        self._upgrade()

    def _upgrade(self) -> None:
        head = ScriptDirectory.from_config(alembic_config()).get_current_head()
        with self._engine.connect() as conn:  # a read: opening an up-to-date store never waits on a writer
            if MigrationContext.configure(conn).get_current_heads() == (head,):
                return
        # One write transaction: a second process migrating at the same time waits, then finds head.
        with self._write_engine.begin() as conn:
            if conn.dialect.name == "postgresql":  # PostgreSQL does not queue DDL: serialise explicitly
                conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
            command.upgrade(alembic_config(conn), "head")

    def close(self) -> None:
        """Close every pooled connection."""
        self._engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @contextlib.contextmanager
    def _write(self, what: str) -> Iterator[Session]:
        """A session in a write transaction; constraint violations become StoreError."""
        try:
            with self._writer.begin() as s:
                yield s
        except IntegrityError as e:
            raise StoreError(f"{what}: {e.orig}") from e

    # ------------------------------------------------------------------------- runs

    def create_run(self, name: str, env_id: str, config: dict[str, Any]) -> int:
        """Insert a run (status "active") and return its id."""
        with self._write("create_run") as s:
            run = Run(name=name, env_id=env_id, created_at=time.time(), config=dict(config))
            s.add(run)
            s.flush()
            return run.id

    def get_run(self, run_id: int) -> dict[str, Any] | None:
        """The run with its counts (episodes, steps, human_steps), or None."""
        with self._read() as s:
            run = s.get(Run, run_id)
            return None if run is None else _as_dict(run) | self._counts(s, run_id)

    def list_runs(self) -> list[dict[str, Any]]:
        """Every run, oldest first, each with its counts (episodes, steps, human_steps)."""
        with self._read() as s:
            runs = [_as_dict(r) for r in s.scalars(select(Run).order_by(Run.id))]
            n_ep = dict(s.execute(select(Episode.run_id, func.count()).group_by(Episode.run_id)).all())
            per = select(Step.run_id, Step.controller, func.count()).group_by(Step.run_id, Step.controller)
            steps: dict[tuple[int, str], int] = {(r, c): n for r, c, n in s.execute(per)}
        for r in runs:
            human, agent = steps.get((r["id"], "human"), 0), steps.get((r["id"], "agent"), 0)
            r.update(episodes=n_ep.get(r["id"], 0), steps=human + agent, human_steps=human)
        return runs

    def set_run_status(self, run_id: int, status: str) -> None:
        """Set a run's status (e.g. "active", "finished")."""
        with self._write("set_run_status") as s:
            self._update_one(s, Run, run_id, status=status)

    def counts(self, run_id: int) -> dict[str, int]:
        """Episodes, steps and human steps of a run (index-only counts)."""
        with self._read() as s:
            return self._counts(s, run_id)

    @staticmethod
    def _counts(s: Session, run_id: int) -> dict[str, int]:
        episodes = s.scalar(select(func.count()).select_from(Episode).where(Episode.run_id == run_id))
        per = select(Step.controller, func.count()).where(Step.run_id == run_id).group_by(Step.controller)
        by = dict(s.execute(per).all())
        return {"episodes": episodes, "steps": sum(by.values()), "human_steps": by.get("human", 0)}

    @staticmethod
    def _update_one(s: Session, model: type[Base], row_id: int, **values: Any) -> None:
        res = s.execute(update(model).where(model.id == row_id).values(**values))
        if res.rowcount == 0:
            raise StoreError(f"unknown {model.__tablename__} id {row_id}")

    # ------------------------------------------------------------------------- episodes

    def start_episode(
        self, run_id: int, index: int, mode: str, seed: int, model_hash: str, policy_version: int | None = None
    ) -> int:
        """Insert an open episode and return its id; ``index`` is unique within the run."""
        if mode not in MODES:
            raise StoreError(f"mode must be one of {MODES}, got {mode!r}")
        with self._write("start_episode") as s:
            ep = Episode(
                run_id=run_id, index=index, mode=mode, seed=seed, model_hash=model_hash,
                policy_version=policy_version, started_at=time.time(),
            )  # fmt: skip
            s.add(ep)
            s.flush()
            return ep.id

    def end_episode(
        self,
        episode_id: int,
        outcome: str,
        success: bool | None,
        ret: float | None,
        n_steps: int,
        human_steps: int,
        interventions: int,
        stalled_steps: int = 0,
    ) -> None:
        """Close an episode with its summary; an unknown or already-ended episode raises StoreError."""
        if outcome not in OUTCOMES:
            raise StoreError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        values = dict(
            outcome=outcome, success=None if success is None else bool(success),
            ret=None if ret is None else float(ret), n_steps=int(n_steps), human_steps=int(human_steps),
            interventions=int(interventions), stalled_steps=int(stalled_steps), ended_at=time.time(),
        )  # fmt: skip
        with self._write("end_episode") as s:
            q = update(Episode).where(Episode.id == episode_id, Episode.ended_at.is_(None)).values(**values)
            if s.execute(q).rowcount == 0:
                known = s.get(Episode, episode_id) is not None
                raise StoreError(f"episode {episode_id} {'has already ended' if known else 'is unknown'}")

    def mark_interrupted(self) -> int:
        """Close every episode never ended as "interrupted"; return how many.

        Meant for start-up, before the sim writes: an episode left open by a process that died.
        Its n_steps, human_steps, interventions (take-overs: handover steps flown by the human,
        except the person's return after steps lost to a stall), stalled_steps and ret (sum of
        rewards) are recomputed from the steps that were committed.
        """
        human = Step.controller == "human"
        before = aliased(Step)
        with self._write("mark_interrupted") as s:
            open_ids = s.scalars(select(Episode.id).where(Episode.ended_at.is_(None))).all()
            if not open_ids:
                return 0
            q = (
                select(
                    Step.episode_id, func.count(), func.sum(case((human, 1), else_=0)),
                    func.sum(case((human & Step.handover, 1), else_=0)), func.sum(Step.reward),
                    func.sum(case((Step.stalled, 1), else_=0)),
                )
                .where(Step.episode_id.in_(open_ids))
                .group_by(Step.episode_id)
            )  # fmt: skip
            stats = {e: (n, h, i, r, st) for e, n, h, i, r, st in s.execute(q)}
            resumed = select(Step.episode_id, func.count()).join(  # a take-over right after a stall
                before, (before.episode_id == Step.episode_id) & (before.t == Step.t - 1)
            ).where(Step.episode_id.in_(open_ids), human, Step.handover, before.stalled).group_by(Step.episode_id)
            resumes = dict(s.execute(resumed).all())
            now = time.time()
            rows = []
            for ep_id in open_ids:
                n, h, i, r, st = stats.get(ep_id, (0, 0, 0, None, 0))
                rows.append(dict(
                    id=ep_id, outcome="interrupted", ended_at=now, n_steps=n, human_steps=h,
                    interventions=i - resumes.get(ep_id, 0), ret=r, stalled_steps=st or 0,
                ))  # fmt: skip
            s.execute(update(Episode), rows)
            return len(rows)

    def episodes(self, run_id: int) -> list[dict[str, Any]]:
        """A run's episodes in index order, each with its ``good`` and ``bad`` label counts (live
        presses, replay labels and simulated ones alike)."""
        votes = _votes().subquery()
        q = (
            select(Episode, func.coalesce(votes.c.good, 0), func.coalesce(votes.c.bad, 0))
            .outerjoin(votes, votes.c.episode_id == Episode.id)
            .where(Episode.run_id == run_id)
            .order_by(Episode.index)
        )
        with self._read() as s:
            return [_as_dict(e) | {"good": int(g), "bad": int(b)} for e, g, b in s.execute(q)]

    def get_episode(self, episode_id: int) -> dict[str, Any] | None:
        with self._read() as s:
            ep = s.get(Episode, episode_id)
            return None if ep is None else _as_dict(ep)

    def set_label(self, episode_id: int, label: str | None) -> None:
        """Set (or clear with None) the good/bad label of an episode."""
        with self._write("set_label") as s:
            self._update_one(s, Episode, episode_id, label=label)

    # ------------------------------------------------------------------------- steps

    def add_steps(self, episode_id: int, steps: Sequence[StepRecord]) -> None:
        """Append steps to an open episode in one transaction.

        Every record is validated first (obs float32[15], action and agent_action float32[4],
        all finite; controller "human" or "agent"; gust float32[3]; mj_state 1-D); on any error
        StoreError is raised and nothing is written. Write the last steps before ``end_episode``:
        an ended episode refuses more.
        """
        if not steps:
            return
        rows = _encode_steps(steps)
        with self._write("add_steps") as s:
            ep = s.execute(select(Episode.run_id, Episode.ended_at).where(Episode.id == episode_id)).one_or_none()
            if ep is None:
                raise StoreError(f"add_steps: episode {episode_id} is unknown")
            if ep.ended_at is not None:
                raise StoreError(f"add_steps: episode {episode_id} has already ended")
            for r in rows:
                r["episode_id"], r["run_id"] = episode_id, ep.run_id
            s.execute(insert(Step), rows)

    def steps(self, episode_id: int) -> list[dict[str, Any]]:
        """An episode's steps in order, arrays decoded (float32; mj_state float64)."""
        with self._read() as s:
            rows = [_as_dict(r) for r in s.scalars(select(Step).where(Step.episode_id == episode_id).order_by(Step.id))]
        for r in rows:
            for key in ("obs", "action", "agent_action", "gust"):
                r[key] = _decode(r[key], _F32)
            r["mj_state"] = _decode(r["mj_state"], _F64)
        return rows

    def human_samples(
        self, run_id: int, after_id: int = 0, *, limit: int | None = None
    ) -> tuple[int, float | None, np.ndarray, np.ndarray]:
        """The worker's feed: human-flown steps of a run with id > after_id, in id order.

        Returns:
            (last_id, newest_wall_time, obs float32[N, 15], actions float32[N, 4]); with no new
            steps, (after_id, None, empty, empty). ``limit`` caps N (the oldest come first).
        """
        q = (
            select(Step.id, Step.wall_time, Step.obs, Step.action)
            .where(Step.run_id == run_id, Step.controller == "human", Step.id > after_id)
            .order_by(Step.id)
            .limit(limit)
        )
        with self._engine.connect() as conn:
            rows = conn.execute(q).all()
        if not rows:
            return after_id, None, np.empty((0, OBS_DIM), np.float32), np.empty((0, ACT_DIM), np.float32)
        ids, times, obs, act = zip(*rows, strict=True)
        return ids[-1], max(times), _decode_many(obs, OBS_DIM), _decode_many(act, ACT_DIM)

    def step_feed(self, run_id: int, after_id: int = 0, *, limit: int | None = None) -> dict[str, np.ndarray]:
        """The worker's history feed: every step of a run (both controllers) with id > after_id,
        in id order, with what observation-history features need and nothing else.

        Returns:
            ``{"id": int64[N], "episode_id": int64[N], "t": int64[N], "wall_time": float64[N],
            "human": bool[N], "obs": float32[N, 15], "action": float32[N, 4]}`` (N = 0 when
            nothing is new). ``limit`` caps N (the oldest come first).
        """
        q = (
            select(Step.id, Step.episode_id, Step.t, Step.wall_time, Step.controller, Step.obs, Step.action)
            .where(Step.run_id == run_id, Step.id > after_id)
            .order_by(Step.id)
            .limit(limit)
        )
        with self._engine.connect() as conn:
            rows = conn.execute(q).all()
        if not rows:
            return {"id": np.empty(0, np.int64), "episode_id": np.empty(0, np.int64), "t": np.empty(0, np.int64),
                    "wall_time": np.empty(0, np.float64), "human": np.empty(0, bool),
                    "obs": np.empty((0, OBS_DIM), np.float32), "action": np.empty((0, ACT_DIM), np.float32)}
        ids, eps, ts, times, ctl, obs, act = zip(*rows, strict=True)
        return {"id": np.asarray(ids, np.int64), "episode_id": np.asarray(eps, np.int64), "t": np.asarray(ts, np.int64),
                "wall_time": np.asarray(times, np.float64), "human": np.asarray([c == "human" for c in ctl], bool),
                "obs": _decode_many(obs, OBS_DIM), "action": _decode_many(act, ACT_DIM)}

    def export_steps_csv(self, run_id: int, file: TextIO) -> int:
        """Write a run's steps as CSV to a text file, streamed in chunks; return the row count."""
        cols = ["episode", "mode", "t", "wall_time", "controller", "reward", "terminated", "truncated", "handover",
                "stalled"]
        writer = csv.writer(file)
        writer.writerow(
            cols + [f"obs_{i}" for i in range(OBS_DIM)] + [f"action_{i}" for i in range(ACT_DIM)]
            + [f"agent_action_{i}" for i in range(ACT_DIM)]
        )  # fmt: skip
        q = (
            select(
                Episode.index, Episode.mode, Step.t, Step.wall_time, Step.controller, Step.reward,
                Step.terminated, Step.truncated, Step.handover, Step.stalled, Step.obs, Step.action,
                Step.agent_action,
            )
            .join(Episode, Step.episode_id == Episode.id)
            .where(Step.run_id == run_id)
            .order_by(Step.id)
        )  # fmt: skip
        n = 0
        with self._engine.connect() as conn:
            for chunk in conn.execution_options(yield_per=CSV_CHUNK).execute(q).partitions():
                writer.writerows(_csv_rows(chunk))
                n += len(chunk)
        return n

    # ------------------------------------------------------------------------- checkpoints

    def add_checkpoint(
        self, run_id: int, version: int, path: str, n_samples: int, data_time: float, metrics: dict[str, Any]
    ) -> int:
        """Announce a checkpoint file; ``version`` must be new for the run."""
        with self._write("add_checkpoint") as s:
            ck = Checkpoint(
                run_id=run_id, version=version, path=str(path), created_at=time.time(),
                n_samples=n_samples, data_time=float(data_time), metrics=dict(metrics),
            )  # fmt: skip
            s.add(ck)
            s.flush()
            return ck.id

    def latest_checkpoint(self, run_id: int) -> dict[str, Any] | None:
        """The run's checkpoint of highest version, or None."""
        with self._read() as s:
            q = select(Checkpoint).where(Checkpoint.run_id == run_id).order_by(Checkpoint.version.desc()).limit(1)
            ck = s.scalars(q).first()
            return None if ck is None else _as_dict(ck)

    def checkpoints(self, run_id: int) -> list[dict[str, Any]]:
        """A run's checkpoints by version."""
        with self._read() as s:
            q = select(Checkpoint).where(Checkpoint.run_id == run_id).order_by(Checkpoint.version)
            return [_as_dict(c) for c in s.scalars(q)]

    # ------------------------------------------------------------------------- metrics

    def add_metrics(self, run_id: int, rows: Sequence[dict[str, Any]]) -> None:
        """Append scalars ({"time", "version", "name", "value"}); a non-finite value refuses all."""
        if not rows:
            return
        clean = []
        for i, r in enumerate(rows):
            try:
                value, t, name, version = float(r["value"]), float(r["time"]), str(r["name"]), r.get("version")
            except (KeyError, TypeError, ValueError) as e:
                raise StoreError(f"metric {i}: needs time, name and a numeric value ({e!r})") from None
            if not (math.isfinite(value) and math.isfinite(t)):
                raise StoreError(f"metric {i} ({name}): value and time must be finite, got {value}, {t}")
            version = None if version is None else int(version)
            clean.append({"run_id": run_id, "time": t, "version": version, "name": name, "value": value})
        with self._write("add_metrics") as s:
            s.execute(insert(Metric), clean)

    def metrics(self, run_id: int, after_id: int = 0) -> list[dict[str, Any]]:
        """A run's metric rows with id > after_id, ascending id."""
        with self._read() as s:
            q = select(Metric).where(Metric.run_id == run_id, Metric.id > after_id).order_by(Metric.id)
            return [_as_dict(m) for m in s.scalars(q)]

    def latest_metric(self, run_id: int, name: str) -> dict[str, Any] | None:
        """The newest row of one metric of a run (highest id), or None."""
        with self._read() as s:
            q = (select(Metric).where(Metric.run_id == run_id, Metric.name == name)
                 .order_by(Metric.id.desc()).limit(1))
            row = s.scalars(q).first()
            return None if row is None else _as_dict(row)

    # ------------------------------------------------------------------------- modality switches

    def add_switch(self, run_id: int, *, episode_index: int, from_mode: str, to_mode: str, reason: str,
                   at: float | None = None) -> int:
        """Log a change of modality; ``episode_index`` is the first episode in ``to_mode``."""
        if from_mode == to_mode:
            raise StoreError(f"a switch needs two different modalities, got {from_mode!r} twice")
        with self._write("add_switch") as s:
            row = Switch(run_id=run_id, time=time.time() if at is None else float(at),
                         episode_index=int(episode_index), from_mode=str(from_mode), to_mode=str(to_mode),
                         reason=str(reason)[:200])
            s.add(row)
            s.flush()
            return row.id

    def switches(self, run_id: int) -> list[dict[str, Any]]:
        """A run's modality switches in order."""
        with self._read() as s:
            q = select(Switch).where(Switch.run_id == run_id).order_by(Switch.id)
            return [_as_dict(r) for r in s.scalars(q)]

    # ------------------------------------------------------------------------- users and tokens

    def create_user(self, name: str, role: str) -> tuple[int, str]:
        """Add a user with a first token; return (user_id, token). The token is not kept: show it once."""
        if not isinstance(name, str) or not _USER_NAME.fullmatch(name):
            raise StoreError("a user name is 1-64 letters, digits or _ . @ -, starting with a letter or digit")
        if role not in ROLES:
            raise StoreError(f"role must be one of {ROLES}, got {role!r}")
        token, digest = _new_token()
        with self._write("create_user") as s:
            if s.scalar(select(User.id).where(User.name == name)) is not None:
                raise StoreError(f"a user named {name!r} exists (names stay taken after a revoke)")
            user = User(name=name, role=role, created_at=time.time())
            s.add(user)
            s.flush()
            s.add(Token(user_id=user.id, token_hash=digest, prefix=token[:TOKEN_PREFIX_CHARS], created_at=time.time()))
            return user.id, token

    def add_token(self, user_id: int) -> str:
        """Issue another token to an active user and return it (shown once)."""
        token, digest = _new_token()
        with self._write("add_token") as s:
            user = s.get(User, user_id)
            if user is None or user.revoked_at is not None:
                raise StoreError(f"user {user_id} is {'unknown' if user is None else 'revoked'}")
            s.add(Token(user_id=user_id, token_hash=digest, prefix=token[:TOKEN_PREFIX_CHARS], created_at=time.time()))
        return token

    def revoke_token(self, prefix_or_id: str | int) -> int:
        """Revoke one token, named by its id (int) or its 6-character prefix (str); return its id.

        A prefix shared by several active tokens is refused (name the id instead). Revoking an
        already revoked token is a no-op.
        """
        by_id = isinstance(prefix_or_id, int)
        where = Token.id == prefix_or_id if by_id else Token.prefix == str(prefix_or_id)
        with self._write("revoke_token") as s:
            found = s.execute(select(Token.id, Token.revoked_at).where(where)).all()
            if not found:
                raise StoreError(f"no token {'id' if by_id else 'prefix'} {prefix_or_id!r}")
            active = [t.id for t in found if t.revoked_at is None]
            if len(active) > 1:
                raise StoreError(f"prefix {prefix_or_id!r} names tokens {active}: revoke one by id")
            if not active:
                return found[0].id
            s.execute(update(Token).where(Token.id == active[0]).values(revoked_at=time.time()))
            return active[0]

    def revoke_user(self, name: str) -> int:
        """Revoke a user and every token of theirs; return how many tokens were still active."""
        now = time.time()
        with self._write("revoke_user") as s:
            user_id = s.scalar(select(User.id).where(User.name == name))
            if user_id is None:
                raise StoreError(f"no user named {name!r}")
            s.execute(update(User).where(User.id == user_id, User.revoked_at.is_(None)).values(revoked_at=now))
            q = update(Token).where(Token.user_id == user_id, Token.revoked_at.is_(None)).values(revoked_at=now)
            return s.execute(q).rowcount

    def users(self) -> list[dict[str, Any]]:
        """Every user, oldest first, with their tokens' id, prefix and times (never a hash)."""
        with self._read() as s:
            users = [_as_dict(u) for u in s.scalars(select(User).order_by(User.id))]
            q = select(Token.id, Token.user_id, Token.prefix, Token.created_at, Token.revoked_at, Token.last_used_at)
            tokens = s.execute(q.order_by(Token.id)).mappings().all()
        for u in users:
            u["tokens"] = [{k: t[k] for k in t if k != "user_id"} for t in tokens if t["user_id"] == u["id"]]
        return users

    def user_for_token(self, token: str) -> dict[str, Any] | None:
        """The active user a token signs in, as {user_id, name, role, token_id}; None if unknown or revoked.

        Notes the token's ``last_used_at``, writing at most once a minute per token.
        """
        if not isinstance(token, str) or not 0 < len(token) <= 256:
            return None
        q = (
            select(Token.id, Token.last_used_at, User.id.label("user_id"), User.name, User.role)
            .join(User, Token.user_id == User.id)
            .where(Token.token_hash == hash_token(token), Token.revoked_at.is_(None), User.revoked_at.is_(None))
        )
        with self._engine.connect() as conn:
            row = conn.execute(q).one_or_none()
        if row is None:
            return None
        now = time.time()
        if row.last_used_at is None or now - row.last_used_at >= LAST_USED_EVERY_S:
            self._note_token_use(row.id, now)
        return {"user_id": row.user_id, "name": row.name, "role": row.role, "token_id": row.id}

    def _note_token_use(self, token_id: int, now: float) -> None:
        stale = (Token.last_used_at.is_(None)) | (Token.last_used_at < now - LAST_USED_EVERY_S)
        try:
            with self._writer.begin() as s:
                s.execute(update(Token).where(Token.id == token_id, stale).values(last_used_at=now))
        except SQLAlchemyError:  # bookkeeping only: a busy database must not refuse a sign-in
            log.debug("could not note the use of token %d", token_id, exc_info=True)

    # ------------------------------------------------------------------------- labels

    def add_label(
        self,
        episode_id: int,
        user_id: int | None,
        label: str,
        t_start: int,
        t_end: int,
        source: str,
        window_s: float | None = None,
        client_id: str | None = None,
    ) -> tuple[int, bool]:
        """Store a good/bad label of steps ``t_start..t_end`` (inclusive); return (label_id, created).

        Idempotent on (user_id, client_id): a retry with the same key returns the first row's id
        and ``created=False`` (even when two identical inserts race); the same key with another
        episode, label or range is refused. ``user_id`` None is the local trainer (auth off);
        ``client_id`` None gets a fresh key. The range must lie within the episode: below its
        ``n_steps`` once it has ended; while it is open, at most ``LIVE_SLACK_STEPS`` past its
        last committed step (the sim writes steps in batches, a live label may run ahead).
        """
        row = _label_row(episode_id, user_id, label, t_start, t_end, source, window_s, client_id)
        existing = self._label_by_key(user_id, row["client_id"])
        if existing is not None:
            return _same_label(existing, row), False
        try:
            with self._writer.begin() as s:
                found = s.scalars(select(Label).where(_label_key(user_id, row["client_id"]))).first()
                if found is not None:  # inserted since the read above
                    return _same_label(_as_dict(found), row), False
                self._check_label_range(s, row)
                new = Label(**row, created_at=time.time())
                s.add(new)
                s.flush()
                return new.id, True
        except IntegrityError as e:  # a concurrent insert of the same key won the race (or a bad user_id)
            existing = self._label_by_key(user_id, row["client_id"])
            if existing is None:
                raise StoreError(f"add_label: {e.orig}") from e
            return _same_label(existing, row), False

    def _label_by_key(self, user_id: int | None, client_id: str) -> dict[str, Any] | None:
        with self._read() as s:
            found = s.scalars(select(Label).where(_label_key(user_id, client_id))).first()
            return None if found is None else _as_dict(found)

    @staticmethod
    def _check_label_range(s: Session, row: dict[str, Any]) -> None:
        ep = s.execute(select(Episode.ended_at, Episode.n_steps).where(Episode.id == row["episode_id"])).one_or_none()
        if ep is None:
            raise StoreError(f"add_label: episode {row['episode_id']} is unknown")
        if ep.ended_at is not None:
            limit, what = ep.n_steps - 1, f"its {ep.n_steps} steps"
        else:
            last = s.scalar(select(func.max(Step.t)).where(Step.episode_id == row["episode_id"]))
            limit = (-1 if last is None else last) + LIVE_SLACK_STEPS
            what = f"{LIVE_SLACK_STEPS} steps past its last committed step ({last}) while it is open"
            what = what if last is not None else f"steps 0..{limit} while it is open with none committed"
        if row["t_end"] > limit:
            raise StoreError(f"add_label: steps {row['t_start']}..{row['t_end']} are not within episode "
                             f"{row['episode_id']}: {what}")  # fmt: skip

    def labels(self, episode_id: int) -> list[dict[str, Any]]:
        """An episode's labels in the order they were stored, each with the user's name (None: local)."""
        return self._labels(Label.episode_id == episode_id)

    def labels_for_run(self, run_id: int) -> list[dict[str, Any]]:
        """Every label of a run's episodes in the order they were stored."""
        return self._labels(Episode.run_id == run_id)

    def _labels(self, where) -> list[dict[str, Any]]:
        q = (
            select(Label, User.name)
            .join(Episode, Label.episode_id == Episode.id)
            .outerjoin(User, Label.user_id == User.id)
            .where(where)
            .order_by(Label.id)
        )
        with self._read() as s:
            return [_as_dict(lab) | {"user": name} for lab, name in s.execute(q)]

    def label_queue(self, run_id: int | None = None, user_id: int | None = None, limit: int = 20) -> list[dict]:
        """Ended episodes (with steps) that ``user_id`` has not labelled yet, the most useful first.

        Order: episodes nobody has labelled; then the most disputed (good/bad votes nearest
        50/50); then the newest. Each row is the episode with its ``good`` and ``bad`` counts.
        """
        votes = _votes().subquery()
        good, bad = func.coalesce(votes.c.good, 0), func.coalesce(votes.c.bad, 0)
        total = good + bad
        margin = cast(func.abs(good - bad), Double) / func.nullif(total, 0)  # 0 = an even split
        mine = exists().where(Label.episode_id == Episode.id, _label_user(user_id))
        q = (
            select(Episode, good, bad)
            .outerjoin(votes, votes.c.episode_id == Episode.id)
            .where(Episode.ended_at.is_not(None), Episode.n_steps > 0, ~mine)
            .order_by(case((total == 0, 0), else_=1), func.coalesce(margin, 0.0), Episode.ended_at.desc(),
                      Episode.id.desc())
            .limit(max(0, int(limit)))
        )  # fmt: skip
        if run_id is not None:
            q = q.where(Episode.run_id == run_id)
        with self._read() as s:
            return [_as_dict(ep) | {"good": g, "bad": b} for ep, g, b in s.execute(q)]

    def agreement(self, episode_id: int) -> dict[str, Any]:
        """Votes on an episode: {"good": n, "bad": n, "agreement": majority share, None without votes}.

        Each label row is one vote (a person may label several ranges of one episode).
        """
        with self._read() as s:
            row = s.execute(_votes().where(Label.episode_id == episode_id)).one_or_none()
        good, bad = (0, 0) if row is None else (int(row.good), int(row.bad))
        return {"good": good, "bad": bad, "agreement": max(good, bad) / (good + bad) if good + bad else None}


def _csv_rows(chunk: Sequence[Any]) -> list[list[Any]]:
    """Rows of export_steps_csv for one chunk; arrays written as shortest float32 strings."""
    # Rows are unpacked by position: Row.index and Row.t are taken by the tuple/Row API.
    obs = _decode_many([r[10] for r in chunk], OBS_DIM).astype(str).tolist()
    act = _decode_many([r[11] for r in chunk], ACT_DIM).astype(str).tolist()
    none = [""] * ACT_DIM
    out = []
    for (index, mode, t, wall, who, reward, term, trunc, hand, stall, _, _, agent), o, a in zip(chunk, obs, act,
                                                                                              strict=True):
        agent = none if agent is None else np.frombuffer(agent, _F32).astype(str).tolist()
        out.append([index, mode, t, wall, who, reward, int(term), int(trunc), int(hand), int(stall), *o, *a,
                    *agent])
    return out


# ----------------------------------------------------------------------------- users and labels


def _new_token() -> tuple[str, str]:
    """A fresh token (43 URL-safe characters) and its hash. It never starts with "-": its prefix
    is typed on command lines (``col users revoke-token PREFIX``), where argparse would read a
    leading "-" as an option."""
    token = secrets.token_urlsafe(TOKEN_BYTES)
    while token.startswith("-"):
        token = secrets.token_urlsafe(TOKEN_BYTES)
    return token, hash_token(token)


def _label_user(user_id: int | None):
    return Label.user_id.is_(None) if user_id is None else Label.user_id == user_id


def _label_key(user_id: int | None, client_id: str):
    return and_(_label_user(user_id), Label.client_id == client_id)


def _votes():
    """SELECT episode_id, good, bad FROM labels GROUP BY episode_id."""
    count = lambda value: func.sum(case((Label.label == value, 1), else_=0))
    return select(Label.episode_id, count("good").label("good"), count("bad").label("bad")).group_by(Label.episode_id)


def _label_row(episode_id, user_id, label, t_start, t_end, source, window_s, client_id) -> dict[str, Any]:
    """Validate add_label's arguments (not yet the range against the episode) into a row."""
    if label not in LABELS:
        raise StoreError(f"label must be one of {LABELS}, got {label!r}")
    if source not in LABEL_SOURCES:
        raise StoreError(f"source must be one of {LABEL_SOURCES}, got {source!r}")
    try:
        t_start, t_end = operator.index(t_start), operator.index(t_end)
    except TypeError:
        raise StoreError(f"t_start and t_end must be integers, got {t_start!r}, {t_end!r}") from None
    if not 0 <= t_start <= t_end:
        raise StoreError(f"need 0 <= t_start <= t_end, got {t_start}..{t_end}")
    if window_s is not None:
        try:
            window_s = float(window_s)
        except (TypeError, ValueError):
            raise StoreError(f"window_s must be a number, got {window_s!r}") from None
        if not (math.isfinite(window_s) and window_s >= 0):
            raise StoreError(f"window_s must be finite and >= 0, got {window_s}")
    client_id = uuid.uuid4().hex if client_id is None else client_id
    if not isinstance(client_id, str) or not 0 < len(client_id) <= 128:
        raise StoreError("client_id must be a string of 1-128 characters")
    return dict(episode_id=episode_id, user_id=user_id, label=label, t_start=t_start, t_end=t_end, source=source,
                window_s=window_s, client_id=client_id)  # fmt: skip


def _same_label(existing: dict[str, Any], row: dict[str, Any]) -> int:
    """The id of a stored label that a retry names again; another label under its key is refused."""
    keys = ("episode_id", "label", "t_start", "t_end")
    if any(existing[k] != row[k] for k in keys):
        raise StoreError(f"client_id {row['client_id']!r} already names label {existing['id']} "
                         f"({', '.join(f'{k}={existing[k]}' for k in keys)})")  # fmt: skip
    return existing["id"]
