"""What every request passes before a route sees it, and the headers every response carries.

Why: the trainer runs on the person's own machine, by default on loopback with sign-in off, so
any web page their browser opens can send it requests: a form or ``fetch(..., {mode: "no-cors"})``
POST, a websocket (browsers apply no same-origin rule to either), or, after DNS rebinding of its
own name to 127.0.0.1, anything at all. Browsers say where a request comes from: ``Origin`` on
every websocket handshake and every request that is not GET or HEAD, ``Host`` on all. Scripts,
curl and the test client send no ``Origin``; they are not a browser being misused and pass.

The ASGI middlewares, in the order a request meets them (``create_app`` installs them):

- ``SecurityHeaders``: ``X-Content-Type-Options: nosniff``, ``Referrer-Policy: same-origin`` and
  ``X-Frame-Options: DENY`` on every response (no page of ours is ever framed), except the 3D
  view under ``/view/``, which the trainer page frames: its ``frame-ancestors`` names our own
  origins instead. HTML pages add ``page_csp``'s policy.
- ``RequestGuard``: 400 for a ``Host`` the server does not answer to (DNS rebinding), 403 for a
  cross-origin state-changing request; a websocket handshake with either is refused before it is
  accepted (close 4400 / 4403; uvicorn answers HTTP 403).
- ``BodyLimit``: 413 for a body over ``MAX_BODY_BYTES``, declared or streamed, before any route
  runs: validation reads the body before the token check, so without it anyone could make the
  server hold any amount of memory.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import ipaddress
import json
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

MAX_BODY_BYTES = 16 * 1024
"""Largest request body: the largest legitimate one is a few hundred bytes (a label, a 256-character
token, a 200-character run name even with every character JSON-escaped)."""
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
"""Methods that change nothing here: every other one must come from the page's own origin."""
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
"""The names of a loopback bind (the trainer page's 3D view uses the twin name: docs/api.md)."""
WILDCARD_BINDS = frozenset({"0.0.0.0", "::", "[::]", ""})
DEFAULT_PORTS = {"http": 80, "ws": 80, "https": 443, "wss": 443}
HEADERS = {"X-Content-Type-Options": "nosniff", "Referrer-Policy": "same-origin", "X-Frame-Options": "DENY"}
WS_REFUSED = {400: 4400, 403: 4403}  # websocket close codes of a handshake refused here


# ----------------------------------------------------------------------------- Host and Origin


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1); False for 0.0.0.0 and names."""
    host = host.strip().strip("[]")
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def split_host(value: str) -> tuple[str, int | None]:
    """``"Name:8000"`` -> ``("name", 8000)``, ``"[::1]"`` or a bare ``"::1"`` -> ``("[::1]", None)``.

    Raises ValueError for an empty name or a port that is not 1-65535."""
    value = value.strip().lower()
    if value.count(":") > 1 and not value.startswith("["):  # a bare IPv6 address (settings, never a header)
        value = f"[{value}]"
    if value.startswith("["):
        name, closed, rest = value.partition("]")
        name, sep, port = name + closed, rest[:1], rest[1:]
        ok = closed and rest[:1] in ("", ":") and name != "[]"
    else:
        name, sep, port = value.partition(":")
        ok = bool(name)
    if not ok or (sep and not (port.isdigit() and 0 < int(port) < 65536)):
        raise ValueError(f"not a host[:port]: {value!r}")
    return name, int(port) if sep else None


@dataclass(frozen=True)
class HostRule:
    """The names a ``Host`` header may carry (``allowed_hosts`` builds it from the settings)."""

    any_host: bool
    """A wildcard bind (0.0.0.0): people reach it by any LAN name, and sign-in is on there."""
    names: frozenset[str]
    """Names on the server's own port: the bound ones; the address a connection came in on
    (ASGI's ``scope["server"]``) always counts too."""
    extra: frozenset[tuple[str, int | None]]
    """``--allowed-host`` entries: ``(name, port)``, port None: any (a reverse proxy's name)."""

    def allows(self, host: str | None, server: tuple[str, int | None] | None, scheme: str = "http") -> bool:
        """Whether a request's ``Host`` header names this server (a missing port is the scheme's)."""
        if self.any_host:
            return True
        try:
            name, port = split_host(host or "")
        except ValueError:
            return False
        port = port or DEFAULT_PORTS.get(scheme, 80)
        if (name, None) in self.extra or (name, port) in self.extra:
            return True
        own_name, own_port = server if server else (None, None)
        own = bool(own_name) and name == split_host(own_name)[0]
        return (name in self.names or own) and own_port in (None, port)


def allowed_hosts(bind: str, extra: Iterable[str] = ()) -> HostRule:
    """The Host names a server bound to ``bind`` answers to: a loopback bind's three names (or the
    bound address) on its port, plus ``extra`` (``"name"``: any port, ``"name:port"``); any Host
    for a wildcard bind (the Origin check still holds). ValueError for a malformed ``extra``."""
    names = (*LOOPBACK_NAMES, bind) if is_loopback(bind) else (bind,)
    return HostRule(any_host=bind.strip().lower() in WILDCARD_BINDS,
                    names=frozenset(split_host(n)[0] for n in names if n.strip()),
                    extra=frozenset(split_host(e) for e in extra))  # fmt: skip


def same_origin(origin: str, host: str | None) -> bool:
    """Whether ``Origin`` (``scheme://host[:port]``) names the host and port the request went to.

    ``Origin: null`` (sandboxed frames, files, some redirects) never matches. A missing port is the
    origin scheme's default on both sides: behind a TLS proxy uvicorn sees http, the browser https.
    """
    scheme, sep, rest = origin.strip().lower().partition("://")
    if not sep or scheme not in ("http", "https") or "/" in rest:
        return False
    try:
        (o_name, o_port), (h_name, h_port) = split_host(rest), split_host(host or "")
    except ValueError:
        return False
    default = DEFAULT_PORTS[scheme]
    return (o_name, o_port or default) == (h_name, h_port or default)


def refusal(scope: Scope, rule: HostRule) -> tuple[int, str] | None:
    """``(status, reason)`` for a request or handshake to refuse, or None to let it through."""
    headers = Headers(scope=scope)
    host = headers.get("host")
    if not rule.allows(host, scope.get("server"), scope.get("scheme", "http")):
        return 400, (f"this server does not answer to Host {host!r}; serve with --allowed-host NAME "
                     "to add a name (see docs/api.md)")  # fmt: skip
    origin = headers.get("origin")
    if origin is None or (scope["type"] == "http" and scope["method"] in SAFE_METHODS):
        return None
    if not same_origin(origin, host):
        return 403, f"cross-origin request refused (Origin {origin[:100]!r} is not this server)"
    return None


class RequestGuard:
    """Refuses a foreign ``Host`` (400) and a cross-origin state-changing request or websocket (403)."""

    def __init__(self, app: ASGIApp, hosts: HostRule):
        self.app, self.hosts = app, hosts

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        refused = refusal(scope, self.hosts) if scope["type"] in ("http", "websocket") else None
        if refused is None:
            return await self.app(scope, receive, send)
        status, reason = refused
        if scope["type"] == "websocket":
            await receive()  # websocket.connect
            await send({"type": "websocket.close", "code": WS_REFUSED[status], "reason": reason[:120]})
        else:
            await send_json(send, status, reason)


# ----------------------------------------------------------------------------- the body


class BodyTooLarge(Exception):
    """More than the limit came (or was announced): answered with 413 before the app runs."""


async def read_body(receive: Receive, max_bytes: int) -> list[Message]:
    """The request's messages, up to the end of the body or a disconnect; raises ``BodyTooLarge``
    as soon as more than ``max_bytes`` have come (the rest is never read)."""
    messages, size = [], 0
    while True:
        message = await receive()
        messages.append(message)
        if message["type"] != "http.request":
            return messages
        size += len(message.get("body", b""))
        if size > max_bytes:
            raise BodyTooLarge
        if not message.get("more_body", False):
            return messages


def declared_length(scope: Scope) -> int | None:
    """The ``Content-Length`` header's value; None when absent (chunked) or not a number."""
    value = Headers(scope=scope).get("content-length", "")
    return int(value) if value.isdigit() else None


class BodyLimit:
    """413 for a request body over ``max_bytes``; the app then never runs. A body within it is read
    first (it is small) and handed on whole, so no route can stream more than the limit.

    Not FastAPI's ``max_body_size``: that one acts when a route reads its body, so a route that
    takes none (``POST /api/sim/pause``) would run before its answer was replaced by the 413.
    """

    def __init__(self, app: ASGIApp, max_bytes: int = MAX_BODY_BYTES):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = declared_length(scope)
        try:
            if declared is not None and declared > self.max_bytes:
                raise BodyTooLarge
            messages = await read_body(receive, self.max_bytes)
        except BodyTooLarge:
            return await send_json(send, 413, f"request body larger than {self.max_bytes} bytes",
                                   {"Connection": "close"})  # fmt: skip
        body = b"".join(m.get("body", b"") for m in messages if m["type"] == "http.request")
        pending = [{"type": "http.request", "body": body, "more_body": False},
                   *(m for m in messages if m["type"] != "http.request")]  # fmt: skip

        async def replay() -> Message:
            return pending.pop(0) if pending else await receive()

        await self.app(scope, replay, send)


async def send_json(send: Send, status: int, detail: str, headers: dict[str, str] | None = None) -> None:
    """A ``{"detail": ...}`` reply, FastAPI's error shape, from a middleware (before any route)."""
    body = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


# ----------------------------------------------------------------------------- response headers


class SecurityHeaders:
    """Adds ``HEADERS`` to every HTTP response that does not set them itself."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                csp = headers.get("content-security-policy", "")
                framed = "frame-ancestors" in csp and "frame-ancestors 'none'" not in csp  # the 3D view
                for name, value in HEADERS.items():
                    if not (framed and name == "X-Frame-Options"):  # its CSP says who may frame it
                        headers.setdefault(name, value)
            await send(message)

        await self.app(scope, receive, send_with_headers)


_INLINE_SCRIPT = re.compile(r"<script\b(?![^>]*\bsrc\s*=)[^>]*>(.*?)</script>", re.S | re.I)


def inline_script_hashes(html: str) -> list[str]:
    """CSP sources (``'sha256-...'``) of the page's inline scripts (the label page's import map,
    the sign-in form's script): exactly these may run, nothing injected."""
    return [f"'sha256-{base64.b64encode(hashlib.sha256(m.encode()).digest()).decode()}'"
            for m in _INLINE_SCRIPT.findall(html)]  # fmt: skip


def loopback_twins(scheme: str, host: str | None) -> list[str]:
    """The origin of a request to a loopback name under the other loopback names, same port
    (the trainer page frames the 3D view under the twin name: docs/api.md "The 3D view"); [] for
    any other name. Not ``[::1]``: a CSP source cannot name an IPv6 address (Chromium ignores it)."""
    try:
        name, port = split_host(host or "")
    except ValueError:
        return []
    if not is_loopback(name) or scheme not in DEFAULT_PORTS:
        return []
    scheme = "https" if scheme in ("https", "wss") else "http"
    port = port or DEFAULT_PORTS[scheme]
    return [f"{scheme}://{n}:{port}" for n in LOOPBACK_NAMES if n != name and not n.startswith("[")]


def page_csp(html: str, view_frames: list[str] | None) -> str:
    """The Content-Security-Policy of one of our HTML pages.

    Scripts: ``/static`` and the page's own inline scripts by hash. Styles may be inline (the pages
    have style attributes; a style cannot run code). ``connect-src 'self'`` covers the page's own
    websocket. Frames: only the 3D view, ``/view/`` on this server (``'self'``) or under the
    loopback twin name (``view_frames``: ``loopback_twins``); None: the server has no view, no
    frames. Nobody may frame the page.
    """
    frames = " ".join(["'self'", *view_frames]) if view_frames is not None else "'none'"
    return "; ".join([
        "default-src 'self'", "script-src " + " ".join(["'self'", *inline_script_hashes(html)]),
        "style-src 'self' 'unsafe-inline'", "img-src 'self' data: blob:", "connect-src 'self'",
        "worker-src 'self'", f"frame-src {frames}", "object-src 'none'", "base-uri 'none'",
        "form-action 'self'", "frame-ancestors 'none'",
    ])  # fmt: skip


@functools.lru_cache(maxsize=32)
def _page_text(path: str, mtime_ns: int) -> str:
    return Path(path).read_text(encoding="utf-8")


def page_headers(file: Path, view_frames: list[str] | None) -> dict[str, str]:
    """The headers of an HTML page served from ``file`` (re-read only when the file changes)."""
    html = _page_text(str(file), file.stat().st_mtime_ns)
    return {"Content-Security-Policy": page_csp(html, view_frames)}
