"""``col+auto``: one CoL default whose recipe follows the demonstrations' reward (registry.py)."""

import numpy as np
import pytest

from col_core.learn.demos import Transitions
from col_core.learn.registry import ALGORITHMS, SMALL_DEMOS, SPARSE_DENSITY, algo_config, auto_recipe, reward_density


def _demos(reward, episode):
    n = len(reward)
    z = np.zeros((n, 2), np.float32)
    return Transitions(obs=z, action=z, reward=np.asarray(reward, np.float32), next_obs=z,
                       done=np.zeros(n), truncated=np.zeros(n), episode=np.asarray(episode),
                       human=np.ones(n, bool))


def test_density_ignores_each_episodes_last_step():
    # two episodes; the rewards at their last steps (indices 2 and 5) do not count
    assert reward_density([0, 0, 1, 0, 0, 5], [0, 0, 0, 1, 1, 1]) == 0.0
    # one inner non-zero among four inner steps
    assert reward_density([0, 0.5, 1, 0, 0, 5], [0, 0, 0, 1, 1, 1]) == pytest.approx(0.25)
    # negative rewards count as paid too
    assert reward_density([-1, -2, 0], [0, 0, 0]) == 1.0
    # nothing but last steps: nothing to say, counted as dense
    assert reward_density([3.0, 1.0], [0, 1]) == 1.0
    with pytest.raises(ValueError):
        reward_density([0, 1], [0])


def test_sparse_demos_get_the_conservative_recipe_and_dense_ones_qnorm():
    sparse = _demos([0, 0, 0, 0.9, 0, 0, 0.7], [0, 0, 0, 0, 1, 1, 1])
    dense = _demos([-0.3, 0.2, 1.1, 0.4, -0.2, 0.5, 2.0], [0, 0, 0, 0, 1, 1, 1])
    assert auto_recipe(sparse) == "col+cons"
    assert auto_recipe(dense) == "col+qnorm"
    # the threshold is a fraction: just below it is sparse
    n = 1000
    r = np.zeros(n)
    r[: int(SPARSE_DENSITY * n) - 2] = 1.0
    assert auto_recipe(_demos(r, np.zeros(n, int))) == "col+cons"
    # a large D_E with a sparse reward: the critic has seen enough, the bold recipe
    n = SMALL_DEMOS
    r = np.zeros(n)
    r[99::100] = 1.0  # 20 episodes of 100 steps, paid at their ends
    assert auto_recipe(_demos(r, np.repeat(np.arange(20), 100))) == "col+qnorm"
    assert auto_recipe(_demos(r[:-100], np.repeat(np.arange(19), 100))) == "col+cons"


def test_col_auto_is_registered_and_its_config_without_data_is_qnorms():
    spec = ALGORITHMS["col+auto"]
    assert spec.auto is auto_recipe and spec.needs_demos and spec.off_policy
    assert algo_config("col+auto") == algo_config("col+qnorm")
