"""The real-time loop's pacing on a given clock (``LoopTimer``): deadlines, jitter, overruns."""

from __future__ import annotations

import pytest


def test_loop_timer_keeps_its_deadlines_and_resynchronises_after_an_overrun():
    from app.sim import LoopTimer

    now = [0.0]
    timer = LoopTimer(dt=0.1, sim_dt=0.1, clock=lambda: now[0])
    start = timer.begin()
    now[0] = 0.02  # 20 ms of compute
    assert timer.end(start) == pytest.approx(0.08)  # the next deadline is 0.1, not 0.02 + 0.1
    now[0] = 0.105  # woke 5 ms late
    start = timer.begin()
    now[0] = 0.35  # overran the next deadline (0.2) by more than a period
    timer.end(start)
    start = timer.begin()
    assert timer.overruns == 1 and list(timer.jitter) == pytest.approx([0.0, 0.005, 0.0])
    assert timer.end(start) == pytest.approx(0.1)  # paced from the late start, no burst
    assert timer.stats()["ticks"] == 3
