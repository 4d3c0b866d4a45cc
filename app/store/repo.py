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
import logging
import time
from collections.abc import Iterator, Sequence
from typing import Any, TextIO

import numpy as np
from alembic import command
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import case, func, insert, select, text, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, aliased, sessionmaker

from col_core.envs.quadrotor.landing import ACTION_NAMES, OBS_NAMES

from app.store.codec import (_F32, _F64, ACT_DIM, CONTROLLERS, GUST_DIM, MODES, OBS_DIM, OUTCOMES, StepRecord, StoreError,
                             _csv_rows, _decode, _decode_many, _encode_steps, _vector)
from app.store.engine import BUSY_TIMEOUT_MS, MIGRATION_LOCK_KEY, _make_engine, alembic_config, default_url
from app.store.columns import ColumnsMixin
from app.store.human import HumanTimeMixin
from app.store.labels import LABEL_SOURCES, LABELS, LIVE_SLACK_STEPS, LabelsMixin, _votes
from app.store.preferences import PreferencesMixin
from app.store.training import TrainingMixin
from app.store.users import ROLES, UsersMixin, hash_token
from app.store.models import Base, Episode, Run, Step
from app.store.rows import EpisodeRow, EpisodeWithVotes, RunCounts, RunRow, StepFeed, StepRow, _columns

log = logging.getLogger("col.store")

CSV_CHUNK = 2000  # rows fetched and written at a time by export_steps_csv
__all__ = ["ACT_DIM", "BUSY_TIMEOUT_MS", "CONTROLLERS", "CSV_CHUNK", "GUST_DIM", "LABELS", "LABEL_SOURCES",
           "LIVE_SLACK_STEPS", "MIGRATION_LOCK_KEY", "MODES", "OBS_DIM", "OUTCOMES", "ROLES", "StepRecord", "Store",
           "StoreError", "alembic_config", "default_url", "hash_token"]


# ----------------------------------------------------------------------------- the store


def step_array_columns() -> list[str]:
    """The named columns of a step's arrays in tables (CSV, parquet): ``obs_x`` .. ``obs_pad_radius``,
    ``action_roll`` .. ``action_throttle``, ``agent_action_roll`` .. (names: ``landing.OBS_NAMES``)."""
    return ([f"obs_{n}" for n in OBS_NAMES] + [f"action_{n}" for n in ACTION_NAMES]
            + [f"agent_action_{n}" for n in ACTION_NAMES])  # fmt: skip

def _final_state(obs: np.ndarray | None, state: np.ndarray | None) -> dict[str, bytes]:
    """The end_episode values of an episode's final observation and state (validated)."""
    out = {}
    if obs is not None:
        o = _vector(obs, _F32, OBS_DIM, "final_obs", -1)
        if not np.isfinite(o).all():
            raise StoreError("final_obs has a non-finite value")
        out["final_obs"] = o.tobytes()
    if state is not None:
        out["final_mj_state"] = _vector(state, _F64, None, "final_mj_state", -1).tobytes()
    return out



class Store(TrainingMixin, UsersMixin, LabelsMixin, PreferencesMixin, ColumnsMixin, HumanTimeMixin):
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

    def create_run(self, *, name: str, env_id: str, config: dict[str, Any]) -> int:
        """Insert a run (status "active") and return its id."""
        with self._write("create_run") as s:
            run = Run(name=name, env_id=env_id, created_at=time.time(), config=dict(config))
            s.add(run)
            s.flush()
            return run.id

    def get_run(self, run_id: int) -> RunRow | None:
        """The run with its counts (episodes, steps, human_steps), or None."""
        with self._read() as s:
            run = s.get(Run, run_id)
            if run is None:
                return None
            c = self._counts(s, run_id)
            return _columns(RunRow, run, episodes=c.episodes, steps=c.steps, human_steps=c.human_steps)

    def list_runs(self) -> list[RunRow]:
        """Every run, oldest first, each with its counts (episodes, steps, human_steps)."""
        with self._read() as s:
            runs = s.scalars(select(Run).order_by(Run.id)).all()
            n_ep = dict(s.execute(select(Episode.run_id, func.count()).group_by(Episode.run_id)).all())
            per = select(Step.run_id, Step.controller, func.count()).group_by(Step.run_id, Step.controller)
            steps: dict[tuple[int, str], int] = {(r, c): n for r, c, n in s.execute(per)}
        out = []
        for r in runs:
            human, agent = steps.get((r.id, "human"), 0), steps.get((r.id, "agent"), 0)
            out.append(_columns(RunRow, r, episodes=n_ep.get(r.id, 0), steps=human + agent, human_steps=human))
        return out

    def set_run_status(self, *, run_id: int, status: str) -> None:
        """Set a run's status (e.g. "active", "finished")."""
        with self._write("set_run_status") as s:
            self._update_one(s, Run, run_id, status=status)

    def counts(self, run_id: int) -> RunCounts:
        """Episodes, steps and human steps of a run (index-only counts)."""
        with self._read() as s:
            return self._counts(s, run_id)

    @staticmethod
    def _counts(s: Session, run_id: int) -> RunCounts:
        episodes = s.scalar(select(func.count()).select_from(Episode).where(Episode.run_id == run_id))
        per = select(Step.controller, func.count()).where(Step.run_id == run_id).group_by(Step.controller)
        by = dict(s.execute(per).all())
        return RunCounts(episodes=episodes, steps=sum(by.values()), human_steps=by.get("human", 0))

    @staticmethod
    def _update_one(s: Session, model: type[Base], row_id: int, **values: Any) -> None:
        res = s.execute(update(model).where(model.id == row_id).values(**values))
        if res.rowcount == 0:
            raise StoreError(f"unknown {model.__tablename__} id {row_id}")

    # ------------------------------------------------------------------------- episodes

    def start_episode(
        self, *, run_id: int, index: int, mode: str, seed: int, model_hash: str, policy_version: int | None = None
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
        *,
        episode_id: int,
        outcome: str,
        success: bool | None,
        ret: float | None,
        n_steps: int,
        human_steps: int,
        interventions: int,
        stalled_steps: int = 0,
        final_obs: np.ndarray | None = None,
        final_mj_state: np.ndarray | None = None,
    ) -> None:
        """Close an episode with its summary and, when given, the observation and MuJoCo state
        after its last step (an export's N+1-th observation); an unknown or already-ended
        episode raises StoreError."""
        if outcome not in OUTCOMES:
            raise StoreError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        values = dict(
            outcome=outcome, success=None if success is None else bool(success),
            ret=None if ret is None else float(ret), n_steps=int(n_steps), human_steps=int(human_steps),
            interventions=int(interventions), stalled_steps=int(stalled_steps), ended_at=time.time(),
            **_final_state(final_obs, final_mj_state),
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

    def episodes(self, run_id: int) -> list[EpisodeWithVotes]:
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
            return [_columns(EpisodeWithVotes, e, good=int(g), bad=int(b)) for e, g, b in s.execute(q)]

    def get_episode(self, episode_id: int) -> EpisodeRow | None:
        """One episode (without its votes), or None."""
        with self._read() as s:
            ep = s.get(Episode, episode_id)
            return None if ep is None else _columns(EpisodeRow, ep)

    def set_label(self, *, episode_id: int, label: str | None) -> None:
        """Set (or clear with None) the good/bad label of an episode."""
        with self._write("set_label") as s:
            self._update_one(s, Episode, episode_id, label=label)

    # ------------------------------------------------------------------------- steps

    def add_steps(self, *, episode_id: int, steps: Sequence[StepRecord]) -> None:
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

    def steps(self, episode_id: int) -> list[StepRow]:
        """An episode's steps in order, arrays decoded (float32; mj_state float64)."""
        with self._read() as s:
            rows = s.scalars(select(Step).where(Step.episode_id == episode_id).order_by(Step.id)).all()
        return [_columns(StepRow, r, obs=_decode(r.obs, _F32), action=_decode(r.action, _F32),
                         agent_action=_decode(r.agent_action, _F32), gust=_decode(r.gust, _F32),
                         mj_state=_decode(r.mj_state, _F64)) for r in rows]  # fmt: skip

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

    def step_feed(self, run_id: int, after_id: int = 0, *, limit: int | None = None) -> StepFeed:
        """The worker's history feed: every step of a run (both controllers) with id > after_id,
        in id order, with what observation-history features need and nothing else.

        Returns:
            the columns (N = 0 when nothing is new); ``limit`` caps N (the oldest come first).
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
            return StepFeed(id=np.empty(0, np.int64), episode_id=np.empty(0, np.int64), t=np.empty(0, np.int64),
                            wall_time=np.empty(0, np.float64), human=np.empty(0, bool),
                            obs=np.empty((0, OBS_DIM), np.float32), action=np.empty((0, ACT_DIM), np.float32))
        ids, eps, ts, times, ctl, obs, act = zip(*rows, strict=True)
        return StepFeed(id=np.asarray(ids, np.int64), episode_id=np.asarray(eps, np.int64), t=np.asarray(ts, np.int64),
                        wall_time=np.asarray(times, np.float64), human=np.asarray([c == "human" for c in ctl], bool),
                        obs=_decode_many(obs, OBS_DIM), action=_decode_many(act, ACT_DIM))

    def export_steps_csv(self, run_id: int, file: TextIO) -> int:
        """Write a run's steps as CSV to a text file, streamed in chunks; return the row count."""
        cols = ["episode", "mode", "t", "wall_time", "controller", "reward", "terminated", "truncated", "handover",
                "stalled"]
        writer = csv.writer(file)
        writer.writerow(cols + step_array_columns())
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
