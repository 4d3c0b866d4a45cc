"""MuJoCo's full state of a landing env, and an exact replay of a recorded episode.

A recorded step keeps the state it was taken from (``mj_state``, float64); an episode's seed
fixes its start and its gusts (``GustModel``'s generator is drawn from the env's), so the seed
and the executed actions reproduce every observation and state bit for bit, on the same MJCF
and MuJoCo version (the store's ``model_hash``).
"""

from __future__ import annotations

import mujoco
import numpy as np

_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


def mj_state(env) -> np.ndarray:
    """MuJoCo's full integration state (time, qpos, qvel, act, ctrl, warm start, ...), float64."""
    env = getattr(env, "unwrapped", env)
    out = np.empty(mujoco.mj_stateSize(env.model, _SPEC), dtype=np.float64)
    mujoco.mj_getState(env.model, env.data, out, _SPEC)
    return out


def set_mj_state(env, state: np.ndarray) -> None:
    """Put ``env``'s physics in a state ``mj_state`` returned (and recompute what derives from it)."""
    env = getattr(env, "unwrapped", env)
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (mujoco.mj_stateSize(env.model, _SPEC),):
        raise ValueError(f"a state of this model has {mujoco.mj_stateSize(env.model, _SPEC)} values, got {state.shape}")
    mujoco.mj_setState(env.model, env.data, state, _SPEC)
    mujoco.mj_forward(env.model, env.data)


class ReplayDiverged(ValueError):
    """A replayed step did not reach the recorded state (another MJCF, MuJoCo version or env config)."""


def replay(env, seed: int, actions: np.ndarray, states: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fly ``actions`` from ``env.reset(seed=seed)``; return every observation (float32[N+1, 15])
    and state (float64[N+1, S]). With the recorded ``states`` (float64[N, S], the state each
    action was taken from) every step is checked against them: ``ReplayDiverged`` at the first
    that differs by a single bit."""
    obs, _ = env.reset(seed=int(seed))
    all_obs, all_states = [obs], [mj_state(env)]
    for t, action in enumerate(np.asarray(actions, np.float32)):
        if states is not None and not np.array_equal(all_states[-1], states[t]):
            raise ReplayDiverged(f"step {t}: the replayed state differs from the recorded one")
        obs, _, terminated, truncated, _ = env.step(action)
        all_obs.append(obs)
        all_states.append(mj_state(env))
        if (terminated or truncated) and t < len(actions) - 1:
            raise ReplayDiverged(f"step {t}: the replay ended, the recording goes on to step {len(actions) - 1}")
    return np.asarray(all_obs, np.float32), np.asarray(all_states, np.float64)
