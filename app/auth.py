"""Who may do what: roles, sign-in tokens, and the checks every route and the websocket make.

Roles are ranked ``trainer > labeler > viewer``: a viewer reads (pages, ``GET /api/*``, the CSV
export), a labeler also labels, a trainer also flies (``/ws/control``) and commands the sim
(``POST /api/sim/*``). ``Settings.auth`` is ``"off"`` (one local person, who is the trainer; only on
a loopback host) or ``"on"``: then every request names a token, as ``Authorization: Bearer <token>``
or in the ``col_token`` cookie that ``POST /api/auth/login`` sets (HttpOnly, SameSite=Strict), and
the websocket may also pass ``?token=``. Tokens live in the store as SHA-256 only
(``Store.user_for_token``); nothing here logs one, and uvicorn's log lines have ``token=`` query
values redacted (``install_log_redaction``). Unknown or revoked tokens count as failed sign-ins:
after ``FAILED_LIMIT`` in ``FAILED_WINDOW_S`` from one client address, its further *failures* get
429; a valid token always passes (else anyone could lock the trainer out with a few bad requests,
and tokens are 256 random bits: the limit curbs noise, it is not what stops guessing). A revoked
token stops working at once on HTTP, and its open websockets are closed within
``REVALIDATE_S`` (``close_when_revoked``).

Routes use ``require(role)`` as a dependency (``Annotated[Principal, require("labeler")]`` to get
the user, or ``dependencies=[require("trainer")]``); pages use ``page_user`` and ``page_response``;
a websocket handler calls ``await websocket_user(ws, role)`` before ``accept``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Request, Response, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, Field

from app import openapi, security
from app.security import is_loopback

if TYPE_CHECKING:
    from app.store.rows import TokenUser

log = logging.getLogger("col.auth")

ROLES = ("viewer", "labeler", "trainer")  # ascending: each role can do what the ones before it can
RANK = {role: i for i, role in enumerate(ROLES)}
MODES = ("off", "on")
COOKIE = "col_token"
COOKIE_MAX_AGE_S = 30 * 24 * 3600
FAILED_LIMIT = 10  # failed sign-ins per client address ...
FAILED_WINDOW_S = 60.0  # ... in this sliding window, then 429
MAX_TRACKED_CLIENTS = 10_000
WS_CLOSE = {401: 4401, 403: 4403, 429: 4429}  # websocket close codes of a refused handshake
REVALIDATE_S = 0.5  # an open websocket re-checks its token this often (revoked: closed with 4401)
LOGIN_PAGE = Path(__file__).resolve().parent.parent / "frontend_assets" / "login.html"

_BEARER = HTTPBearer(auto_error=False, scheme_name="bearer", description="A token from `col users add`.")
_COOKIE = APIKeyCookie(name=COOKIE, auto_error=False, scheme_name="cookie",
                       description="Set by POST /api/auth/login.")  # fmt: skip


def resolve_mode(auth: str, host: str) -> str:
    """``"auto"`` -> on unless ``host`` is loopback; refuse ``"off"`` on any other host."""
    if auth == "auto":
        return "off" if is_loopback(host) else "on"
    if auth not in MODES:
        raise ValueError(f"auth must be 'on', 'off' or 'auto', got {auth!r}")
    if auth == "off" and not is_loopback(host):
        raise ValueError(f"auth off is only allowed on a loopback host (127.0.0.1, localhost, ::1), not "
                         f"{host!r}: anyone who reaches the server could fly the drone and read the store. "
                         "Serve with auth on and create users with `col users add NAME --role ROLE`.")  # fmt: skip
    return auth


@dataclass(frozen=True)
class Principal:
    """The signed-in person of a request; ``user_id`` None is the local trainer (auth off)."""

    user_id: int | None
    name: str
    role: str
    token_id: int | None = None

    def can(self, role: str) -> bool:
        return RANK[self.role] >= RANK[role]


LOCAL_TRAINER = Principal(None, "local", "trainer")


class FailureLimiter:
    """Failed sign-ins per client address in a sliding window (thread-safe)."""

    def __init__(self, limit: int = FAILED_LIMIT, window_s: float = FAILED_WINDOW_S,
                 max_clients: int = MAX_TRACKED_CLIENTS):  # fmt: skip
        if limit < 1 or window_s <= 0:
            raise ValueError("limit >= 1 and window_s > 0 required")
        self.limit, self.window_s, self.max_clients = limit, window_s, max_clients
        self._fails: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def retry_after(self, client: str, now: float | None = None) -> float:
        """Seconds until ``client`` may try again; 0 when it may now."""
        now = time.monotonic() if now is None else now
        with self._lock:
            q = self._prune(client, now)
            return 0.0 if q is None or len(q) < self.limit else q[0] + self.window_s - now

    def fail(self, client: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            q = self._prune(client, now)
            if q is None:
                if len(self._fails) >= self.max_clients:  # forget the client whose last failure is oldest
                    del self._fails[min(self._fails, key=lambda c: self._fails[c][-1])]
                q = self._fails[client] = deque()
            q.append(now)

    def _prune(self, client: str, now: float) -> deque[float] | None:
        q = self._fails.get(client)
        while q and q[0] <= now - self.window_s:
            q.popleft()
        if q is not None and not q:
            del self._fails[client]
            return None
        return q


class Authenticator:
    """The auth mode and the token check, shared by every route of one app (``app.state.auth``).

    Args:
        mode: "off" (everyone is ``LOCAL_TRAINER``) or "on".
        lookup: token -> ``Store.user_for_token``'s ``TokenUser``, or None for an unknown or revoked token.
    """

    def __init__(self, mode: str, lookup: Callable[[str], TokenUser | None],
                 limiter: FailureLimiter | None = None):  # fmt: skip
        if mode not in MODES:
            raise ValueError(f"auth mode must be one of {MODES}, got {mode!r}")
        self.mode, self.lookup = mode, lookup
        self.limiter = limiter or FailureLimiter()

    def identify(self, token: str | None, client: str) -> Principal | None:
        """The token's user; None without a token. Raises 401 (bad token) or 429 (a bad token from
        an address over its failure limit: a good one passes whatever others sent from there)."""
        if self.mode == "off":
            return LOCAL_TRAINER
        if not token:
            return None
        user = self.lookup(token)
        if user is not None:
            return Principal(user.user_id, user.name, user.role, user.token_id)
        wait = self.limiter.retry_after(client)
        if wait > 0:  # neither counted nor logged: a flood of bad tokens adds no lines and no memory
            raise HTTPException(429, "too many failed sign-ins from this address; try again later",
                                headers={"Retry-After": str(math.ceil(wait))})  # fmt: skip
        self.limiter.fail(client)
        log.info("refused an unknown or revoked token from %s", client)
        raise HTTPException(401, "unknown or revoked token", headers={"WWW-Authenticate": "Bearer"})

    def check(self, token: str | None, client: str, role: str) -> Principal:
        """The token's user if their role reaches ``role``; else 401 (no or bad token) or 403."""
        user = self.identify(token, client)
        if user is None:
            raise HTTPException(401, "sign in: send Authorization: Bearer <token> or sign in on the page",
                                headers={"WWW-Authenticate": "Bearer"})  # fmt: skip
        if not user.can(role):
            raise HTTPException(403, f"this needs the {role} role; {user.name} is a {user.role}")
        return user


def client_address(conn: Request | WebSocket) -> str:
    """The peer's address (behind a reverse proxy: the proxy's, unless uvicorn trusts its headers)."""
    return conn.client.host if conn.client else "unknown"


def _authenticator(conn: Request | WebSocket) -> Authenticator:
    return conn.app.state.auth


def _token(bearer: HTTPAuthorizationCredentials | None, cookie: str | None) -> str | None:
    return bearer.credentials if bearer is not None else cookie


def require(role: str) -> Any:
    """A dependency that lets the request through for ``role`` or above and returns its Principal."""
    if role not in RANK:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")

    def dependency(request: Request, bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_BEARER)],
                   cookie: Annotated[str | None, Depends(_COOKIE)]) -> Principal:  # fmt: skip
        return _authenticator(request).check(_token(bearer, cookie), client_address(request), role)

    dependency.__name__ = f"require_{role}"
    return Depends(dependency)


Viewer = Annotated[Principal, require("viewer")]
Labeler = Annotated[Principal, require("labeler")]
Trainer = Annotated[Principal, require("trainer")]


# ----------------------------------------------------------------------------- pages


def page_user(role: str = "viewer") -> Any:
    """A dependency for HTML pages: the Principal, or None when the sign-in page should be served."""
    if role not in RANK:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")

    def dependency(request: Request, bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_BEARER)],
                   cookie: Annotated[str | None, Depends(_COOKIE)]) -> Principal | None:  # fmt: skip
        try:
            return _authenticator(request).check(_token(bearer, cookie), client_address(request), role)
        except HTTPException as exc:
            if exc.status_code == 429:
                raise
            request.state.signin_status = exc.status_code
            request.state.bad_cookie = exc.status_code == 401 and cookie is not None
            return None

    dependency.__name__ = f"page_{role}"
    return Depends(dependency)


PageViewer = Annotated[Principal | None, page_user("viewer")]


def page_response(request: Request, user: Principal | None, file: Path) -> Response:
    """``file`` for a signed-in user; otherwise the sign-in form, with status 401 (or 403: wrong role).
    Either with its Content-Security-Policy (``security.page_csp``)."""
    viewer = getattr(getattr(request.app.state, "col", None), "viewer", None)
    frames = security.loopback_twins(request.url.scheme, request.headers.get("host")) if viewer else None
    if user is not None:
        return FileResponse(file, headers=security.page_headers(file, frames))
    resp = FileResponse(LOGIN_PAGE, status_code=getattr(request.state, "signin_status", 401),
                        headers={"Cache-Control": "no-store", **security.page_headers(LOGIN_PAGE, frames)})
    if getattr(request.state, "bad_cookie", False):
        resp.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict")
    return resp


# ----------------------------------------------------------------------------- the websocket


async def websocket_user(ws: WebSocket, role: str) -> Principal | None:
    """Check a websocket before ``accept``: its Principal, or None after refusing it.

    The token comes from ``Authorization: Bearer``, else ``?token=``, else the cookie. A refused
    handshake is closed before it is accepted, with code 4401 (no or bad token), 4403 (role) or
    4429 (too many failures); uvicorn answers such a handshake with HTTP 403.
    """
    auth = _authenticator(ws)
    if auth.mode == "off":
        return LOCAL_TRAINER
    try:
        return await run_in_threadpool(auth.check, _websocket_token(ws), client_address(ws), role)
    except HTTPException as exc:
        await ws.close(code=WS_CLOSE.get(exc.status_code, 4403), reason=str(exc.detail)[:120])
        return None


def _websocket_token(ws: WebSocket) -> str | None:
    header = ws.headers.get("authorization", "")
    bearer = header[7:].strip() if header[:7].lower() == "bearer " else None
    return bearer or ws.query_params.get("token") or ws.cookies.get(COOKIE)


async def close_when_revoked(ws: WebSocket, every_s: float = REVALIDATE_S) -> None:
    """Run beside an accepted websocket: close it with 4401 once its token no longer signs in.

    A revoke comes from ``col users revoke`` in another process, so only the store knows: the
    token is looked up again every ``every_s`` (one indexed select). A store that cannot answer
    leaves the connection open (the next look-up decides), as it would not refuse a request.
    """
    auth = _authenticator(ws)
    if auth.mode == "off":
        return
    token = _websocket_token(ws)
    while True:
        await asyncio.sleep(every_s)
        try:
            user = await run_in_threadpool(auth.lookup, token)
        except Exception:
            log.warning("could not re-check a websocket's token", exc_info=True)
            continue
        if user is None:
            log.info("closing the websocket of a revoked token from %s", client_address(ws))
            with contextlib.suppress(RuntimeError):  # closed meanwhile by its handler
                await ws.close(code=WS_CLOSE[401], reason="the token was revoked")
            return


# ----------------------------------------------------------------------------- sign-in routes


class LoginBody(BaseModel):
    token: str = Field(min_length=1, max_length=256)


class Me(BaseModel):
    name: str
    role: str
    auth: str


router = APIRouter(prefix="/api/auth", tags=["auth"])


@router.post("/login", summary="Sign in with a token: sets the HttpOnly col_token cookie",
             responses=openapi.answers(401, 429, description_401="an unknown or revoked token"))
def login(body: LoginBody, request: Request, response: Response) -> Me:
    auth = _authenticator(request)
    user = auth.identify(body.token, client_address(request))  # 401 / 429 for a bad token
    if auth.mode == "on":
        response.set_cookie(COOKIE, body.token, max_age=COOKIE_MAX_AGE_S, path="/", httponly=True,
                            samesite="strict", secure=request.url.scheme == "https")  # fmt: skip
    return Me(name=user.name, role=user.role, auth=auth.mode)


@router.post("/logout", summary="Forget the sign-in cookie (the token itself stays valid)")
def logout(response: Response) -> dict[str, bool]:
    response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict")
    return {"ok": True}


@router.get("/me", summary="Who is signed in, and whether auth is on")
def me(user: Viewer, request: Request) -> Me:
    return Me(name=user.name, role=user.role, auth=_authenticator(request).mode)


# ----------------------------------------------------------------------------- logs


_TOKEN_IN_QUERY = re.compile(r"(?i)(token=)[^&\s\"']+")


class RedactTokens(logging.Filter):
    """Replace ``token=<value>`` in a record's message and string arguments by ``token=[redacted]``."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = _TOKEN_IN_QUERY.sub(r"\1[redacted]", record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(_TOKEN_IN_QUERY.sub(r"\1[redacted]", a) if isinstance(a, str) else a
                                for a in record.args)  # fmt: skip
        return True


def install_log_redaction() -> None:
    """Filter uvicorn's loggers (its websocket lines and access log print paths with their query)."""
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in logger.filters):
            logger.addFilter(RedactTokens())
