"""Observation history: what a policy sees besides the current observation.

A gust is hidden state: the scripted pilot leans into the wind from what it saw and did over the
last steps, and a person acts on a delayed picture. A memoryless policy ``obs_t -> a_t`` cannot
copy either (docs/learning.md, "Observation history"). With history ``k`` every learner of the
project (BC, the CoL actor and critic, DDPG, the reward model R_H and the classifiers) is fed
the **feature vector**

    [o_t, o_{t-1}, ..., o_{t-k}, a_{t-1}, ..., a_{t-k}]

(the current observation first, so ``features[:obs_dim]`` is what a person sees; then the k
past observations, newest first; then the k actions executed before ``o_t``, newest first).
``k = 0`` is the bare observation, bit for bit.

**Fill rule** at an episode's start: the missing past observations are copies of the first
observation ``o_0`` (the drone "has been there"), the missing past actions are zeros (neutral
sticks: the autopilot holds its velocity references at zero).

Everything that builds features goes through this module, so training and flying cannot
disagree:

- ``History.episode_features(obs, actions)``: pure, one whole episode at once (demonstrations,
  relabelling from the store, replay);
- ``HistoryBuffer``: the same features one step at a time (the live sim's proposals, the
  evaluation of a checkpoint); tested equal to the former;
- ``HistoryObservation``: a gymnasium wrapper (passes the env checker) for code that drives a
  whole env, such as the off-policy trainer;
- ``HistoryPolicy``: a trained learner made to fly a bare env (keeps its own buffer).

A checkpoint carries its ``History`` (``to_dict`` / ``from_dict``); flying it with another k
is refused with ``HistoryMismatch``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

#: The default k for the quadrotor's learners (docs/learning.md, "Observation history").
DEFAULT_HISTORY = 1
MAX_HISTORY = 16


class HistoryMismatch(ValueError):
    """A policy trained with one history is asked to fly with another."""


@dataclass(frozen=True)
class History:
    """k past observations and the k actions executed before them, for an env's sizes."""

    k: int
    obs_dim: int
    act_dim: int

    def __post_init__(self) -> None:
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)):
            raise ValueError(f"history must be a whole number, got {self.k!r}")
        if not 0 <= int(self.k) <= MAX_HISTORY:
            raise ValueError(f"history must be in 0..{MAX_HISTORY}, got {self.k}")
        if self.obs_dim < 1 or self.act_dim < 1:
            raise ValueError("obs_dim and act_dim must be >= 1")
        object.__setattr__(self, "k", int(self.k))

    @classmethod
    def of(cls, env: gym.Env, k: int) -> History:
        """The history ``k`` for a bare env's observation and action sizes."""
        return cls(k, int(env.observation_space.shape[0]), int(env.action_space.shape[0]))

    @property
    def feature_dim(self) -> int:
        return (self.k + 1) * self.obs_dim + self.k * self.act_dim

    def current(self, features: np.ndarray) -> np.ndarray:
        """The current observation ``o_t`` inside features (last axis)."""
        return np.asarray(features)[..., : self.obs_dim]

    def episode_features(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Features of every state of one episode, with the fill rule at its start.

        Args:
            obs: ``[T, obs_dim]`` the observations ``o_0 .. o_{T-1}`` in order (pass the
                episode's final observation too to get its features: ``T = steps + 1``).
            actions: ``[T - 1, act_dim]`` or ``[T, act_dim]``: ``actions[t]`` was executed in
                ``o_t``; only the first ``T - 1`` are used.

        Returns:
            ``[T, feature_dim]`` float32; row ``t`` is ``[o_t, .., o_{t-k}, a_{t-1}, .., a_{t-k}]``.
        """
        o = np.asarray(obs, np.float32).reshape(-1, self.obs_dim)
        a = np.asarray(actions, np.float32).reshape(-1, self.act_dim)
        T = len(o)
        if len(a) not in (max(T - 1, 0), T):
            raise ValueError(f"{T} observations need {T - 1} or {T} actions, got {len(a)}")
        if self.k == 0:
            return o.copy()
        # padded[k + t] = o_t, padded[j < k] = o_0; acts[k + t] = a_{t-1}, acts[j <= k] = 0
        padded = np.concatenate([np.repeat(o[:1], self.k, axis=0), o]) if T else o
        acts = np.concatenate([np.zeros((self.k + 1, self.act_dim), np.float32), a[: max(T - 1, 0)]])
        cols = [padded[self.k - j : self.k - j + T] for j in range(self.k + 1)]
        cols += [acts[self.k + 1 - j : self.k + 1 - j + T] for j in range(1, self.k + 1)]
        return np.concatenate(cols, axis=1).astype(np.float32)

    def transitions(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray,
                    episode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features of ``obs`` and ``next_obs`` of contiguous transitions (one or more
        episodes in order, each one's steps consecutive; ``episode`` ids mark them)."""
        obs, next_obs = np.asarray(obs, np.float32), np.asarray(next_obs, np.float32)
        actions, episode = np.asarray(actions, np.float32), np.asarray(episode)
        f, nf = np.zeros((len(obs), self.feature_dim), np.float32), np.zeros((len(obs), self.feature_dim), np.float32)
        if not len(obs):
            return f, nf
        starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
        for s, e in zip(starts, np.r_[starts[1:], len(obs)]):
            states = np.concatenate([obs[s:e], next_obs[e - 1 : e]])
            feats = self.episode_features(states, actions[s:e])
            f[s:e], nf[s:e] = feats[:-1], feats[1:]
        return f, nf

    def buffer(self) -> HistoryBuffer:
        return HistoryBuffer(self)

    def wrap(self, env: gym.Env) -> gym.Env:
        """``env`` whose observations are these features (``env`` itself when k = 0)."""
        return env if self.k == 0 else HistoryObservation(env, self.k)

    def to_dict(self) -> dict:
        return {"k": self.k, "obs_dim": self.obs_dim, "act_dim": self.act_dim}

    @classmethod
    def from_dict(cls, d: dict | None, obs_dim: int | None = None, act_dim: int | None = None) -> History:
        """From a checkpoint's ``history`` entry; an older checkpoint without one is k = 0."""
        if d is None:
            if obs_dim is None or act_dim is None:
                raise ValueError("a checkpoint without a history entry needs its obs/act sizes")
            return cls(0, int(obs_dim), int(act_dim))
        return cls(int(d["k"]), int(d["obs_dim"]), int(d["act_dim"]))

    def require(self, other: History, what: str = "this policy") -> None:
        """Raise ``HistoryMismatch`` unless ``other`` is the same history."""
        if other != self:
            raise HistoryMismatch(
                f"{what} was trained with history k={other.k} (obs {other.obs_dim}, actions "
                f"{other.act_dim}) but is flown with k={self.k} (obs {self.obs_dim}, actions "
                f"{self.act_dim}); retrain, or fly it with --history {other.k}")


class HistoryBuffer:
    """The features of the current state, kept one step at a time (``History``'s order and fill
    rule): ``reset(o_0)`` at an episode's start, then ``step(a_t, o_{t+1})`` after every step."""

    def __init__(self, history: History):
        self.history = history
        self._obs: np.ndarray | None = None  # [k + 1, obs_dim], newest first
        self._act = np.zeros((history.k, history.act_dim), np.float32)  # newest first

    @property
    def started(self) -> bool:
        return self._obs is not None

    def reset(self, obs: np.ndarray) -> np.ndarray:
        o = _vector(obs, self.history.obs_dim, "observation")
        self._obs = np.repeat(o[None], self.history.k + 1, axis=0)
        self._act[:] = 0.0
        return self.features()

    def step(self, action: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("HistoryBuffer.step before reset")
        a = _vector(action, self.history.act_dim, "action")
        o = _vector(next_obs, self.history.obs_dim, "observation")
        if self.history.k:
            self._obs[1:] = self._obs[:-1].copy()
            self._act[1:] = self._act[:-1].copy()
            self._act[0] = a
        self._obs[0] = o
        return self.features()

    def features(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("HistoryBuffer.features before reset")
        return np.concatenate([self._obs.reshape(-1), self._act.reshape(-1)]).astype(np.float32)


def _vector(x, n: int, what: str) -> np.ndarray:
    v = np.asarray(x, np.float32).reshape(-1)
    if v.shape != (n,):
        raise ValueError(f"{what} of size {v.size}, expected {n}")
    return v


class HistoryObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A gymnasium env whose observation is ``History(k)``'s features of the wrapped env's.

    Bounds: the wrapped observation's bounds repeated ``k + 1`` times, then the action
    bounds ``k`` times. The action recorded is the one passed to ``step``, clipped to the
    action space (what the env executes).
    """

    def __init__(self, env: gym.Env, k: int):
        gym.utils.RecordConstructorArgs.__init__(self, k=k)
        gym.Wrapper.__init__(self, env)
        obs_space, act_space = env.observation_space, env.action_space
        if not (isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)
                and len(obs_space.shape) == 1 and len(act_space.shape) == 1):
            raise ValueError("observation history needs flat Box observation and action spaces")
        self.history = History.of(env, k)
        self.buffer = HistoryBuffer(self.history)
        low = np.concatenate([np.tile(obs_space.low, k + 1), np.tile(act_space.low, k)]).astype(np.float32)
        high = np.concatenate([np.tile(obs_space.high, k + 1), np.tile(act_space.high, k)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self.buffer.reset(obs), info

    def step(self, action):
        a = np.clip(np.asarray(action, np.float32), self.env.action_space.low, self.env.action_space.high)
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.buffer.step(a, obs), reward, terminated, truncated, info


class HistoryPolicy:
    """A learner trained on ``history``'s features, flying a bare env: it keeps the buffer
    itself and records its own actions (``evaluate(bare_env, HistoryPolicy(bc, h))``).

    ``act`` takes the bare observation. Call ``reset`` at each episode's start (``evaluate``
    does); the first ``act`` after it starts the buffer. When someone else executes another
    action (a take-over), call ``executed(action)`` after ``act`` to record that one instead.
    """

    def __init__(self, learner, history: History):
        self.learner, self.history = learner, history
        self.buffer = HistoryBuffer(history)
        self._last: np.ndarray | None = None
        self._new = True

    def reset(self, seed: int | None = None) -> None:
        self._new, self._last = True, None

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self._new or self._last is None:
            feats = self.buffer.reset(obs)
            self._new = False
        else:
            feats = self.buffer.step(self._last, obs)
        self._last = np.asarray(self.learner.act(feats), np.float32)
        return self._last

    def executed(self, action: np.ndarray) -> None:
        self._last = np.asarray(action, np.float32)


class CurrentObservation:
    """A pilot or simulated person that sees only the current observation, driven from
    history features (the person looks at the screen; the history is the learner's)."""

    def __init__(self, pilot, history: History):
        self.pilot, self.history = pilot, history

    def __getattr__(self, name):
        return getattr(self.pilot, name)

    def act(self, features: np.ndarray) -> np.ndarray:
        return self.pilot.act(self.history.current(features))

    def supervise(self, features: np.ndarray, proposal: np.ndarray):
        return self.pilot.supervise(self.history.current(features), proposal)
