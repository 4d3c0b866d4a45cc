"""The input websocket ``/ws/control``: the page's sticks, live labels, pings and the step stream.

Every frame is checked by ``control.parse_message`` (size, type, range, NaN) before it reaches
the sim; a refused one gets an ``error`` reply, except a frame over ``MAX_MESSAGE_BYTES``, which
closes the connection with 1009 (as uvicorn's frame limit does on a real server); more than
``FLOOD_LIMIT`` messages a second close it with 1008, and so does a message that finds the
shared bucket of its user (sign-in off: its client address) empty (``SharedFloodLimit``: many
connections together get no more than one). The HUD state goes out at ``STATE_HZ``. A
signed-in connection is closed with 4401 within ``auth.REVALIDATE_S`` of its token's revoke.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app import auth
from app.control import (FLOOD_LIMIT, USER_FLOOD_RATE, FloodGuard, InputError, MessageTooLarge,
                         parse_message)
from app.services import LabelKeyTaken, Services
from app.sim import SimLoop

log = logging.getLogger("col.server")
router = APIRouter()
STATE_HZ = 10.0


@router.websocket("/ws/control")
async def control_ws(ws: WebSocket):
    user = await auth.websocket_user(ws, "trainer")
    if user is None:  # refused before the handshake completes
        return
    await ws.accept()
    s = ws.app.state.col
    guard = FloodGuard()
    flood_key = ("user", user.user_id) if user.user_id is not None else ("address", auth.client_address(ws))
    sender = asyncio.create_task(_send_state(ws, s))
    watcher = asyncio.create_task(auth.close_when_revoked(ws))
    stream: StepStream | None = None
    try:
        while True:
            frame = await ws.receive()
            if frame["type"] == "websocket.disconnect":
                break
            received = time.monotonic()
            flood = _flood_error(guard.hit(received), s.flood.take(flood_key, received))
            if flood is not None:
                await ws.send_text(json.dumps({"type": "error", "error": flood}))
                await ws.close(code=1008, reason=flood)  # also in the close frame: a client still sending sees it
                break
            raw = frame.get("text") if frame.get("text") is not None else frame.get("bytes")
            try:
                msg = parse_message(raw if raw is not None else "")
            except MessageTooLarge as exc:
                s.control.note_refused()
                await ws.close(code=1009, reason=str(exc))
                break
            except InputError as exc:
                s.control.note_refused()
                await ws.send_text(json.dumps({"type": "error", "error": str(exc)}))
                continue
            if msg["type"] == "input":
                s.control.submit(msg, received)
            elif msg["type"] == "subscribe":
                if msg["steps"] and stream is None:
                    stream = StepStream(ws, s.sim, asyncio.get_running_loop())
                elif not msg["steps"] and stream is not None:
                    stream.close()
                    stream = None
            elif msg["type"] == "label":
                try:
                    await asyncio.to_thread(s.live_label, msg["label"], msg["client_id"], user.user_id)
                except LabelKeyTaken as exc:
                    await ws.send_text(json.dumps({"type": "error", "error": str(exc), "client_id": msg["client_id"]}))
                    continue
                await ws.send_text(json.dumps({"type": "label_ack", "client_id": msg["client_id"]}))
            else:
                await ws.send_text(json.dumps({"type": "pong", "t": msg["t"], "server_time": time.time()}))
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        sender.cancel()
        watcher.cancel()
        if stream is not None:
            stream.close()


def _flood_error(connection_over: bool, user_ok: bool) -> str | None:
    """The error of a flooding connection (closed with 1008 after it), or None."""
    if connection_over:
        return f"more than {FLOOD_LIMIT} messages per second; closing"
    if not user_ok:
        return f"more than {USER_FLOOD_RATE:g} messages per second from this user or address; closing"
    return None


class StepStream:
    """Forwards the sim's step events (``SimLoop.add_listener``) to one websocket client.

    For clients that act on every state, not on the 10 Hz HUD state: the simulated people of
    ``app/bench/cycle_live.py``, or a researcher's own agent. The sim thread only puts each event on
    a bounded asyncio queue (``call_soon_threadsafe``); a task sends them. A client that falls
    behind by ``MAX_PENDING`` events loses the oldest, never the sim's time.
    """

    MAX_PENDING = 256

    def __init__(self, ws: WebSocket, sim: SimLoop, loop: asyncio.AbstractEventLoop):
        self.sim, self.loop = sim, loop
        self.queue: asyncio.Queue = asyncio.Queue()
        self.dropped = 0
        self.task = loop.create_task(self._send(ws))
        sim.add_listener(self._on_event)

    def _on_event(self, event: dict) -> None:  # the sim thread
        self.loop.call_soon_threadsafe(self._put, json.dumps(event))

    def _put(self, text: str) -> None:
        if self.queue.qsize() >= self.MAX_PENDING:
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(text)

    async def _send(self, ws: WebSocket) -> None:
        try:
            while True:
                await ws.send_text(await self.queue.get())
        except (asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            pass

    def close(self) -> None:
        self.sim.remove_listener(self._on_event)
        self.task.cancel()


async def _send_state(ws: WebSocket, s: Services) -> None:
    try:
        while True:
            await ws.send_text(json.dumps(s.state()))
            await asyncio.sleep(1.0 / STATE_HZ)
    except (asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
        pass
    except Exception:
        log.debug("state sender stopped", exc_info=True)
