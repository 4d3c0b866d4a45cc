"""Preference labels: answers to "A or B?" between two clips of ended episodes, with idempotency
keys (``PreferencesMixin`` of ``Store``; the table of migration 0007)."""

from __future__ import annotations

import operator
import time
import uuid
from typing import Any

from sqlalchemy import and_, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, aliased

from col_core import vocab

from app.store.codec import StoreError
from app.store.models import Episode, PreferenceLabel, User
from app.store.rows import PreferenceRow, PreferenceWithUser, _columns

PREFERENCES = vocab.values(vocab.Preference)
CLIP_KEYS = ("episode_a", "a_start", "a_end", "episode_b", "b_start", "b_end")


class PreferencesMixin:
    """``Store``'s preference labels (its ``_writer`` / ``_read`` sessions)."""

    def add_preference(self, *, episode_a: int, a_start: int, a_end: int, episode_b: int, b_start: int, b_end: int,
                       answer: str, user_id: int | None = None, client_id: str | None = None) -> tuple[int, bool]:
        """Store an answer between clip A (steps ``a_start..a_end`` of ``episode_a``, inclusive) and
        clip B; return (id, created).

        Both episodes must have ended and the ranges lie within their steps. Idempotent on
        (user_id, client_id) like ``add_label``: a retry returns the first row's id and
        ``created=False``; the same key with other clips or another answer is refused.
        """
        row = _preference_row(episode_a, a_start, a_end, episode_b, b_start, b_end, answer, user_id, client_id)
        existing = self.preference_by_key(user_id, row["client_id"])
        if existing is not None:
            return _same_preference(existing, row), False
        try:
            with self._writer.begin() as s:
                found = s.scalars(select(PreferenceLabel).where(_key(user_id, row["client_id"]))).first()
                if found is not None:  # inserted since the read above
                    return _same_preference(_columns(PreferenceRow, found), row), False
                for ep, lo, hi in ((row["episode_a"], row["a_start"], row["a_end"]),
                                   (row["episode_b"], row["b_start"], row["b_end"])):
                    _check_clip(s, ep, lo, hi)
                new = PreferenceLabel(**row, created_at=time.time())
                s.add(new)
                s.flush()
                return new.id, True
        except IntegrityError as e:  # a concurrent insert of the same key won the race (or a bad user_id)
            existing = self.preference_by_key(user_id, row["client_id"])
            if existing is None:
                raise StoreError(f"add_preference: {e.orig}") from e
            return _same_preference(existing, row), False

    def preference_by_key(self, user_id: int | None, client_id: str) -> PreferenceRow | None:
        """The answer this user stored under ``client_id``, or None."""
        with self._read() as s:
            found = s.scalars(select(PreferenceLabel).where(_key(user_id, client_id))).first()
            return None if found is None else _columns(PreferenceRow, found)

    def preferences(self, run_id: int | None = None, user_id: int | None = None, *,
                    any_user: bool = True, limit: int | None = None) -> list[PreferenceWithUser]:
        """Stored answers in the order they were stored (each with the user's name, None: local);
        ``run_id``: those whose clip A is of that run's episodes; ``any_user`` False: only
        ``user_id``'s; ``limit``: the newest that many."""
        ep = aliased(Episode)
        q = (select(PreferenceLabel, User.name).join(ep, PreferenceLabel.episode_a == ep.id)
             .outerjoin(User, PreferenceLabel.user_id == User.id).order_by(PreferenceLabel.id.desc()))
        if run_id is not None:
            q = q.where(ep.run_id == run_id)
        if not any_user:
            q = q.where(_user(user_id))
        if limit is not None:
            q = q.limit(max(0, int(limit)))
        with self._read() as s:
            rows = [_columns(PreferenceWithUser, p, user=name) for p, name in s.execute(q)]
        return rows[::-1]

    def newest_recorded_run(self) -> int | None:
        """The run of the newest ended episode with steps (the one "A or B?" asks about by default)."""
        q = (select(Episode.run_id).where(Episode.ended_at.is_not(None), Episode.n_steps > 0)
             .order_by(Episode.id.desc()).limit(1))
        with self._read() as s:
            return s.scalar(q)

    def preferences_for_run(self, run_id: int) -> list[PreferenceWithUser]:
        """Every answer of a run (clip A of its episodes), oldest first: the worker's poll."""
        return self.preferences(run_id)


def _user(user_id: int | None):
    return PreferenceLabel.user_id.is_(None) if user_id is None else PreferenceLabel.user_id == user_id


def _key(user_id: int | None, client_id: str):
    return and_(_user(user_id), PreferenceLabel.client_id == client_id)


def answered_clips(rows: list[PreferenceRow]) -> set[frozenset]:
    """The unordered pairs of clips of stored answers (a queue offers a pair once per user)."""
    out = set()
    for r in rows:
        a, b = (r.episode_a, r.a_start, r.a_end), (r.episode_b, r.b_start, r.b_end)
        out.add(frozenset((a, b)))
    return out


def _check_clip(s: Session, episode_id: int, lo: int, hi: int) -> None:
    ep = s.execute(select(Episode.ended_at, Episode.n_steps).where(Episode.id == episode_id)).one_or_none()
    if ep is None:
        raise StoreError(f"add_preference: episode {episode_id} is unknown")
    if ep.ended_at is None:
        raise StoreError(f"add_preference: episode {episode_id} is still being flown")
    if hi >= ep.n_steps:
        raise StoreError(f"add_preference: steps {lo}..{hi} are not within episode {episode_id}'s {ep.n_steps} steps")


def _preference_row(episode_a, a_start, a_end, episode_b, b_start, b_end, answer, user_id, client_id) -> dict:
    """Validate add_preference's arguments (not yet the ranges against the episodes) into a row."""
    if answer not in PREFERENCES:
        raise StoreError(f"answer must be one of {PREFERENCES}, got {answer!r}")
    try:
        ints = [operator.index(v) for v in (episode_a, a_start, a_end, episode_b, b_start, b_end)]
    except TypeError:
        raise StoreError("episodes and step ranges must be integers") from None
    row = dict(zip(CLIP_KEYS, ints))
    for lo, hi in ((row["a_start"], row["a_end"]), (row["b_start"], row["b_end"])):
        if not 0 <= lo <= hi:
            raise StoreError(f"need 0 <= start <= end, got {lo}..{hi}")
    if (row["episode_a"], row["a_start"], row["a_end"]) == (row["episode_b"], row["b_start"], row["b_end"]):
        raise StoreError("clips A and B are the same clip")
    client_id = uuid.uuid4().hex if client_id is None else client_id
    if not isinstance(client_id, str) or not 0 < len(client_id) <= 128:
        raise StoreError("client_id must be a string of 1-128 characters")
    return row | {"answer": answer, "user_id": user_id, "client_id": client_id}


def _same_preference(existing: PreferenceRow, row: dict[str, Any]) -> int:
    """The id of a stored answer a retry names again; another answer under its key is refused."""
    keys = (*CLIP_KEYS, "answer")
    if any(getattr(existing, k) != row[k] for k in keys):
        raise StoreError(f"client_id {row['client_id']!r} already names preference {existing.id} "
                         f"({', '.join(f'{k}={getattr(existing, k)}' for k in keys)})")  # fmt: skip
    return existing.id


__all__ = ["PREFERENCES", "PreferencesMixin", "answered_clips"]
