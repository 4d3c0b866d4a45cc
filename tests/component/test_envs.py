"""gymnasium's env checker, without a warning, on every environment id the project registers
(``col_core.envs.ENV_IDS``) and on the observation history wrapper around the landing task and the
lander; the spaces each one declares; reset and zero actions stay finite in the space; a seed
repeats its rollout and another seed differs. Behaviour of each env: its own test file."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

from col_core.envs import ENV_IDS
from col_core.learn.history import History, HistoryObservation

# check_env's notice that it was given a wrapped env. An id that builds a wrapper (the sparse
# lander is the dense one with its rewards moved, SPEC §5) and the history wrapper are checked as
# those wrappers, not as what they wrap: there the notice is the point, not a mistake.
WRAPPER_NOTICE = "is different from the unwrapped version"
# (observation shape, action shape) of every registered id: a new id needs its row here.
SPACES = {
    "col/QuadrotorLanding-v0": ((15,), (4,)),
    "col/QuadrotorLanding3Action-v0": ((15,), (3,)),
    "col/QuadrotorLanding2Action-v0": ((15,), (2,)),
    "col/LunarLanderContinuousSparse-v0": ((8,), (2,)),
    "col/QuadrotorAvoidance-v0": ((3, 36, 64), (1,)),
    "col/PendulumHeavy-v0": ((3,), (1,)),
    "col/PendulumLong-v0": ((3,), (1,)),
    "col/PendulumLowGravity-v0": ((3,), (1,)),
    "col/TargetTracking-v0": ((14,), (4,)),
    "col/TargetTrackingLinear-v0": ((14,), (4,)),
    "col/TargetTrackingRandom-v0": ((14,), (4,)),
    "col/MorphingWing-v0": ((3,), (1,)),
}
# The envs the history wrapper is checked around: (observation size, action size).
HISTORY_BASES = {"col/QuadrotorLanding-v0": (15, 4), "LunarLanderContinuous-v3": (8, 2)}
CASES = [pytest.param(env_id, 0, id=env_id) for env_id in ENV_IDS] + [
    pytest.param(base, k, id=f"{base}+history{k}") for base in HISTORY_BASES for k in (1, 3)]


def _built(env_id: str) -> gym.Env:
    """The env ``env_id`` builds, without the wrappers ``gym.make`` adds to every id."""
    env = gym.make(env_id)
    while isinstance(env, (OrderEnforcing, PassiveEnvChecker)):
        env = env.env
    return env


def test_every_registered_id_has_its_spaces_here():
    assert set(SPACES) == set(ENV_IDS) and all(env_id in gym.registry for env_id in ENV_IDS)


@pytest.mark.parametrize("env_id, k", CASES)
def test_env_checker_passes_without_warnings(env_id, k, monkeypatch):
    # check_env also builds the env in every declared render mode, "human" included (the lander's);
    # SDL's dummy driver lets that run on a headless machine.
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    if k == 0:
        env = _built(env_id)
        obs_shape, act_shape = SPACES[env_id]
    else:
        env = HistoryObservation(gym.make(env_id).unwrapped, k)
        obs_dim, act_dim = HISTORY_BASES[env_id]
        obs_shape, act_shape = (History(k, obs_dim, act_dim).feature_dim,), (act_dim,)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=k > 0)
    env.close()
    wrapper = env is not env.unwrapped
    assert [str(w.message) for w in caught if not (wrapper and WRAPPER_NOTICE in str(w.message))] == []
    assert env.observation_space.shape == obs_shape and env.observation_space.dtype == np.float32
    assert env.action_space.shape == act_shape


def _rollout(env_id: str, seed: int, steps: int = 30) -> list:
    """Observations, rewards and end flags of ``steps`` steps from ``reset(seed)`` under actions
    drawn from the action space seeded with ``seed`` (reset again where an episode ends)."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        trace += [obs, reward, terminated, truncated]
        if terminated or truncated:
            obs, _ = env.reset()
            trace.append(obs)
    env.close()
    return trace


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reset_and_zero_actions_give_finite_observations_in_space(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for _ in range(20):
        obs, reward, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, env.action_space.dtype))
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs) and np.isfinite(reward)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_seed_repeats_its_rollout_and_another_seed_differs(env_id):
    a, b, c = _rollout(env_id, 11), _rollout(env_id, 11), _rollout(env_id, 12)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert len(a) != len(c) or not all(np.array_equal(x, y) for x, y in zip(a, c))
