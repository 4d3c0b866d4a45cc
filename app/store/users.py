"""Users who may sign in and their tokens (kept as SHA-256 only): ``UsersMixin`` of ``Store``."""

from __future__ import annotations

import hashlib
import logging
import re
import secrets
import time
from sqlalchemy import select, update
from sqlalchemy.exc import SQLAlchemyError


from app.store.codec import StoreError
from app.store.models import Token, User
from app.store.rows import TokenRow, TokenUser, UserRow, _columns

log = logging.getLogger("col.store")

ROLES = ("trainer", "labeler", "viewer")
TOKEN_BYTES = 32
TOKEN_PREFIX_CHARS = 6
LAST_USED_EVERY_S = 60.0  # user_for_token writes last_used_at at most this often per token
_USER_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}")


def hash_token(token: str) -> str:
    """SHA-256 hex of a token: tokens are 32 random bytes, so a fast hash is enough (no salt)."""
    return hashlib.sha256(token.encode()).hexdigest()



def _new_token() -> tuple[str, str]:
    """A fresh token (43 URL-safe characters) and its hash. It never starts with "-": its prefix
    is typed on command lines (``col users revoke-token PREFIX``), where argparse would read a
    leading "-" as an option."""
    token = secrets.token_urlsafe(TOKEN_BYTES)
    while token.startswith("-"):
        token = secrets.token_urlsafe(TOKEN_BYTES)
    return token, hash_token(token)



class UsersMixin:
    """``Store``'s users and tokens (its ``_write`` / ``_read`` sessions)."""

    def create_user(self, *, name: str, role: str) -> tuple[int, str]:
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

    def add_token(self, *, user_id: int) -> str:
        """Issue another token to an active user and return it (shown once)."""
        token, digest = _new_token()
        with self._write("add_token") as s:
            user = s.get(User, user_id)
            if user is None or user.revoked_at is not None:
                raise StoreError(f"user {user_id} is {'unknown' if user is None else 'revoked'}")
            s.add(Token(user_id=user_id, token_hash=digest, prefix=token[:TOKEN_PREFIX_CHARS], created_at=time.time()))
        return token

    def revoke_token(self, *, prefix_or_id: str | int) -> int:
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

    def revoke_user(self, *, name: str) -> int:
        """Revoke a user and every token of theirs; return how many tokens were still active."""
        now = time.time()
        with self._write("revoke_user") as s:
            user_id = s.scalar(select(User.id).where(User.name == name))
            if user_id is None:
                raise StoreError(f"no user named {name!r}")
            s.execute(update(User).where(User.id == user_id, User.revoked_at.is_(None)).values(revoked_at=now))
            q = update(Token).where(Token.user_id == user_id, Token.revoked_at.is_(None)).values(revoked_at=now)
            return s.execute(q).rowcount

    def users(self) -> list[UserRow]:
        """Every user, oldest first, with their tokens' id, prefix and times (never a hash)."""
        with self._read() as s:
            users = s.scalars(select(User).order_by(User.id)).all()
            q = select(Token.id, Token.user_id, Token.prefix, Token.created_at, Token.revoked_at, Token.last_used_at)
            tokens = s.execute(q.order_by(Token.id)).all()
        mine: dict[int, list[TokenRow]] = {}
        for t in tokens:
            mine.setdefault(t.user_id, []).append(_columns(TokenRow, t))
        return [_columns(UserRow, u, tokens=tuple(mine.get(u.id, ()))) for u in users]

    def user_for_token(self, token: str) -> TokenUser | None:
        """The active user a token signs in; None if unknown or revoked.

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
        return TokenUser(user_id=row.user_id, name=row.name, role=row.role, token_id=row.id)

    def _note_token_use(self, token_id: int, now: float) -> None:
        stale = (Token.last_used_at.is_(None)) | (Token.last_used_at < now - LAST_USED_EVERY_S)
        try:
            with self._writer.begin() as s:
                s.execute(update(Token).where(Token.id == token_id, stale).values(last_used_at=now))
        except SQLAlchemyError:  # bookkeeping only: a busy database must not refuse a sign-in
            log.debug("could not note the use of token %d", token_id, exc_info=True)
