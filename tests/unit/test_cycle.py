"""The Cycle-of-Learning session's pure parts: its settings are validated, and the protocol's report
reproduces the seed's summary from its numbers."""

from __future__ import annotations

import pytest

import col_core.cycle as cycle
from col_core.cycle import SessionConfig, run_protocol


@pytest.mark.parametrize("bad", [{"condition": "dagger"}, {"episodes": 0}, {"update_rule": "thread"}])
def test_bad_session_config_is_rejected(bad):
    with pytest.raises(ValueError):
        SessionConfig(**bad)


def test_bad_protocol_is_rejected():
    with pytest.raises(ValueError):
        run_protocol(participants=0)
    with pytest.raises(ValueError):
        run_protocol(participants=1, conditions=("dagger",), episode_counts=(2,))


def test_report_reproduces_the_seeds_summary_from_its_numbers():
    from col_core.bench import protocol

    rows = [cycle._row("demo", 20, [76.25], [1574.5 / (1 - 0.3779)]), cycle._row("col", 20, [90.25], [1574.5])]
    at_20 = protocol.compare(rows)[20]
    assert at_20["gain"] == pytest.approx(14.00)
    assert at_20["fewer"] == pytest.approx(37.79)
    assert at_20["ratio"] == pytest.approx(1.90, abs=0.005)  # the seed: "1.90 times"
    text = protocol.report(rows, "col bench protocol")
    assert "90.25 ± 5.63" in text and "76.25 ± 2.72" in text and "1.84x" in text


def test_protocol_reports_human_minutes_to_completion():
    from types import SimpleNamespace

    from col_core.bench import protocol
    from col_core.cycle.protocol import session_human_time
    from col_core.vocab import Modality

    # a session's time: a demonstration flown (21 steps = 2 s) and an intervention watched / flown (42 = 4 s)
    records = [SimpleNamespace(modality=Modality.DEMONSTRATION, steps=21, human_steps=21),
               SimpleNamespace(modality=Modality.INTERVENTION, steps=42, human_steps=7)]
    t = session_human_time(SimpleNamespace(records=records))
    assert (t.flying_s, t.watching_s) == pytest.approx((28 / 10.5, 35 / 10.5))
    # two participants: the first reaches 50 % at N = 4 (1 min), the second at N = 8 (3 min)
    rows = [cycle._row("col", 4, [60.0, 20.0], [300, 320], [60.0, 90.0]),
            cycle._row("col", 8, [85.0, 55.0], [600, 640], [120.0, 180.0])]
    assert protocol.human_rows(rows)[0]["curves"] == [[(1.0, 0.6), (2.0, 0.85)], [(1.5, 0.2), (3.0, 0.55)]]
    text = protocol.report(rows, "col bench learn protocol")
    line = next(x for x in text.splitlines() if x.strip().startswith("CoL (BC, protocol)"))
    assert "2.5 +- 0.5" in line and "2.0 +- 1.0 (2/2)" in line and "2.0 +- 0.0 (1/2)" in line
    assert "not reached (0/2)" in line  # 90 %
