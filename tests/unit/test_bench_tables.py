"""The benchmark tables: grouping, mean +- s.e. across seeds, and the seed's reference column."""

from __future__ import annotations

import math

import pytest

from col_core.bench import learn


def _row(algo, dem, seed, start, final):
    return {"algo": algo, "demonstrator": dem, "seed": seed, "start": start, "during": final,
            "final": final, "final_success": 0.5, "curve": [], "wall_s": 1.0}


def test_table_groups_by_method_and_demonstrator_with_mean_and_se():
    rows = [_row("col", "clean", s, 100.0 + s, 200.0 + 2 * s) for s in range(3)]
    rows += [_row("td3 (sb3)", "-", 0, math.nan, -50.0)]
    text = learn.table(rows, "col bench learn lunar", "title", final_episodes=100)
    col = next(line for line in text.splitlines() if line.strip().startswith("col "))
    assert "101.0 +-   0.6" in col and "202.0 +-   1.2" in col and "261.80 +- 22.53" in col
    td3 = next(line for line in text.splitlines() if "td3" in line)
    assert "-50.0 +-   0.0" in td3 and td3.count("-        ") >= 1
    assert "command: col bench learn lunar" in text


def test_lunar_jobs_cover_every_method_seed_and_demonstrator_once():
    cfg = learn.LearnBenchConfig(seeds=2)
    env_id, jobs = learn.lunar_jobs(cfg, "sparse", ("bc", "ddpg", "col"), ("clean", "human"))
    assert env_id == "col/LunarLanderContinuousSparse-v0"
    keys = [(j[1], j[2], j[3]) for j in jobs]
    assert len(keys) == len(set(keys)) == 2 * 2 + 2 + 2 * 2  # ddpg has no demonstrator
    assert all(j[5] == {"pretrain_steps": cfg.pretrain_steps} for j in jobs if j[1] == "col")
    assert all(j[5] == {} for j in jobs if j[1] != "col")


def test_bench_config_rejects_empty_budgets():
    with pytest.raises(ValueError):
        learn.LearnBenchConfig(seeds=0)


def test_runs_human_curves_count_watching_only_when_supervised():
    rows = [{"env_steps": 0, "eval_success": 0.0}, {"env_steps": 3000, "human_samples": 600, "eval_success": 0.5}]
    # Lunar steps at 50 Hz: 1500 demonstration steps = 0.5 min; RLIF's person also watches 3000 steps (1 min)
    assert learn.human_curve("LunarLanderContinuous-v3", "rlif", rows, 1500) == [(0.5, 0.0), (1.5, 0.5)]
    assert learn.human_curve("LunarLanderContinuous-v3", "col", rows[:1] + [dict(rows[1], human_samples=0)],
                             1500) == [(0.5, 0.0), (0.5, 0.5)]
    runs = [dict(_row("rlif", "clean", s, 0.0, 0.0), human_curve=[(1.0, 0.2), (2.0, 0.6 + 0.1 * s)],
                 human_min=2.0) for s in range(2)] + [_row("td3 (sb3)", "-", 0, math.nan, 0.0)]
    got = learn.human_rows(runs)
    assert [g["method"] for g in got] == ["rlif (clean)"]  # td3 has no human data
    assert got[0]["curves"] == [[(1.0, 0.2), (2.0, 0.6)], [(1.0, 0.2), (2.0, pytest.approx(0.7))]]
    assert got[0]["spent"] == [2.0, 2.0] and got[0]["final"] == [0.5, 0.5]


def test_cycle_report_shows_stages_of_size_zero_as_absent():
    # col bench cycle --intervention-episodes 0: FullCycleResult.success() has no "intervention"
    from col_core.bench import cycle

    rows = [{"participant": 0, "success": {"demonstration": 0.2, "evaluation": 0.5, "rl": 0.6}},
            {"participant": 1, "success": {"demonstration": 0.4, "intervention": 0.3, "evaluation": 0.5, "rl": 0.9}}]
    text = cycle.report(rows, "col bench cycle --intervention-episodes 0", False, 2, 10, 1.0)
    lines = text.splitlines()
    p0 = next(line for line in lines if line.strip().startswith("0 "))
    assert p0.split() == ["0", "20.0", cycle.ABSENT, "50.0", "60.0", cycle.ABSENT]
    p1 = next(line for line in lines if line.strip().startswith("1 "))
    assert p1.split() == ["1", "40.0", "30.0", "50.0", "90.0", "+60.0"]
    mean = next(line for line in lines if line.startswith("  mean"))
    # the intervention column and the gain average the one participant that has them
    assert mean.split()[3:] == ["30.0", "+-", "10.0", "30.0", "+-", "0.0", "50.0", "+-", "0.0", "75.0", "+-", "15.0",
                                "60.0", "+-", "0.0"]
    rows = [{"participant": 0, "success": {"demonstration": 0.2}}]  # every later stage at 0
    mean = cycle.report(rows, "col bench cycle", False, 2, 10, 1.0).splitlines()[-1]
    assert mean.split()[3:] == ["20.0", "+-", "0.0"] + [cycle.ABSENT] * 4
