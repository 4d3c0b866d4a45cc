"""The human's input: websocket message rules, the latest sample, the dead-man rule.

Nothing from a browser is trusted. ``parse_message`` refuses anything that is not a small JSON
object of a known type with fields of the right type and range (finite numbers of a bounded size
only: a 400-digit integer is refused like NaN), and the websocket route answers a refused message
with an ``error`` message instead of crashing. A frame over ``MAX_MESSAGE_BYTES`` is the one
exception: it closes the connection (1009), as uvicorn's frame limit, set to the same number by
``col serve``, does before the route sees it.
``FloodGuard`` closes a connection that sends more than ``FLOOD_LIMIT`` messages in a second;
``SharedFloodLimit`` is the same limit over all the connections of one user (or, sign-in off, of
one client address): a token bucket of ``USER_FLOOD_RATE`` messages a second, ``USER_FLOOD_BURST``
deep, so fifty connections at 190 messages a second no longer all get through.

Dead-man rule: a sample counts from ``received - age_ms`` (the browser says how old the state it
sends is, so the rule holds whatever the two clocks read). A sample older than ``DEADMAN_S`` is
*released*: no sticks, no take-over, and the agent flies. Input from several pages at once is
merged by taking the newest sample (one trainer per server; remote people label, they do not fly).

``ControlState`` is shared by the websocket handlers (asyncio thread) and the sim loop thread,
guarded by one lock. It keeps what the benchmarks need: the receive time of the sample each step
used (input-to-applied latency) and the receive rate.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from dataclasses import dataclass

from col_core.envs.quadrotor.landing import ACT_DIM
from col_core.vocab import Label, values

MAX_MESSAGE_BYTES = 1024
"""Largest websocket frame: ``parse_message``'s limit and uvicorn's ``ws_max_size`` (``col serve``)."""
FLOOD_LIMIT = 200
"""Messages per second above which a connection is closed."""
USER_FLOOD_RATE = 200.0
"""Messages per second that all the connections of one user (or address) may send together..."""
USER_FLOOD_BURST = 200.0
"""... with a burst of this many on top of the rate. The trainer's page sends at most ~66 input
frames a second (``input_worker.js``: 15 ms between frames) and a ping every 2 s, a third of it."""
MAX_FLOOD_KEYS = 10_000
"""Users or addresses whose buckets are kept (a full bucket is forgotten: it is a fresh one)."""
DEADMAN_S = 0.25
INPUT_SOURCES = ("gamepad", "keyboard")
N_AXES = ACT_DIM  # roll, pitch, yaw, throttle (the env's action order)
MAX_AGE_MS = 60_000.0


class InputError(ValueError):
    """A refused browser message (the text is safe to send back)."""


class MessageTooLarge(InputError):
    """A frame over ``MAX_MESSAGE_BYTES``: the websocket closes with 1009, as uvicorn would."""


@dataclass(frozen=True)
class InputSample:
    axes: tuple[float, float, float, float]
    takeover: bool
    source: str
    seq: int
    received: float
    """``time.monotonic()`` when the server got it."""
    sampled: float
    """``received - age``: when the state it carries was read, on the server's clock."""


def _finite_number(value, name: str, lo: float, hi: float) -> float:
    """``value`` as a float in [lo, hi]. The range is checked before the conversion: Python compares
    an int with a float exactly, while ``float(10**400)`` raises OverflowError."""
    # bool is an int subclass: refuse it explicitly
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{name} must be a number")
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(f"{name} must be finite")
    if not lo <= value <= hi:
        raise InputError(f"{name} must be in [{lo:g}, {hi:g}]")
    return float(value)


def parse_message(raw: str | bytes) -> dict:
    """Validate one websocket frame; return a normalised message dict or raise ``InputError``."""
    if isinstance(raw, bytes):
        if len(raw) > MAX_MESSAGE_BYTES:
            raise MessageTooLarge(f"message larger than {MAX_MESSAGE_BYTES} bytes")
        try:
            raw = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError("message is not UTF-8 text") from None
    if not isinstance(raw, str):
        raise InputError("message must be text")
    if len(raw) > MAX_MESSAGE_BYTES or len(raw.encode("utf-8")) > MAX_MESSAGE_BYTES:
        raise MessageTooLarge(f"message larger than {MAX_MESSAGE_BYTES} bytes")
    try:
        msg = json.loads(raw, parse_constant=_refuse_constant)
    except InputError:
        raise
    except (ValueError, RecursionError):
        raise InputError("message is not valid JSON") from None
    if not isinstance(msg, dict):
        raise InputError("message must be a JSON object")
    kind = msg.get("type")
    if kind == "input":
        return _parse_input(msg)
    if kind == "label":
        return _parse_label(msg)
    if kind == "subscribe":
        steps = msg.get("steps", True)
        if not isinstance(steps, bool):
            raise InputError("steps must be true or false")
        return {"type": "subscribe", "steps": steps}
    if kind == "ping":
        t = msg.get("t", 0.0)
        return {"type": "ping", "t": _finite_number(t, "t", -1e15, 1e15)}
    raise InputError('unknown message type; expected "input", "label", "subscribe" or "ping"')


LABELS = values(Label)
_CLIENT_ID_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.:")


def parse_client_id(value) -> str:
    """An idempotency key from the browser: 1-64 characters of [A-Za-z0-9-_.:]."""
    if not isinstance(value, str) or not 0 < len(value) <= 64 or not set(value) <= _CLIENT_ID_CHARS:
        raise InputError("client_id must be 1-64 characters of letters, digits and -_.:")
    return value


def _parse_label(msg: dict) -> dict:
    label = msg.get("label")
    if label not in LABELS:
        raise InputError('label must be "good" or "bad"')
    return {"type": "label", "label": label, "client_id": parse_client_id(msg.get("client_id"))}


def _refuse_constant(name: str):
    raise InputError(f"{name} is not allowed")


def _parse_input(msg: dict) -> dict:
    axes = msg.get("axes")
    if not isinstance(axes, list) or len(axes) != N_AXES:
        raise InputError(f"axes must be a list of {N_AXES} numbers")
    axes = tuple(_finite_number(a, f"axes[{i}]", -1.0, 1.0) for i, a in enumerate(axes))
    takeover = msg.get("takeover", False)
    if not isinstance(takeover, bool):
        raise InputError("takeover must be true or false")
    seq = msg.get("seq", 0)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2**53:
        raise InputError("seq must be a non-negative integer")
    source = msg.get("source", "gamepad")
    if source not in INPUT_SOURCES:
        raise InputError(f"source must be one of {INPUT_SOURCES}")
    age = _finite_number(msg.get("age_ms", 0.0), "age_ms", 0.0, MAX_AGE_MS)
    return {"type": "input", "axes": axes, "takeover": takeover, "seq": seq, "source": source,
            "age_ms": age}


class FloodGuard:
    """Counts one connection's messages in a sliding second."""

    def __init__(self, limit: int = FLOOD_LIMIT, window: float = 1.0):
        self.limit, self.window = limit, window
        self._times: deque[float] = deque()

    def hit(self, now: float | None = None) -> bool:
        """Record a message; True if the connection is over its limit."""
        now = time.monotonic() if now is None else now
        self._times.append(now)
        while self._times and now - self._times[0] > self.window:
            self._times.popleft()
        return len(self._times) > self.limit


class SharedFloodLimit:
    """A token bucket per key (a user id, or a client address when sign-in is off), shared by all
    of that key's websocket connections; thread-safe.

    Each message takes one token; tokens come back at ``rate`` a second up to ``burst``. A message
    that finds its bucket empty is refused (the route then closes that connection with 1008, as
    ``FloodGuard`` does), and the refused message takes no token, so the key's other connections
    at a normal rate are back as soon as the flooding one is gone.
    """

    def __init__(self, rate: float = USER_FLOOD_RATE, burst: float = USER_FLOOD_BURST,
                 max_keys: int = MAX_FLOOD_KEYS, clock=time.monotonic):  # fmt: skip
        if rate <= 0 or burst < 1 or max_keys < 1:
            raise ValueError("rate > 0, burst >= 1 and max_keys >= 1 required")
        self.rate, self.burst, self.max_keys, self.clock = rate, burst, max_keys, clock
        self._buckets: dict[object, tuple[float, float]] = {}  # key -> (tokens, when counted)
        self._lock = threading.Lock()
        self.refused = 0

    def take(self, key, now: float | None = None) -> bool:
        """Count one message of ``key``; False when its bucket is empty (the message is refused)."""
        now = self.clock() if now is None else now
        with self._lock:
            tokens, then = self._buckets.get(key, (self.burst, now))
            tokens = min(self.burst, tokens + max(0.0, now - then) * self.rate)
            if tokens < 1.0:
                self._buckets[key] = (tokens, now)
                self.refused += 1
                return False
            if key not in self._buckets and len(self._buckets) >= self.max_keys:
                self._forget(now)
            self._buckets[key] = (tokens - 1.0, now)
            return True

    def _forget(self, now: float) -> None:
        """Drop the buckets that are full again; if none is, the one counted longest ago."""
        full = [k for k, (t, then) in self._buckets.items() if t + (now - then) * self.rate >= self.burst]
        for k in full:
            del self._buckets[k]
        if not full:
            del self._buckets[min(self._buckets, key=lambda k: self._buckets[k][1])]


class ControlState:
    """The newest human input, shared between the websocket handlers and the sim loop."""

    def __init__(self, deadman_s: float = DEADMAN_S, clock=time.monotonic):
        self.deadman_s = deadman_s
        self.clock = clock
        self._lock = threading.Lock()
        self._sample: InputSample | None = None
        self._received: deque[float] = deque(maxlen=256)
        self.messages = 0
        self.refused = 0

    def submit(self, msg: dict, received: float | None = None) -> InputSample:
        """Take a parsed ``input`` message as the newest sample."""
        now = self.clock() if received is None else received
        sample = InputSample(axes=msg["axes"], takeover=msg["takeover"], source=msg["source"],
                             seq=msg["seq"], received=now, sampled=now - msg["age_ms"] / 1000.0)
        with self._lock:
            if self._sample is None or sample.sampled >= self._sample.sampled:
                self._sample = sample
            self._received.append(now)
            self.messages += 1
        return sample

    def note_refused(self) -> None:
        with self._lock:
            self.refused += 1

    def current(self, now: float | None = None) -> tuple[InputSample | None, bool]:
        """``(sample, fresh)``: the newest sample and whether it is younger than the dead-man."""
        now = self.clock() if now is None else now
        with self._lock:
            s = self._sample
        return s, s is not None and now - s.sampled <= self.deadman_s

    def rate_hz(self, now: float | None = None, window: float = 2.0) -> float:
        """Messages received per second over the last ``window`` seconds."""
        now = self.clock() if now is None else now
        with self._lock:
            n = sum(1 for t in self._received if now - t <= window)
        return n / window

    def release(self) -> None:
        """Forget the sample (a page closed): control goes back to the agent at once."""
        with self._lock:
            self._sample = None
