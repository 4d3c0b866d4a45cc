"""Good / bad labels of recorded steps (live presses, replay labels, simulated ones), with
idempotency keys, and the labeling queue: ``LabelsMixin`` of ``Store``."""

from __future__ import annotations

import math
import operator
import time
import uuid
from typing import Any

from sqlalchemy import Double, and_, case, cast, exists, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from col_core import vocab

from app.store.codec import StoreError
from app.store.models import Episode, Label, Step, User
from app.store.rows import Agreement, EpisodeWithVotes, LabelRow, LabelWithUser, _columns

LABELS = vocab.values(vocab.Label)
LABEL_SOURCES = vocab.values(vocab.LabelSource)
LIVE_SLACK_STEPS = 64  # an open episode's label may reach this far past its committed steps (~6 s)


class LabelsMixin:
    """``Store``'s labels (its ``_write`` / ``_read`` sessions)."""

    def add_label(
        self,
        *,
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
        existing = self.label_by_key(user_id, row["client_id"])
        if existing is not None:
            return _same_label(existing, row), False
        try:
            with self._writer.begin() as s:
                found = s.scalars(select(Label).where(_label_key(user_id, row["client_id"]))).first()
                if found is not None:  # inserted since the read above
                    return _same_label(_columns(LabelRow, found), row), False
                self._check_label_range(s, row)
                new = Label(**row, created_at=time.time())
                s.add(new)
                s.flush()
                return new.id, True
        except IntegrityError as e:  # a concurrent insert of the same key won the race (or a bad user_id)
            existing = self.label_by_key(user_id, row["client_id"])
            if existing is None:
                raise StoreError(f"add_label: {e.orig}") from e
            return _same_label(existing, row), False

    def label_by_key(self, user_id: int | None, client_id: str) -> LabelRow | None:
        """The label this user stored under ``client_id``, or None."""
        with self._read() as s:
            found = s.scalars(select(Label).where(_label_key(user_id, client_id))).first()
            return None if found is None else _columns(LabelRow, found)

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

    def labels(self, episode_id: int) -> list[LabelWithUser]:
        """An episode's labels in the order they were stored, each with the user's name (None: local)."""
        return self._labels(Label.episode_id == episode_id)

    def labels_for_run(self, run_id: int) -> list[LabelWithUser]:
        """Every label of a run's episodes in the order they were stored."""
        return self._labels(Episode.run_id == run_id)

    def _labels(self, where) -> list[LabelWithUser]:
        q = (
            select(Label, User.name)
            .join(Episode, Label.episode_id == Episode.id)
            .outerjoin(User, Label.user_id == User.id)
            .where(where)
            .order_by(Label.id)
        )
        with self._read() as s:
            return [_columns(LabelWithUser, lab, user=name) for lab, name in s.execute(q)]

    def label_queue(self, run_id: int | None = None, user_id: int | None = None,
                    limit: int = 20) -> list[EpisodeWithVotes]:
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
            return [_columns(EpisodeWithVotes, ep, good=int(g), bad=int(b)) for ep, g, b in s.execute(q)]

    def agreement(self, episode_id: int) -> Agreement:
        """Votes on an episode: good, bad and the majority's share (None without votes).

        Each label row is one vote (a person may label several ranges of one episode).
        """
        with self._read() as s:
            row = s.execute(_votes().where(Label.episode_id == episode_id)).one_or_none()
        good, bad = (0, 0) if row is None else (int(row.good), int(row.bad))
        return Agreement(good=good, bad=bad, agreement=max(good, bad) / (good + bad) if good + bad else None)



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


def _same_label(existing: LabelRow, row: dict[str, Any]) -> int:
    """The id of a stored label that a retry names again; another label under its key is refused."""
    keys = ("episode_id", "label", "t_start", "t_end")
    if any(getattr(existing, k) != row[k] for k in keys):
        raise StoreError(f"client_id {row['client_id']!r} already names label {existing.id} "
                         f"({', '.join(f'{k}={getattr(existing, k)}' for k in keys)})")  # fmt: skip
    return existing.id
