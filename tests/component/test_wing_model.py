"""The seed's learned wing model (``col_core/learn/wing_model.py``): the 220-160-130 network with
dropout 0.2, the plant's data, and a short fit that beats predicting no change on held-out
episodes, one step ahead; the 200-step roll-out error is finite and reported in degrees and K."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from col_core.learn.wing_model import WingModel, fit, one_step_error, persistence_error, plant_data, rollout_error


def test_architecture_is_the_seeds():
    m = WingModel()
    linears = [l.out_features for l in m.net if isinstance(l, torch.nn.Linear)]
    drops = [l.p for l in m.net if isinstance(l, torch.nn.Dropout)]
    assert linears == [220, 160, 130, 2] and drops == [0.2, 0.2, 0.2]


def test_plant_data_shapes_and_held_voltages():
    d = plant_data(2, seed=0)
    assert d.states.shape == (2, 201, 2) and d.voltages.shape == (2, 200)
    x, y = d.pairs()
    assert x.shape == (400, 3) and y.shape == (400, 2)
    assert np.all((0 <= d.voltages) & (d.voltages <= 1)) and np.mean(np.diff(d.voltages, axis=1) == 0) > 0.8


def test_a_short_fit_beats_persistence_on_held_out_episodes():
    torch.manual_seed(0)
    model = WingModel()
    losses = fit(model, plant_data(6, seed=0), steps=400, seed=0)
    held_out = plant_data(2, seed=1)
    err, floor = one_step_error(model, held_out), persistence_error(held_out)
    assert losses[-1] < losses[0] and np.all(err < floor)
    roll = rollout_error(model, held_out)
    assert roll.shape == (2,) and np.all(np.isfinite(roll))


def test_the_bench_table_reports_mean_and_se_in_degrees_and_kelvin():
    from types import SimpleNamespace

    from col_core.bench.morphing import render

    rows = [{"one_step": [0.1 + 0.1 * s, 0.5], "rollout_200": [2.0, 10.0], "persistence": [0.3, 1.6]} for s in (0, 1)]
    text = render(rows, "col bench morphing", SimpleNamespace(train_episodes=20, test_episodes=5, fit_steps=1000))
    assert "0.150 +- 0.050" in text and "10.000 +- 0.000" in text and "predicting no change" in text


def test_the_learned_env_steps_by_the_model_and_pays_the_wing_reward():
    from col_core.learn.wing_model import LearnedWingEnv

    torch.manual_seed(0)
    model = WingModel()
    env = LearnedWingEnv(model)
    obs, _ = env.reset(seed=2)
    expected = model.step(obs[[0, 2]][None].astype(np.float64), np.array([0.75]))[0]
    obs2, reward, terminated, truncated, info = env.step(np.array([0.5], np.float32))  # 6 V
    assert np.allclose(obs2[[0, 2]], np.clip(expected, [0, -1], [1, 2]), atol=1e-6) and obs2[1] == obs[1]
    assert reward == pytest.approx(np.exp(-info["error"] ** 2 - 0.75)) and not terminated and not truncated


def test_the_bench_runs_ddpg_on_the_learned_model_and_measures_it_on_the_plant():
    from col_core.bench.morphing import MorphingBenchConfig, run_one

    row = run_one(0, MorphingBenchConfig(train_episodes=2, test_episodes=1, fit_steps=100, ddpg_episodes=1))
    assert row["ddpg_episodes"] == 1 and 0 <= row["error_plant_deg"] <= 10 and 0 <= row["error_learned_deg"] <= 10
