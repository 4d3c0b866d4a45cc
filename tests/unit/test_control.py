"""The input websocket's rules: validation, flood guard, dead-man."""

import json
import re

import pytest

from app.control import (DEADMAN_S, FLOOD_LIMIT, MAX_MESSAGE_BYTES, ControlState, FloodGuard, InputError,
                         parse_message)


def msg(**kw):
    base = {"type": "input", "seq": 1, "axes": [0.1, -0.2, 0.0, 1.0], "takeover": True, "source": "gamepad",
            "age_ms": 5}
    base.update(kw)
    return json.dumps(base)


def test_valid_input_is_normalised():
    m = parse_message(msg())
    assert m["axes"] == (0.1, -0.2, 0.0, 1.0) and m["takeover"] is True and m["age_ms"] == 5.0
    assert parse_message(msg().encode())["seq"] == 1
    assert parse_message('{"type": "ping", "t": 12.5}') == {"type": "ping", "t": 12.5}


@pytest.mark.parametrize("raw, why", [
    ("not json", "JSON"),
    ("[1, 2]", "object"),
    ('{"type": "fly"}', "unknown"),
    (msg(axes=[0, 0, 0]), "axes"),
    (msg(axes=[0, 0, 0, 1.5]), "in [-1, 1]"),
    (msg(axes=[0, 0, 0, "1"]), "number"),
    (msg(axes=[0, 0, 0, True]), "number"),
    (msg(axes=None), "axes"),
    (msg(takeover="yes"), "takeover"),
    (msg(seq=-1), "seq"),
    (msg(seq=1.5), "seq"),
    (msg(source="mouse"), "source"),
    (msg(age_ms=-3), "age_ms"),
    ('{"type": "input", "seq": 1, "axes": [NaN, 0, 0, 0], "takeover": false}', "NaN"),
    ('{"type": "input", "seq": 1, "axes": [Infinity, 0, 0, 0], "takeover": false}', "Infinity"),
    ('{"type": "input", "seq": 1, "axes": [1e999, 0, 0, 0], "takeover": false}', "finite"),
    ("x" * (MAX_MESSAGE_BYTES + 1), "larger"),
    (b"\xff\xfe", "UTF-8"),
    ("[" * 5000 + "]" * 5000, "larger"),
])
def test_bad_messages_are_refused_with_a_reason(raw, why):
    with pytest.raises(InputError, match=re.escape(why)):
        parse_message(raw)


def test_deeply_nested_json_within_size_is_refused_not_crashing():
    with pytest.raises(InputError):
        parse_message("[" * 500 + "]" * 500)


def test_flood_guard_trips_above_the_limit_and_recovers():
    g = FloodGuard()
    assert not any(g.hit(0.001 * i) for i in range(FLOOD_LIMIT))
    assert g.hit(0.9)
    assert not FloodGuard().hit(0.0)
    g2 = FloodGuard()
    for i in range(FLOOD_LIMIT):
        g2.hit(i * 0.01)
    assert not g2.hit(10.0)  # the window slid


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_deadman_releases_old_input_and_age_counts():
    clock = Clock()
    c = ControlState(clock=clock)
    assert c.current() == (None, False)
    c.submit(parse_message(msg(age_ms=0)))
    s, fresh = c.current()
    assert fresh and s.axes[3] == 1.0
    clock.t += DEADMAN_S - 0.01
    assert c.current()[1]
    clock.t += 0.02
    assert not c.current()[1]
    # a sample that was already 240 ms old when sent is stale 10+ ms later
    c.submit(parse_message(msg(age_ms=240, seq=2)))
    assert c.current()[1]
    clock.t += 0.02
    assert not c.current()[1]


def test_newest_sample_wins_and_release_forgets():
    clock = Clock()
    c = ControlState(clock=clock)
    c.submit(parse_message(msg(seq=5, age_ms=0)))
    c.submit(parse_message(msg(seq=4, age_ms=100)))  # older state, arriving late
    assert c.current()[0].seq == 5
    c.release()
    assert c.current() == (None, False)
    assert c.messages == 2


def test_rate_counts_recent_messages():
    clock = Clock()
    c = ControlState(clock=clock)
    for i in range(60):
        clock.t += 1 / 30
        c.submit(parse_message(msg(seq=i)))
    assert 29 <= c.rate_hz() <= 31
