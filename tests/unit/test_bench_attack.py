"""``col bench attack``'s pure parts: the websocket fuzzer's frames and the uncommitted-span rule."""

from __future__ import annotations

import pytest

from app.bench.attack import _uncommitted, failures_of
from app.bench.attack_cases import ws_cases
from app.control import InputError, MessageTooLarge, parse_message


def test_every_fuzzer_frame_is_one_the_rules_refuse_as_it_expects():
    cases = ws_cases(seed=3)
    assert len(cases) >= 500 and len({name for name, _, _ in cases}) == len(cases)
    for name, frame, expect in cases:
        with pytest.raises(MessageTooLarge if expect == "close 1009" else InputError):
            parse_message(frame)
        if expect == "error":
            with pytest.raises(InputError) as refused:
                parse_message(frame)
            assert not isinstance(refused.value, MessageTooLarge), name
    kinds = {name.split(".")[0].split(" ")[0] for name, _, _ in cases}
    assert {"input", "label", "ping", "subscribe", "bytes", "truncated", "nesting", "oversize"} <= kinds


def sample(wall, newest, recording=True):
    return {"wall": wall, "newest_step": newest, "recording": recording}


def test_uncommitted_span_counts_from_the_newest_step_or_from_when_recording_began_again():
    samples = [sample(10.0, 9.0), sample(11.0, 9.0), sample(12.0, 11.5),  # 2 s, then a flush
               sample(13.0, 11.5, recording=False), sample(20.0, 11.5, recording=False),  # paused 7 s
               sample(21.0, 11.5), sample(22.5, 21.2)]  # fmt: skip
    assert _uncommitted(samples) == pytest.approx([1.0, 2.0, 0.5, 1.0, 1.3])


def test_failures_name_each_missed_goal():
    sim = {"ticks_per_s": 10.5, "overruns": 0, "peak_rss_mb": 400.0, "max_uncommitted_s": 2.1, "dropped_writes": 0}
    ok = {"phases": {"bodies": {"5xx": 0, "sim": sim}}, "server_alive": True}
    assert failures_of(ok) == []
    bad = {"phases": {"bodies": {"5xx": 2, "sim": {**sim, "peak_rss_mb": 2400.0, "max_uncommitted_s": 3.0}}},
           "server_alive": False}  # fmt: skip
    missed = failures_of(bad)
    assert len(missed) == 4 and "bodies: 2 answers 5xx" in missed and "the server died" in missed
