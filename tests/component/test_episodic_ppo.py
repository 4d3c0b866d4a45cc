"""``EpisodeBatchPPO`` (``col_core/learn/episodic_ppo.py``) through ``onpolicy.train_ppo``: every
roll-out is the given number of whole episodes, the episode budget ends training, SB3's
``target_kl`` is the configured one; and ``col bench tracking``'s measure and table."""

from __future__ import annotations

import pytest

from col_core.bench.tracking import TrackingBenchConfig, fraction_in_frame, render, tracking_ppo_config
from col_core.learn.onpolicy import OnPolicyConfig, train_ppo


def test_each_rollout_is_whole_episodes_and_the_budget_is_episodes():
    cfg = OnPolicyConfig(episodes_per_batch=3, total_episodes=6, ppo_target_kl=0.003, n_epochs=2, batch_size=32)
    sizes = []
    res = train_ppo("col/TargetTracking-v0", cfg, seed=0,
                    on_rollout=lambda model: sizes.append(model.rollout_buffer.buffer_size))
    model = res.policy.model
    assert len(res.episodes) == 6 and model.episodes_done == 6 and model.target_kl == 0.003
    lengths = [e["length"] for e in res.episodes]
    # two roll-outs, each exactly the steps of its three episodes
    assert sizes == [sum(lengths[:3]), sum(lengths[3:])] and model.num_timesteps == sum(lengths)


def test_bad_batches_and_kl_targets_are_rejected():
    with pytest.raises(ValueError):
        OnPolicyConfig(episodes_per_batch=-1)
    with pytest.raises(ValueError):
        OnPolicyConfig(ppo_target_kl=0.0)


def test_the_seeds_tracking_settings():
    cfg = tracking_ppo_config(60, 1000)
    assert (cfg.gamma, cfg.gae_lambda, cfg.ppo_target_kl, cfg.episodes_per_batch) == (0.995, 0.98, 0.003, 60)


def test_fraction_in_frame_counts_the_step_that_lost_the_target_out():
    assert fraction_in_frame(300, True, 300) == 1.0
    assert fraction_in_frame(31, False, 300) == pytest.approx(0.1)


def test_render_gives_mean_and_se_over_seeds():
    cfg = TrackingBenchConfig(episodes=4, seeds=2, batches=(20,), motions=("static",), block=2)
    rows = [{"motion": "static", "batch": 20, "seed": s, "train_fraction": [0.1, 0.2, 0.3, 0.5 + 0.2 * s],
             "final_fraction": 0.4 + 0.2 * s, "final_full_minute": 0.0, "env_steps": 100} for s in (0, 1)]
    text = render(rows, "col bench tracking", cfg)
    assert "45.0 +- 5.0" in text and "50.0 +- 10.0%" in text and "15.0 45.0" in text
