"""The store: the only code that reads or writes the database.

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
import math
import operator
import time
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
from sqlalchemy import Engine, case, create_engine, event, func, insert, select, update
from sqlalchemy.engine import make_url
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import StaticPool

from app.store.models import Base, Checkpoint, Episode, Metric, Run, Step

OBS_DIM, ACT_DIM, GUST_DIM = 15, 4, 3
CONTROLLERS = ("human", "agent")
MODES = ("demonstration", "intervention", "autonomous", "evaluation", "rl")
OUTCOMES = ("landed", "missed", "timeout", "interrupted", "aborted")
BUSY_TIMEOUT_MS = 5000
CSV_CHUNK = 2000  # rows fetched and written at a time by export_steps_csv

_F32, _F64 = np.dtype("<f4"), np.dtype("<f8")
_MIGRATIONS = Path(__file__).resolve().parent / "migrations"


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
            "obs": obs[-1].tobytes(), "action": act[-1].tobytes(),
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
    ) -> None:
        """Close an episode with its summary; an unknown or already-ended episode raises StoreError."""
        if outcome not in OUTCOMES:
            raise StoreError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        values = dict(
            outcome=outcome, success=None if success is None else bool(success),
            ret=None if ret is None else float(ret), n_steps=int(n_steps), human_steps=int(human_steps),
            interventions=int(interventions), ended_at=time.time(),
        )  # fmt: skip
        with self._write("end_episode") as s:
            q = update(Episode).where(Episode.id == episode_id, Episode.ended_at.is_(None)).values(**values)
            if s.execute(q).rowcount == 0:
                known = s.get(Episode, episode_id) is not None
                raise StoreError(f"episode {episode_id} {'has already ended' if known else 'is unknown'}")

    def mark_interrupted(self) -> int:
        """Close every episode never ended as "interrupted"; return how many.

        Meant for start-up, before the sim writes: an episode left open by a process that died.
        Its n_steps, human_steps and interventions (take-overs: handover steps flown by the human)
        and ret (sum of rewards) are recomputed from the steps that were committed.
        """
        human = Step.controller == "human"
        with self._write("mark_interrupted") as s:
            open_ids = s.scalars(select(Episode.id).where(Episode.ended_at.is_(None))).all()
            if not open_ids:
                return 0
            q = (
                select(
                    Step.episode_id, func.count(), func.sum(case((human, 1), else_=0)),
                    func.sum(case((human & Step.handover, 1), else_=0)), func.sum(Step.reward),
                )
                .where(Step.episode_id.in_(open_ids))
                .group_by(Step.episode_id)
            )  # fmt: skip
            stats = {e: (n, h, i, r) for e, n, h, i, r in s.execute(q)}
            now = time.time()
            rows = []
            for ep_id in open_ids:
                n, h, i, r = stats.get(ep_id, (0, 0, 0, None))
                rows.append(dict(
                    id=ep_id, outcome="interrupted", ended_at=now, n_steps=n, human_steps=h,
                    interventions=i, ret=r,
                ))  # fmt: skip
            s.execute(update(Episode), rows)
            return len(rows)

    def episodes(self, run_id: int) -> list[dict[str, Any]]:
        """A run's episodes in index order."""
        with self._read() as s:
            q = select(Episode).where(Episode.run_id == run_id).order_by(Episode.index)
            return [_as_dict(e) for e in s.scalars(q)]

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

    def export_steps_csv(self, run_id: int, file: TextIO) -> int:
        """Write a run's steps as CSV to a text file, streamed in chunks; return the row count."""
        cols = ["episode", "mode", "t", "wall_time", "controller", "reward", "terminated", "truncated", "handover"]
        writer = csv.writer(file)
        writer.writerow(
            cols + [f"obs_{i}" for i in range(OBS_DIM)] + [f"action_{i}" for i in range(ACT_DIM)]
            + [f"agent_action_{i}" for i in range(ACT_DIM)]
        )  # fmt: skip
        q = (
            select(
                Episode.index, Episode.mode, Step.t, Step.wall_time, Step.controller, Step.reward,
                Step.terminated, Step.truncated, Step.handover, Step.obs, Step.action, Step.agent_action,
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


def _csv_rows(chunk: Sequence[Any]) -> list[list[Any]]:
    """Rows of export_steps_csv for one chunk; arrays written as shortest float32 strings."""
    # Rows are unpacked by position: Row.index and Row.t are taken by the tuple/Row API.
    obs = _decode_many([r[9] for r in chunk], OBS_DIM).astype(str).tolist()
    act = _decode_many([r[10] for r in chunk], ACT_DIM).astype(str).tolist()
    none = [""] * ACT_DIM
    out = []
    for (index, mode, t, wall, who, reward, term, trunc, hand, _, _, agent), o, a in zip(chunk, obs, act, strict=True):
        agent = none if agent is None else np.frombuffer(agent, _F32).astype(str).tolist()
        out.append([index, mode, t, wall, who, reward, int(term), int(trunc), int(hand), *o, *a, *agent])
    return out
