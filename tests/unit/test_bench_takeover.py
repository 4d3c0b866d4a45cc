"""``col bench takeover``'s scoring of the take-over rule, on hand-made flights."""

from __future__ import annotations

import numpy as np
import pytest

from col_core.bench.takeover import TakeoverBenchConfig, first_takeover, options, score
from col_core.pilots import QuadrotorTakeoverConfig, QuadrotorTakeoverRule


def _flight(vx: float, steps: int = 30) -> np.ndarray:
    """A descent from 3 m at 1 m/s with a steady sideways drift ``vx``."""
    obs = np.zeros((steps, 15), np.float32)
    obs[:, 2] = 1.52 + np.linspace(3.0, 0.1, steps)
    obs[:, 8], obs[:, 6] = -1.0, vx
    obs[:, 0] = vx * np.arange(steps) / 10.5
    return obs


def test_score_counts_false_alarms_on_landed_flights_and_hits_on_failed_ones():
    straight, drifting = _flight(0.0), _flight(1.5)
    step = first_takeover(QuadrotorTakeoverRule(), drifting)
    assert step is not None and first_takeover(QuadrotorTakeoverRule(), straight) is None
    s = score(QuadrotorTakeoverConfig(), [(straight, True), (drifting, False), (straight, True)])
    assert (s["landed"], s["failed"], s["false_alarm"], s["hit"]) == (2, 1, 0.0, 1.0)
    assert s["lead_s"] == pytest.approx((len(drifting) - step) / 10.5)
    # A drifting flight that landed anyway is a false alarm; no failed flight: no hit rate.
    s = score(QuadrotorTakeoverConfig(), [(drifting, True)])
    assert s["false_alarm"] == 1.0 and np.isnan(s["hit"]) and np.isnan(s["lead_s"])


def test_the_bench_refuses_no_flights():
    with pytest.raises(ValueError, match="episodes"):
        TakeoverBenchConfig(episodes=0)
    with pytest.raises(SystemExit) as e:
        options(["--episodes", "0"])
    assert e.value.code == 2
