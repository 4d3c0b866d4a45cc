"""The input websocket's rules: validation, flood guard, dead-man."""

import json
import re

import pytest

from app.control import (DEADMAN_S, FLOOD_LIMIT, MAX_MESSAGE_BYTES, USER_FLOOD_BURST, USER_FLOOD_RATE,
                         ControlState, FloodGuard, InputError, SharedFloodLimit, parse_message)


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


def test_shared_flood_limit_refuses_many_connections_of_one_key_together():
    """Issue 15, finding 9: 50 connections x 190 messages a second each pass the per-connection
    guard; together, in one user's (or address's) bucket, all but the rate and the burst are refused."""
    lim = SharedFloodLimit()
    passed = sum(lim.take("tess", (c + 50 * i) / (50 * 190)) for i in range(190) for c in range(50))  # 1 s
    assert passed <= USER_FLOOD_BURST + USER_FLOOD_RATE + 1
    assert lim.refused == 50 * 190 - passed
    assert lim.take("rex", 1.0), "another user has a bucket of their own"
    assert lim.take("tess", 1.0 + 1.0 / USER_FLOOD_RATE), "tokens come back at the rate"


def test_shared_flood_limit_never_refuses_the_trainer_page_at_its_rate():
    """The page (input_worker.js): a new frame at most every 15 ms (~66/s) and a ping every 2 s;
    two tabs of it at once, for ten minutes, after a burst of the burst's size at the start."""
    lim = SharedFloodLimit()
    assert all(lim.take("local", 0.0) for _ in range(int(USER_FLOOD_BURST)))
    times = sorted([i * 0.015 for i in range(40_000)] * 2 + [i * 2.0 for i in range(300)])
    refused = [t for t in times if not lim.take("local", 1.0 + t)]
    assert not refused, refused[:5]


def test_shared_flood_limit_forgets_full_buckets_first():
    lim = SharedFloodLimit(max_keys=3)
    for key in "abc":
        lim.take(key, 0.0)
    for _ in range(int(USER_FLOOD_BURST)):
        lim.take("c", 10.0)  # c is empty at 10 s; a and b are full again
    assert lim.take("d", 10.0)
    assert not lim.take("c", 10.0), "an empty bucket was forgotten (a flooding key would start afresh)"
    with pytest.raises(ValueError):
        SharedFloodLimit(rate=0)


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
