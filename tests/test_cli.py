"""Smoke tests of the col command (tiny budgets)."""

from __future__ import annotations

import pytest

from app.cli import main


def test_fly_prints_each_episode_and_a_summary(capsys):
    assert main(["fly", "--episodes", "2", "--seed", "4"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("episode   0:") and out[1].startswith("episode   1:")
    assert "landed (" in out[-1] and "scripted pilot, gusts on, 4 actions" in out[-1]


def test_fly_simulated_human_in_the_two_action_variant(capsys):
    assert main(["fly", "--episodes", "1", "--pilot", "human", "--actions", "2", "--no-gusts"]) == 0
    assert "human pilot, gusts off, 2 actions" in capsys.readouterr().out


def test_bench_env_reports_rates_and_the_overhead_ratio(capsys):
    assert main(["bench", "env", "--steps", "100", "--rounds", "1"]) == 0
    out = capsys.readouterr().out
    for label in ("control steps/s", "real-time factor", "bare mj_step(nstep=24)", "ours / bare"):
        assert label in out
    ratio = float(out.split("ours / bare (median ratio)")[1].split()[0])
    assert 0.05 < ratio < 1.5


@pytest.mark.parametrize("argv", [["fly", "--episodes", "0"], ["fly", "--actions", "5"], ["nonsense"]])
def test_bad_arguments_exit_with_a_usage_error(argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
