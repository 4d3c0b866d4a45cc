"""Transitions recorded from a pilot, a simulated human or a person, in arrays."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np


@dataclass
class Transitions:
    """Contiguous transitions; ``done`` is *terminated* (truncation is not a terminal state)."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray
    truncated: np.ndarray
    episode: np.ndarray
    """Episode index of each transition (0-based within this set)."""
    human: np.ndarray
    """True where the human (pilot) was in control: only those count as human samples."""

    def __len__(self) -> int:
        return len(self.obs)

    @property
    def human_samples(self) -> int:
        return int(self.human.sum())

    def only_human(self) -> Transitions:
        return self.select(self.human)

    def select(self, mask: np.ndarray) -> Transitions:
        return Transitions(**{k: v[mask] for k, v in vars(self).items()})

    @classmethod
    def concat(cls, parts: list[Transitions]) -> Transitions:
        if not parts:
            raise ValueError("nothing to concatenate")
        out, offset = {}, 0
        episodes = []
        for p in parts:
            episodes.append(p.episode + offset)
            offset += int(p.episode.max()) + 1 if len(p) else 0
        for k in vars(parts[0]):
            out[k] = np.concatenate([getattr(p, k) for p in parts]) if k != "episode" else np.concatenate(episodes)
        return cls(**out)


class _Recorder:
    def __init__(self):
        self.rows: dict[str, list] = {k: [] for k in Transitions.__dataclass_fields__}

    def add(self, obs, action, reward, next_obs, terminated, truncated, episode, human) -> None:
        for k, v in zip(self.rows, (obs, action, reward, next_obs, terminated, truncated, episode, human)):
            self.rows[k].append(v)

    def result(self) -> Transitions:
        r = self.rows
        return Transitions(
            obs=np.asarray(r["obs"], np.float32), action=np.asarray(r["action"], np.float32),
            reward=np.asarray(r["reward"], np.float32), next_obs=np.asarray(r["next_obs"], np.float32),
            done=np.asarray(r["done"], np.float32), truncated=np.asarray(r["truncated"], bool),
            episode=np.asarray(r["episode"], np.int64), human=np.asarray(r["human"], bool),
        )


def collect(env: gym.Env, pilot, episodes: int, seed: int = 0) -> tuple[Transitions, list[dict]]:
    """Record ``episodes`` demonstrations of ``pilot`` (episode i seeded ``seed + i``).

    Returns the transitions and each episode's summary (return, length, success).
    """
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    rec, summaries = _Recorder(), []
    act = pilot.act if hasattr(pilot, "act") else pilot
    for ep in range(episodes):
        if hasattr(pilot, "reset"):
            pilot.reset()
        obs, info = env.reset(seed=seed + ep)
        ret, n = 0.0, 0
        while True:
            action = np.asarray(act(obs), np.float32)
            nxt, reward, term, trunc, info = env.step(action)
            rec.add(obs, action, reward, nxt, float(term), trunc, ep, True)
            ret += float(reward)
            n += 1
            obs = nxt
            if term or trunc:
                break
        summaries.append({"return": ret, "length": n, "success": bool(info.get("success", False))})
    return rec.result(), summaries


def with_history(t: Transitions, history) -> Transitions:
    """``t`` with ``history``'s features as ``obs`` and ``next_obs`` (``history.py``); each
    episode's steps must be contiguous and complete from its start (as ``collect`` records
    them). With k = 0, ``t`` itself."""
    if history.k == 0:
        return t
    if t.obs.shape[1] != history.obs_dim:
        raise ValueError(f"transitions of observation size {t.obs.shape[1]}, history is for {history.obs_dim}")
    obs, next_obs = history.transitions(t.obs, t.action, t.next_obs, t.episode)
    return Transitions(**{**vars(t), "obs": obs, "next_obs": next_obs})
