"""What every export reads: a run's completed episodes as whole arrays, with their labels and
the observation and MuJoCo state each ended in.

An episode of N steps has N+1 observations and states: the one each step was taken from (the
store's steps) and the one after the last step (``Episode.final_obs`` / ``final_mj_state``,
kept from migration 0006 on). For an episode recorded before that, the last one is recomputed by
replaying the episode from its seed with its actions (``col_core.envs.quadrotor.state.replay``),
which is exact: every replayed state is checked against the stored one, bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import col_core  # noqa: F401  (registers the envs)
from col_core import vocab
from col_core.envs.quadrotor.state import replay

from app.store import Store, StoreError
from app.store.rows import EpisodeWithVotes, LabelWithUser, RunRow

#: The outcomes of an episode that ran to its end (a landing, a miss, the time limit): only these
#: are exported; "aborted" (reset by hand) and "interrupted" (a crash) ones ended without either.
COMPLETE = (vocab.Outcome.LANDED.value, vocab.Outcome.MISSED.value, vocab.Outcome.TIMEOUT.value)
MODES = vocab.values(vocab.Modality)
"""A mode's code in the exports' per-step ``mode`` column is its index here."""
LABEL_SOURCES = vocab.values(vocab.LabelSource)
LABELS = vocab.values(vocab.Label)


class DatasetExists(ValueError):
    """An export's target is taken (pass ``overwrite`` to replace it)."""


@dataclass
class EpisodeExport:
    """One completed episode: the store's row, its step columns (``Store.episode_columns``),
    the observation and state after its last step, and its labels."""

    row: EpisodeWithVotes
    columns: dict[str, np.ndarray]
    final_obs: np.ndarray
    final_mj_state: np.ndarray
    labels: list[LabelWithUser] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.columns["t"])

    @property
    def observations(self) -> np.ndarray:
        """float32[N+1, 15]: the observation of every step, then the last one."""
        return np.vstack([self.columns["obs"], self.final_obs[None]])

    @property
    def mj_states(self) -> np.ndarray:
        """float64[N+1, S]: the state of every step, then the last one."""
        return np.vstack([self.columns["mj_state"], self.final_mj_state[None]])

    @staticmethod
    def label_keys() -> list[str]:
        return [f"{s}_{lab}" for s in LABEL_SOURCES for lab in LABELS]

    def label_counts(self) -> dict[str, np.ndarray]:
        """``{"<source>_<label>": int32[N]}``: how many stored labels of each source and kind cover
        each step (a label covers t_start..t_end inclusive)."""
        out = {k: np.zeros(len(self), np.int32) for k in self.label_keys()}
        for lab in self.labels:
            out[f"{lab.source}_{lab.label}"][lab.t_start : lab.t_end + 1] += 1
        return out


@dataclass
class RunExport:
    run: RunRow
    episodes: list[EpisodeExport]

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The env's settings of the run (the sim records gusts on or off in the run's config)."""
        return {"gusts": bool(self.run.config.get("gusts", True))}

    @property
    def steps(self) -> int:
        return sum(len(e) for e in self.episodes)


def read_run(store: Store, run_id: int, modes: Sequence[str] | None = None) -> RunExport:
    """A run's completed episodes (of ``modes``, default all) in index order, ready to export."""
    run = store.get_run(run_id)
    if run is None:
        raise StoreError(f"no run {run_id}")
    bad = sorted(set(modes or ()) - set(MODES))
    if bad:
        raise ValueError(f"unknown modes {bad}; choose from {', '.join(MODES)}")
    rows = [e for e in store.episodes(run_id)
            if e.outcome in COMPLETE and e.n_steps > 0 and (not modes or e.mode in modes)]  # fmt: skip
    finals = store.final_states(run_id)
    labels: dict[int, list[LabelWithUser]] = {}
    for lab in store.labels_for_run(run_id):
        labels.setdefault(lab.episode_id, []).append(lab)
    columns = dict(store.episode_columns(run_id, [e.id for e in rows]))
    out = RunExport(run, [])
    env = None
    for e in rows:
        cols = columns[e.id]
        if len(cols["t"]) != e.n_steps or not np.array_equal(cols["t"], np.arange(e.n_steps)):
            raise StoreError(f"episode {e.id} has {len(cols['t'])} stored steps of {e.n_steps}: not exported")
        obs, state = finals.get(e.id, (None, None))
        if obs is not None and state is None and cols["mj_state"].shape[1] == 0:
            state = np.empty(0)  # imported from a dataset without MuJoCo states: nothing to replay
        if obs is None or state is None:
            env = env or gym.make(run.env_id, **out.env_kwargs)
            obs_all, states = replay(env, e.seed, cols["action"], cols["mj_state"])
            obs, state = obs_all[-1], states[-1]
        out.episodes.append(EpisodeExport(e, cols, obs, state, labels.get(e.id, [])))
    return out


def transitions(data: RunExport):
    """The exported episodes as ``Transitions`` (what ``col_core.learn.datasets.minari_transitions``
    reads back from a Minari export of them): the same arrays, so the same training."""
    from col_core.learn.demos import Transitions

    parts = []
    for i, ep in enumerate(data.episodes):
        c, n = ep.columns, len(ep)
        parts.append(Transitions(
            obs=c["obs"], action=c["action"], reward=c["reward"].astype(np.float32), next_obs=ep.observations[1:],
            done=c["terminated"].astype(np.float32), truncated=c["truncated"], episode=np.full(n, i, np.int64),
            human=c["human"],
        ))  # fmt: skip
    return Transitions.concat(parts)
