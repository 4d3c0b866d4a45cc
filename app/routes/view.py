"""The 3D view through the app: ``/view/`` proxies viser's client (HTTP) and its websocket.

viser serves its client and its websocket on one port (``viewer.VIEW_HOST``, loopback only). The
browser reaches it here instead, so the view has the app's sign-in (viewer role: cookie, Bearer or
``?token=``), its Host and Origin checks (``security.RequestGuard`` sees these routes like any
other), and its TLS: over https the iframe is https and the view's websocket ``wss:``, no mixed
content. viser's client connects to its page's own URL with ``ws``/``wss`` and without the query
(``/view/`` -> ``/view``), so a sub-path needs nothing from it.

Bounded: files stream through in chunks (never held whole); a browser frame is at most the
server's ``ws_max_size`` (uvicorn closes a larger one with 1009), a frame from viser at most
``MAX_VIEW_FRAME``; each direction waits for the other side to take a frame before reading the
next (the websockets client's queue holds at most ``QUEUE_FRAMES`` from viser).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import time
from collections import deque

import httpx
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import RedirectResponse, StreamingResponse
from websockets.asyncio.client import ClientConnection, connect

from app import auth, security
from app.openapi import answers
from app.routes.deps import VIEWER, ServicesDep
from app.services import Services

log = logging.getLogger("col.view")
router = APIRouter(tags=["view"])

PATH = "/view/"
"""Where the 3D view lives on the app (``/api/config``'s ``view_path``)."""
MAX_VIEW_FRAME = 16 * 1024 * 1024
"""Largest websocket frame taken from viser (a scene update with the trail is a few KiB)."""
QUEUE_FRAMES = 16
UPSTREAM_TIMEOUT_S = 10.0
PASSED_HEADERS = ("content-type", "content-length", "content-encoding", "last-modified", "etag")
SAFE_PATH = re.compile(r"[A-Za-z0-9._\-/]*")
CLOSE_NO_VIEW = 4404  # the server runs without its viewer
CLOSE_UPSTREAM = 1011  # viser did not answer or broke off


def _viser(s: Services) -> str | None:
    """viser's ``host:port`` (``viewer.VIEW_HOST``, loopback); None without a viewer."""
    return f"{s.viewer.host}:{s.viewer.port}" if s.viewer is not None and s.viewer.port else None


@router.get("/view", include_in_schema=False, dependencies=VIEWER)
def view_slash() -> RedirectResponse:
    return RedirectResponse(PATH, status_code=307)


@router.get(PATH + "{path:path}", summary="The 3D view: viser's client, proxied (viewer role)",
            dependencies=VIEWER, response_class=StreamingResponse,
            responses=answers(404, description_404="no such file of the view, or the server runs without its viewer"))  # fmt: skip
async def view_http(path: str, request: Request, s: ServicesDep) -> StreamingResponse:
    viser = _viser(s)
    if viser is None:
        raise HTTPException(404, "the server runs without its 3D view (--no-viewer)")
    if not SAFE_PATH.fullmatch(path) or ".." in path.split("/"):
        raise HTTPException(404, "no such file of the 3D view")
    client = httpx.AsyncClient(base_url=f"http://{viser}", timeout=UPSTREAM_TIMEOUT_S)
    encoding = request.headers.get("accept-encoding", "")
    try:
        upstream = await client.send(client.build_request("GET", "/" + path, headers={"Accept-Encoding": encoding}),
                                     stream=True)  # fmt: skip
    except httpx.HTTPError as exc:
        await client.aclose()
        raise HTTPException(502, f"the 3D view did not answer ({type(exc).__name__})") from None
    headers = {k: v for k, v in upstream.headers.items() if k.lower() in PASSED_HEADERS}
    # framed by our own pages only (under the loopback twin name too: docs/api.md "The 3D view")
    ancestors = " ".join(["'self'", *security.loopback_twins(request.url.scheme, request.headers.get("host"))])
    headers["Content-Security-Policy"] = f"frame-ancestors {ancestors}"
    headers["Cache-Control"] = "no-store"
    return StreamingResponse(_relay(upstream, client), status_code=upstream.status_code, headers=headers)


async def _relay(upstream: httpx.Response, client: httpx.AsyncClient):
    """viser's answer in the chunks it comes in; closed also when the browser leaves mid-way."""
    try:
        async for chunk in upstream.aiter_raw():
            yield chunk
    finally:
        await upstream.aclose()
        await client.aclose()


@router.websocket(PATH.rstrip("/"))
@router.websocket(PATH)
async def view_ws(ws: WebSocket) -> None:
    """viser's websocket, relayed both ways until either side closes (or the token is revoked)."""
    if await auth.websocket_user(ws, "viewer") is None:  # refused before the handshake completes
        return
    viser = _viser(ws.app.state.col)
    if viser is None:
        await ws.close(code=CLOSE_NO_VIEW, reason="the server runs without its 3D view")
        return
    offered = [p for p in ws.scope.get("subprotocols", []) if p.startswith("viser-v")][:4]
    try:
        upstream = await connect(f"ws://{viser}/", subprotocols=offered or None,
                                 max_size=MAX_VIEW_FRAME, max_queue=QUEUE_FRAMES, compression=None,
                                 open_timeout=UPSTREAM_TIMEOUT_S, ping_interval=None)  # fmt: skip
    except (OSError, TimeoutError, websockets.InvalidHandshake) as exc:
        log.warning("the 3D view's websocket did not open: %s", exc)
        await ws.close(code=CLOSE_UPSTREAM, reason="the 3D view did not answer")
        return
    await ws.accept(subprotocol=upstream.subprotocol)
    relays = ws.app.state.col.view_relays
    tasks = [asyncio.create_task(_to_browser(upstream, ws, relays)), asyncio.create_task(_to_viser(ws, upstream))]
    watcher = asyncio.create_task(auth.close_when_revoked(ws))  # a revoke closes ws: _to_viser ends
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in (*tasks, watcher):
            t.cancel()
        await upstream.close()
        # closed already by the browser (a send then fails) or by the revoke
        with contextlib.suppress(RuntimeError, WebSocketDisconnect, OSError):
            await ws.close(code=1001 if upstream.close_code in (None, 1000, 1001) else CLOSE_UPSTREAM)
    for t in done:  # a send to a browser that left ends its relay with an error: expected
        if not t.cancelled() and t.exception() is not None and not isinstance(
                t.exception(), (WebSocketDisconnect, RuntimeError, OSError)):
            log.warning("the 3D view's relay failed: %r", t.exception())


async def _to_browser(upstream: ClientConnection, ws: WebSocket, relays: deque[float]) -> None:
    with contextlib.suppress(websockets.ConnectionClosed):
        async for frame in upstream:
            relays.append(time.time())  # taken from viser (the send may wait on a slow browser)
            if isinstance(frame, bytes):
                await ws.send_bytes(frame)
            else:
                await ws.send_text(frame)


async def _to_viser(ws: WebSocket, upstream: ClientConnection) -> None:
    with contextlib.suppress(websockets.ConnectionClosed):
        while True:
            frame = await ws.receive()
            if frame["type"] == "websocket.disconnect":
                return
            data = frame.get("bytes") if frame.get("bytes") is not None else frame.get("text")
            if data is not None:
                await upstream.send(data)
