"""The loop's pacing and its timing stats.

Deadlines on ``time.perf_counter`` (no drift: the next deadline is the last one plus the
period); a tick that overruns by more than one period resynchronises instead of bursting to
catch up (a burst would fly several steps the person never saw). Jitter is a tick's start minus
its deadline, compute its duration; the real-time factor is simulated over wall time across the
last ``RTF_WINDOW`` ticks.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable

STATS_WINDOW = 4000
"""Ticks kept for the jitter and compute quantiles."""
RTF_WINDOW = 64


def quantile(values: Iterable[float], p: float) -> float | None:
    """The ``p`` quantile of ``values`` (the sorted value at ``int(p * n)``; None when empty)."""
    v = sorted(values)
    return v[min(len(v) - 1, int(p * len(v)))] if v else None


class LoopTimer:
    """Deadlines of a loop that simulates ``sim_dt`` per tick every ``dt`` of wall time."""

    def __init__(self, dt: float, sim_dt: float, clock: Callable[[], float] = time.perf_counter):
        self.dt, self.sim_dt, self.clock = dt, sim_dt, clock
        self.deadline = clock()
        self.jitter: deque[float] = deque(maxlen=STATS_WINDOW)
        self.compute: deque[float] = deque(maxlen=STATS_WINDOW)
        self.overruns = 0
        self.ticks = 0
        self._rtf_window: deque[tuple[float, int]] = deque(maxlen=RTF_WINDOW)

    def restart(self) -> None:
        """The next tick is due now (at the start, and while paused: no catching up after it)."""
        self.deadline = self.clock()

    def begin(self) -> float:
        """A tick starts now: record its jitter (resynchronising after an overrun); its start."""
        now = self.clock()
        late = now - self.deadline
        if late > self.dt:  # overran: resynchronise instead of bursting
            self.overruns += 1
            self.deadline = now
            late = 0.0
        self.jitter.append(late)
        return now

    def end(self, started: float) -> float:
        """The tick begun at ``started`` is done: record it; the seconds to wait for the next."""
        self.compute.append(self.clock() - started)
        self.ticks += 1
        self._rtf_window.append((started, self.ticks))
        self.deadline += self.dt
        return self.deadline - self.clock()

    def clear_rtf(self) -> None:
        """Forget the real-time window (after a pause, which is not slowness)."""
        self._rtf_window.clear()

    def rtf(self) -> float | None:
        w = list(self._rtf_window)
        if len(w) < 2 or w[-1][0] <= w[0][0]:
            return None
        return (w[-1][1] - w[0][1]) * self.sim_dt / (w[-1][0] - w[0][0])

    def stats(self) -> dict:
        return {
            "ticks": self.ticks,
            "overruns": self.overruns,
            "jitter_median_s": quantile(self.jitter, 0.5), "jitter_p99_s": quantile(self.jitter, 0.99),
            "compute_median_s": quantile(self.compute, 0.5), "compute_p99_s": quantile(self.compute, 0.99),
        }
