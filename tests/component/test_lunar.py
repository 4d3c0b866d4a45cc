"""The sparse lunar lander, gymnasium's heuristic as a pilot, and the simulated lander pilot (the
take-over rule on hand-made observations is tests/unit/test_lunar.py)."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest

import col_core.envs  # noqa: F401  (registers col/LunarLanderContinuousSparse-v0)
from col_core.envs.lunar import DENSE_ID, SparseRewardWrapper, make_sparse_lunar
from col_core.pilots.base import Pilot
from col_core.pilots.lunar import LunarHeuristicPilot

SPARSE_ID = "col/LunarLanderContinuousSparse-v0"

Policy = Callable[[np.ndarray], np.ndarray]


def _rollout(env: gym.Env, seed: int, policy: Policy) -> dict[str, list]:
    """One episode; every step's action, reward, flags and info."""
    obs, _ = env.reset(seed=seed)
    out: dict[str, list] = {"obs": [obs], "action": [], "reward": [], "info": [], "done": []}
    terminated = truncated = False
    while not (terminated or truncated):
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        for key, value in zip(out, (obs, action, reward, info, (terminated, truncated))):
            out[key].append(value)
    return out


def _replay(actions: list[np.ndarray]) -> Policy:
    it = iter(actions)
    return lambda obs: next(it)


def test_the_sparse_id_builds_the_reward_wrapper():
    # (the env checker runs on every registered id in tests/component/test_envs.py)
    env = gym.make(SPARSE_ID)
    assert isinstance(env.env.env, SparseRewardWrapper)  # OrderEnforcing(PassiveEnvChecker(.))
    env.close()


@pytest.mark.parametrize("seed", range(5))
def test_sparse_reward_is_the_dense_return_paid_at_the_end(seed):
    pilot = LunarHeuristicPilot()
    dense = _rollout(gym.make(DENSE_ID), seed, pilot.act)
    sparse = _rollout(gym.make(SPARSE_ID), seed, _replay(dense["action"]))
    # Same seed, same actions: the same trajectory, so the rewards can be compared step by step.
    np.testing.assert_array_equal(np.array(sparse["obs"]), np.array(dense["obs"]))
    assert sparse["done"] == dense["done"]
    assert all(r == 0.0 for r in sparse["reward"][:-1])
    dense_return = sum(float(r) for r in dense["reward"])
    assert np.isclose(sparse["reward"][-1], dense_return, rtol=1e-9, atol=0.0)
    assert np.isclose(sparse["info"][-1]["dense_return"], dense_return, rtol=1e-9, atol=0.0)
    assert [i["dense_reward"] for i in sparse["info"]] == [float(r) for r in dense["reward"]]


def test_truncation_pays_and_reset_clears_the_sum():
    env = make_sparse_lunar(max_episode_steps=20)
    zero = lambda obs: np.zeros(2, dtype=np.float32)  # noqa: E731  (free fall: 20 steps in the air)
    for seed in (0, 1):  # the second episode on the same env checks that reset clears the sum
        ep = _rollout(env, seed, zero)
        assert len(ep["reward"]) == 20
        assert ep["done"][-1] == (False, True)  # truncated, not terminated
        assert all(r == 0.0 for r in ep["reward"][:-1])
        dense_return = sum(i["dense_reward"] for i in ep["info"])
        assert ep["reward"][-1] != 0.0
        assert np.isclose(ep["reward"][-1], dense_return, rtol=1e-9, atol=0.0)
        assert ep["info"][-1]["dense_return"] == ep["reward"][-1]


def test_heuristic_pilot_scores_above_200_on_the_dense_lander():
    # Measured: mean 280.34 over seeds 0..99 (one episode, seed 69, drifts off the world at
    # -168.8); the 100 episodes take about 1 s.
    env, pilot = gym.make(DENSE_ID), LunarHeuristicPilot()
    returns = []
    for seed in range(100):
        pilot.reset(seed)
        returns.append(sum(_rollout(env, seed, pilot.act)["reward"]))
    assert np.mean(returns) > 200.0


def test_heuristic_pilot_obeys_the_pilot_protocol():
    pilot = LunarHeuristicPilot()
    assert isinstance(pilot, Pilot)
    env = gym.make(DENSE_ID)
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        action = pilot.act(obs, prev_action=None)
        assert action.dtype == np.float32 and action.shape == (2,)
        assert np.all(np.abs(action) <= 1.0)
        obs, *_ = env.step(action)
    # Far off the pad, falling and tilted: the raw controller saturates, the pilot must clip.
    extreme = np.array([0.9, 0.1, 1.0, -2.0, 0.6, 1.0, 0.0, 0.0], dtype=np.float32)
    assert np.all(np.abs(pilot.act(extreme)) <= 1.0)


def test_simulated_lunar_human_is_a_fallible_but_useful_demonstrator():
    from col_core.evaluate import evaluate
    from col_core.pilots import LunarHeuristicPilot, lunar_human

    env = gym.make(DENSE_ID)
    human = evaluate(env, lunar_human(seed=0), 30, seed=0)
    clean = evaluate(env, LunarHeuristicPilot(), 30, seed=0)
    assert 100.0 < human["mean_return"] < clean["mean_return"] - 20.0
