"""``col bench pendulum`` (``col_core/bench/pendulum.py``): a one-episode run on a variant yields
the rows the table needs, and the table reads them (the mark, the curve, mean +- s.e.)."""

from __future__ import annotations

import math

from col_core.bench.pendulum import PendulumBenchConfig, first_satisfactory, render, run_one


def test_one_tiny_run_gives_a_row_the_table_renders():
    cfg = PendulumBenchConfig(episodes=2, seeds=1, eval_every=1, eval_episodes=1, final_episodes=1,
                              learning_starts=390, envs=("col/PendulumLowGravity-v0",))
    row = run_one(("col/PendulumLowGravity-v0", 0, cfg))
    assert row["env"] == "col/PendulumLowGravity-v0" and len(row["train_returns"]) == 2
    assert [ep for ep, _ in row["curve"]] == [1, 2] and math.isfinite(row["final"])
    # a pendulum return over 200 steps lies in [-200 * (pi^2 + 0.1 * 64 + 0.001 * 4), 0]
    assert all(-200 * 16.3 <= r <= 0 for r in row["train_returns"])
    text = render([row, dict(row, seed=1, final=-150.0)], "col bench pendulum", cfg)
    assert "col/PendulumLowGravity-v0" in text and " 1/2" in text


def test_first_satisfactory_is_the_first_evaluation_above_minus_200():
    assert first_satisfactory([(10, -900.0), (20, -199.0), (30, -150.0)]) == 20
    assert first_satisfactory([(10, -900.0), (20, -200.0)]) is None
