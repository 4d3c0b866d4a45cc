"""CyberSteer (SPEC §6): the reward formulas, the two networks, the relabelling hook, the bench's report
(the smoke run on its task is tests/component/test_cybersteer.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from col_core.bench import cybersteer as bench
from col_core.learn.cybersteer import (
    FEATURE_DIM,
    FEATURE_SHAPE,
    ActionSuggester,
    CachedReward,
    CyberSteerConfig,
    DepthEncoder,
    HumanClassifierNet,
    HumanLikeness,
    classifier_reward,
    pool_depth,
    suggestion_reward,
)
from col_core.learn.reward import human_reward
from col_core.learn.types import make_batch

torch.set_num_threads(1)


# ----------------------------------------------------------------------------- pure functions
def test_classifier_reward_is_r_max_times_two_p_minus_one():
    p = torch.tensor([0.0, 0.25, 0.5, 1.0])
    torch.testing.assert_close(classifier_reward(p, r_max=2.0), torch.tensor([-2.0, -1.0, 0.0, 2.0]))


def test_suggestion_reward_values_bounds_and_maximum_at_the_suggestion():
    s = torch.tensor([[0.2], [0.2], [-1.0], [0.0]])
    a = torch.tensor([[0.2], [0.7], [1.0], [0.25]])
    torch.testing.assert_close(suggestion_reward(a, s, r_max=2.0), torch.tensor([2.0, 1.0, -2.0, 1.5]))
    grid = torch.linspace(-1, 1, 201).reshape(-1, 1)
    for sug in (-0.6, 0.0, 0.9):
        r = suggestion_reward(grid, torch.full_like(grid, sug), r_max=1.0)
        assert r.min() >= -1.0 and r.max() <= 1.0
        assert grid[r.argmax(), 0].item() == pytest.approx(sug, abs=0.01)
    # Several axes: sqrt of the mean squared difference.
    two = suggestion_reward(torch.tensor([[1.0, -1.0]]), torch.tensor([[0.0, 0.0]]), r_max=1.0)
    assert two.item() == pytest.approx(0.0)


def test_pool_depth_keeps_the_nearest_point_of_each_block():
    obs = np.ones((3, 36, 64), np.float32)
    obs[2, 4, 9] = 0.1  # block (row 1, column 2) of the newest frame
    pooled = pool_depth(obs)
    assert pooled.shape == (FEATURE_DIM,) == (576,)
    img = pooled.reshape(FEATURE_SHAPE)
    assert img[2, 1, 2] == pytest.approx(0.1) and np.sum(img < 1) == 1
    assert pool_depth(np.stack([obs, obs])).shape == (2, FEATURE_DIM)


def test_networks_follow_the_seed():
    net = HumanClassifierNet(act_dim=1)
    convs = [m for m in net.encoder.conv if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 16] and all(c.kernel_size == (3, 3) for c in convs)
    assert all(c.padding == (0, 0) and c.stride == (1, 1) for c in convs)
    assert net.encoder.lstm.hidden_size == 8
    linears = [m for m in net.head if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linears] == [64, 64, 1]
    assert DepthEncoder()(torch.rand(4, FEATURE_DIM)).shape == (4, 8)


# ----------------------------------------------------------------------------- the modules
def _synthetic(n: int, rng: np.random.Generator):
    """Images whose nearer half says where to steer: the "human" steers away (+-0.7)."""
    obs = rng.uniform(0.5, 1.0, (n, *FEATURE_SHAPE)).astype(np.float32)
    left = rng.random(n) < 0.5
    obs[left, :, :, :8] *= 0.3
    obs[~left, :, :, 8:] *= 0.3
    human = np.where(left, 0.7, -0.7).astype(np.float32)[:, None]  # obstacle left -> roll right
    return obs.reshape(n, FEATURE_DIM), human


def test_classifier_learns_human_from_random_actions_and_rewards_stay_bounded():
    rng = np.random.default_rng(0)
    obs, human = _synthetic(400, rng)
    module = HumanLikeness(1, CyberSteerConfig(variant=1, r_max=2.0, fit_steps=80, batch_size=32), seed=0)
    module.add_human(obs[:200], human[:200])
    module.add_nonhuman(obs[200:], rng.uniform(-1, 1, (200, 1)).astype(np.float32))
    module.fit()
    test_obs, test_human = _synthetic(200, rng)
    wrong = -test_human  # steering into the obstacle
    p_h = module.p_human(torch.as_tensor(test_obs), torch.as_tensor(test_human)).numpy()
    p_w = module.p_human(torch.as_tensor(test_obs), torch.as_tensor(wrong)).numpy()
    assert np.mean(p_h > 0.5) > 0.8 and np.mean(p_w < 0.5) > 0.8
    r = module(test_obs, test_human)
    assert np.all(np.abs(r) <= 2.0)
    np.testing.assert_allclose(r, 2.0 * (2.0 * p_h - 1.0), atol=1e-5)


def test_suggester_imitates_and_is_maximal_at_its_suggestion():
    rng = np.random.default_rng(1)
    obs, human = _synthetic(300, rng)
    module = ActionSuggester(1, CyberSteerConfig(variant=2, fit_steps=80, batch_size=32), seed=0)
    module.add_human(obs, human)
    module.fit()
    test_obs, test_human = _synthetic(100, rng)
    suggested = module.suggest(torch.as_tensor(test_obs)).numpy()
    assert np.mean(np.sign(suggested) == np.sign(test_human)) > 0.9
    np.testing.assert_allclose(module(test_obs, suggested), 1.0, atol=1e-5)
    assert np.all(module(test_obs, -suggested) < 1.0)
    assert module.act(test_obs[0]).shape == (1,)


def test_cached_reward_equals_relabelling_every_batch_until_invalidated():
    rng = np.random.default_rng(2)
    obs, human = _synthetic(64, rng)
    module = ActionSuggester(1, CyberSteerConfig(variant=2, fit_steps=5), seed=0)
    module.add_human(obs, human)
    batch = make_batch(obs, human, np.zeros(64), obs, np.zeros(64), indices=np.arange(64))
    cache, direct = CachedReward(module, 64), human_reward(module, stored_weight=0.0)
    torch.testing.assert_close(cache(batch), direct(batch))
    module.fit(5)  # the module changes: the cache is stale until told
    assert not torch.allclose(cache(batch), direct(batch))
    cache.invalidate()
    torch.testing.assert_close(cache(batch), direct(batch))
    assert cache.computed == 128


# ----------------------------------------------------------------------------- the bench's report


def test_bench_report_formats_a_result():
    runs = {m: {0: {"completion": 0.5, "se": 0.1, "success": 0.2, "human_samples": 7, "module_updates": 2,
                    "fit": {"loss": 0.3, "accuracy": 0.9}, "bc_alone": {"completion": 0.4, "se": 0.1}},
                1: {"completion": 0.7, "se": 0.1, "success": 0.4, "human_samples": 9, "module_updates": 1,
                    "fit": {"loss": 0.2, "accuracy": 0.95}, "bc_alone": {"completion": 0.6, "se": 0.1}}}
            for m in bench.METHODS}
    result = {"config": {**bench.asdict(bench.CyberSteerBenchConfig())}, "runs": runs, "wall_s": 3.0,
              "references": {"scripted pilot": {"completion": 0.97, "se": 0.02, "success": 0.9}},
              "data": {0: {"human_samples": 10, "nonhuman_samples": 5, "demo_completion": 0.9}}}
    text = bench.report(result, "python -m col_core.bench.cybersteer")
    assert "0.600 +- 0.100" in text and "CyberSteer #2" in text and "scripted pilot" in text
    assert "python -m col_core.bench.cybersteer" in text
    with pytest.raises(SystemExit):
        bench.main(["--methods", "nonsense"])
