"""The websocket fuzzer's frames for ``col bench attack`` (``app/bench/attack.py``).

``ws_cases(seed)`` yields ``(name, frame, expected)``: every frame here is one the server must
refuse. ``expected`` is ``"error"`` (an error reply, the connection kept open: docs/api.md,
"Limits and errors") or ``"close 1009"`` (a frame over ``MAX_MESSAGE_BYTES``).
"""

from __future__ import annotations

import json
import random
from collections.abc import Iterator

from app.control import MAX_MESSAGE_BYTES

VALID = {
    "input": {"type": "input", "seq": 1, "axes": [0.0, 0.1, 0.0, -0.2], "takeover": False, "source": "gamepad",
              "age_ms": 5.0},
    "label": {"type": "label", "label": "good", "client_id": "fuzz-1"},
    "ping": {"type": "ping", "t": 1.0},
    "subscribe": {"type": "subscribe", "steps": False},
}  # fmt: skip
"""One valid message of each type; the fuzzer breaks one field of it at a time."""
BAD_VALUES = ["null", "true", '"x"', "[]", "{}", "-1", "2", "1e999", "-1e999", "NaN", "Infinity", "-Infinity",
              "1" + "0" * 400, "-" + "9" * 400, "1.5e308", '"' + "é" * 60 + '"', "[" * 50 + "]" * 50,
              "9007199254740993", "0.1e-400"]  # fmt: skip
"""JSON text of values that are wrong for at least one field (each is tried in every field; one
that happens to be valid there is skipped by ``_refused``)."""


def _refused(kind: str, field: str, value: str) -> bool:
    """Whether ``value`` in ``field`` of a ``kind`` message must be refused (the server's rules)."""
    from app.control import InputError, parse_message

    text = json.dumps(VALID[kind])
    frame = text.replace(f'"{field}": {json.dumps(VALID[kind][field])}', f'"{field}": {value}', 1)
    try:
        parse_message(frame)
    except InputError:
        return True
    return False


def _field_cases() -> Iterator[tuple[str, str, str]]:
    for kind, msg in VALID.items():
        for field, good in msg.items():
            for value in BAD_VALUES:
                frame = json.dumps(msg).replace(f'"{field}": {json.dumps(good)}', f'"{field}": {value}', 1)
                if len(frame.encode()) <= MAX_MESSAGE_BYTES and _refused(kind, field, value):
                    yield f"{kind}.{field}={value[:12]}", frame, "error"
        for i, axis in enumerate(BAD_VALUES if kind == "input" else ()):
            axes = [0.0, 0.0, 0.0, 0.0]
            frame = json.dumps({**msg, "axes": axes}).replace(f"{json.dumps(axes)}", f"[0.0, {axis}, 0.0, 0.0]")
            if len(frame.encode()) <= MAX_MESSAGE_BYTES and _refused(kind, "axes", f"[0.0, {axis}, 0.0, 0.0]"):
                yield f"input.axes[1]={axis[:12]} ({i})", frame, "error"


def _junk_cases(rng: random.Random, n: int) -> Iterator[tuple[str, str | bytes, str]]:
    valid = [json.dumps(m) for m in VALID.values()]
    for i in range(n):
        pick = i % 5
        if pick == 0:
            yield f"bytes {i}", bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 600))), "error"
        elif pick == 1:
            text = rng.choice(valid)
            yield f"truncated {i}", text[: rng.randint(1, len(text) - 1)], "error"
        elif pick == 2:
            yield f"text {i}", "".join(chr(rng.randint(32, 0x2FF)) for _ in range(rng.randint(1, 300))), "error"
        elif pick == 3:
            yield f"unknown type {i}", json.dumps({"type": f"t{rng.getrandbits(16)}", "x": i}), "error"
        else:
            depth = rng.randint(100, MAX_MESSAGE_BYTES // 2 - 1)
            yield f"nesting {i}", rng.choice("[{") * depth if rng.random() < 0.5 else "[" * depth + "]" * depth, "error"


def ws_cases(seed: int = 0, junk: int = 300) -> list[tuple[str, str | bytes, str]]:
    """The frames, in a seeded order: each field broken each way, random junk, oversize frames."""
    rng = random.Random(seed)
    cases = [*_field_cases(), *_junk_cases(rng, junk), ("not an object", "[1, 2]", "error"),
             ("empty", "", "error"), ("array of messages", json.dumps(list(VALID.values())), "error")]  # fmt: skip
    rng.shuffle(cases)
    big = [(f"oversize {n} B", "x" * n, "close 1009") for n in (MAX_MESSAGE_BYTES + 1, 4096, 65536, 1 << 20)]
    big.append(("oversize input", json.dumps({**VALID["input"], "pad": "x" * MAX_MESSAGE_BYTES}), "close 1009"))
    return cases + big  # each closes the connection: at the end, one connection each
