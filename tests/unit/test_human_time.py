"""Human time (col_core/learn/human_time.py): the accounting rules on hand values."""

from __future__ import annotations

import math

import pytest

from col_core.learn import human_time as ht
from col_core.vocab import LabelSource, Modality


def test_every_modality_and_label_source_has_a_rule():
    # a new mode or label kind must be classified before it can be accounted
    assert set(ht.WATCHED) == set(Modality)
    assert set(ht.LABELING) == set(LabelSource)


@pytest.mark.parametrize(("mode", "flying", "watching"), [
    ("demonstration", 21 / 10.5, 0.0),          # all 21 steps flown by the person
    ("intervention", 7 / 10.5, 14 / 10.5),      # 7 taken over, 14 watched
    ("evaluation", 0.0, 21 / 10.5),             # watched to press good / bad
    ("autonomous", 7 / 10.5, 0.0),              # nobody needs to watch; a take-over is flying
    ("rl", 0.0, 0.0),
])
def test_episode_time_by_modality(mode, flying, watching):
    human = {"demonstration": 21, "intervention": 7, "evaluation": 0, "autonomous": 7, "rl": 0}[mode]
    t = ht.episode_time(mode, 21, human, 10.5)
    assert t.flying_s == pytest.approx(flying) and t.watching_s == pytest.approx(watching)
    assert t.labeling_s == 0.0 and t.total_s == pytest.approx(flying + watching)


def test_episode_time_takes_the_enum_and_sums():
    a = ht.episode_time(Modality.INTERVENTION, 100, 40, 50.0)   # 0.8 s flown, 1.2 s watched
    b = ht.episode_time(Modality.DEMONSTRATION, 60, 60, 10.0)   # 6 s flown
    total = a + b
    assert (total.flying_s, total.watching_s) == pytest.approx((6.8, 1.2))
    assert total.minutes == pytest.approx(8.0 / 60)


@pytest.mark.parametrize("bad", [dict(mode="hover"), dict(human_steps=5, n_steps=4), dict(human_steps=-1),
                                 dict(control_hz=0.0), dict(control_hz=math.nan)])
def test_episode_time_rejects_bad_input(bad):
    args = dict(mode="intervention", n_steps=10, human_steps=2, control_hz=10.5) | bad
    with pytest.raises(ValueError):
        ht.episode_time(**args)


def test_label_time_charges_replay_clips_only():
    assert ht.label_time("replay", 42, 10.5).labeling_s == pytest.approx(4.0)
    assert ht.label_time(LabelSource.SIMULATED, 21, 10.5).labeling_s == pytest.approx(2.0)
    assert ht.label_time("live", 42, 10.5).total_s == 0.0   # paid as the evaluation episode's watching
    with pytest.raises(ValueError):
        ht.label_time("preference-ish", 10, 10.5)


def test_step_hz_from_dt_or_render_fps():
    class Dt:
        dt = 0.05
        metadata = {"render_fps": 30}

    class Fps:
        metadata = {"render_fps": 50}

    assert ht.step_hz(Dt()) == pytest.approx(20.0) and ht.step_hz(Fps()) == 50.0
    with pytest.raises(ValueError):
        ht.step_hz(object())


def test_success_curve_accumulates_time_and_windows_success():
    ev = [ht.Event(3.0, ht.HumanTime(flying_s=60.0)),                       # a demonstration: 1 min
          ht.Event(5.0, ht.HumanTime(), success=False),                      # RL: free
          ht.Event(4.0, ht.HumanTime(labeling_s=30.0)),                      # a replay label before it
          ht.Event(9.0, ht.HumanTime(watching_s=30.0), success=True),        # an evaluation, 0.5 min
          ht.Event(10.0, ht.HumanTime(), success=True)]
    curve = ht.success_curve(ev, window=2)
    assert [(p.minutes, p.success) for p in curve] == [(1.5, 0.0), (2.0, 0.5), (2.0, 1.0)]
    with pytest.raises(ValueError):
        ht.success_curve(ev, window=0)


def test_minutes_to_success_thresholds():
    curve = [(1.0, 0.2), (2.5, 0.55), (4.0, 0.85), (6.0, 0.7), (8.0, 0.85)]
    assert ht.minutes_to(curve, 0.5) == 2.5
    assert ht.minutes_to(curve, 0.8) == 4.0          # the first time it is reached, not the last
    assert ht.minutes_to(curve, 0.9) is None
    assert ht.milestones(curve) == {0.5: 2.5, 0.8: 4.0, 0.9: None}
    assert ht.minutes_to([(3.0, 0.9), (1.0, 0.9)], 0.9) == 1.0   # fewest minutes, in any order
    assert ht.fmt_minutes(None) == "not reached" and ht.fmt_minutes(2.25) == "2.2"
    for bad in ([(1.0, 1.5)], [(-1.0, 0.5)], [(math.nan, 0.5)]):
        with pytest.raises(ValueError):
            ht.minutes_to(bad, 0.5)
    with pytest.raises(ValueError):
        ht.minutes_to(curve, 0.0)


def test_offline_runs_pay_for_supervision_only_when_someone_watches():
    # 20 s of demonstrations, then 1050 roll-out steps (100 s) of which 105 (10 s) taken over
    watched = ht.offline_time(210, 1050, 105, supervised=True, control_hz=10.5)
    assert (watched.flying_s, watched.watching_s) == pytest.approx((30.0, 90.0))
    alone = ht.offline_time(210, 1050, 0, supervised=False, control_hz=10.5)
    assert (alone.flying_s, alone.watching_s) == pytest.approx((20.0, 0.0))


def test_bench_cells_and_table_of_minutes_to_success():
    from col_core.bench import human_time as bench

    curves = [[(1.0, 0.4), (2.0, 0.6), (3.0, 0.95)], [(1.0, 0.5), (4.0, 0.7)], [(2.0, 0.1)]]
    assert bench.reached(curves, 0.5) == [2.0, 1.0]
    assert bench.cell(curves, 0.5) == "1.5 +- 0.5 (2/3)"
    assert bench.cell(curves, 0.9) == "3.0 +- 0.0 (1/3)"
    assert bench.cell(curves[1:], 0.9) == "not reached (0/2)"
    text = bench.table([{"method": "col", "curves": curves, "spent": [3.0, 4.0, 2.0], "final": [0.95, 0.7, 0.1]}],
                       "title", "col bench learn human-time")
    line = next(x for x in text.splitlines() if x.strip().startswith("col "))
    assert "3.0 +- 0.6" in line and "58.3 +- 25.2" in line and "1.5 +- 0.5 (2/3)" in line
    assert "command: col bench learn human-time" in text
