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
