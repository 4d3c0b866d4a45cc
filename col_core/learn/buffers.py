"""Replay buffers for the Cycle-of-Learning actor-critic (SPEC §4).

CoL keeps two stores: a *permanent* expert buffer ``R_E`` (demonstrations, later also the human's
interventions) and a FIFO agent buffer ``R`` (memory 5e5). Buffers here only store and sample;
mixing the two (pre-training samples ``R_E`` only, afterwards 25% expert / 75% agent) is the job
of the small ``MixedSampler``. The CoL+PER ablation's ``PrioritizedReplay`` (one proportional
prioritized buffer holding both kinds) is built on the same ``TransitionStore`` in
``col_core.learn.prioritized``.

Every buffer samples with its own seeded ``np.random.Generator`` and yields the one ``Batch`` type
(``col_core.learn.types``), so runs are reproducible and the losses need no second code path.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch

from col_core.learn.types import Batch, make_batch

_FIELDS = ("obs", "action", "reward", "next_obs", "done")


# ----------------------------------------------------------------------------- input checks


def _positive_int(name: str, value: Any) -> int:
    """Return ``value`` as an int > 0; integral floats (a config's ``5e5``) are accepted."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if not math.isfinite(value) or value != int(value) or int(value) <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _as_array(x: Any, name: str, dtype=np.float32) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numeric: {err}") from None


def _check_transitions(obs_dim: int, act_dim: int, obs, action, reward, next_obs, done) -> tuple[np.ndarray, ...]:
    """Coerce n transitions to float32 arrays [n, obs_dim], [n, act_dim], [n], [n, obs_dim], [n]."""
    o = _as_array(obs, "obs")
    if o.ndim != 2 or o.shape[1] != obs_dim:
        raise ValueError(f"obs must have shape (n, {obs_dim}), got {o.shape}")
    n = o.shape[0]
    a, no = _as_array(action, "action"), _as_array(next_obs, "next_obs")
    if a.shape != (n, act_dim):
        raise ValueError(f"action must have shape ({n}, {act_dim}), got {a.shape}")
    if no.shape != (n, obs_dim):
        raise ValueError(f"next_obs must have shape ({n}, {obs_dim}), got {no.shape}")
    r, d = _as_array(reward, "reward"), _as_array(done, "done")
    for name, arr in (("reward", r), ("done", d)):
        if arr.shape not in ((n,), (n, 1)):
            raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    r, d = r.reshape(n), d.reshape(n)
    for name, arr in (("obs", o), ("action", a), ("reward", r), ("next_obs", no)):
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or inf")
    # done is a termination flag (Batch docs): anything but 0/1 is a caller bug, not data.
    if not ((d == 0.0) | (d == 1.0)).all():
        raise ValueError("done must be 0 or 1 (termination flag)")
    return o, a, r, no, d


def _one_transition(obs_dim: int, act_dim: int, obs, action, reward, next_obs, done) -> tuple[np.ndarray, ...]:
    """Check one transition's shapes and lift it to a batch of one."""
    vectors = {"obs": (obs, obs_dim), "action": (action, act_dim), "next_obs": (next_obs, obs_dim)}
    out = {}
    for name, (x, dim) in vectors.items():
        out[name] = _as_array(x, name)
        if out[name].shape != (dim,):
            raise ValueError(f"{name} must have shape ({dim},), got {out[name].shape}")
        out[name] = out[name][None]
    for name, x in (("reward", reward), ("done", done)):
        out[name] = _as_array(x, name)
        if out[name].size != 1:
            raise ValueError(f"{name} must be a scalar, got shape {out[name].shape}")
        out[name] = out[name].reshape(1)
    return tuple(out[f] for f in _FIELDS)


# ----------------------------------------------------------------------------- shared storage


class TransitionStore:
    """Preallocated float32 transition arrays, a size, and the sampling Generator (not a buffer by
    itself): the base of the buffers here and of ``prioritized.PrioritizedReplay``."""

    def __init__(self, capacity: Any, obs_dim: Any, act_dim: Any, seed: int | None) -> None:
        self.obs_dim = _positive_int("obs_dim", obs_dim)
        self.act_dim = _positive_int("act_dim", act_dim)
        self._rng = np.random.default_rng(seed)
        self._size = 0
        self._arrays: dict[str, np.ndarray] = {}
        self._alloc(_positive_int("capacity", capacity))

    def _alloc(self, capacity: int) -> None:
        """(Re)allocate the arrays with ``capacity`` rows, keeping the first ``_size`` rows."""
        shapes = {"obs": (self.obs_dim,), "action": (self.act_dim,), "reward": (),
                  "next_obs": (self.obs_dim,), "done": ()}
        new = {k: np.zeros((capacity, *s), np.float32) for k, s in shapes.items()}
        for k, old in self._arrays.items():
            new[k][: self._size] = old[: self._size]
        self._arrays, self._capacity = new, capacity

    @property
    def capacity(self) -> int:
        """Number of rows currently allocated."""
        return self._capacity

    def __len__(self) -> int:
        return self._size

    def _write(self, slots, data: tuple[np.ndarray, ...]) -> None:
        for k, values in zip(_FIELDS, data):
            self._arrays[k][slots] = values

    def add(self, obs, action, reward, next_obs, done) -> None:
        """Store one transition (obs [obs_dim], action [act_dim], scalar reward and done)."""
        self.add_batch(*_one_transition(self.obs_dim, self.act_dim, obs, action, reward, next_obs, done))

    def _check_n(self, n: Any) -> int:
        n = _positive_int("n", n)
        if self._size == 0:
            raise ValueError(f"cannot sample from an empty {type(self).__name__}")
        return n

    def _check_indices(self, indices: Any) -> np.ndarray:
        idx = indices.detach().cpu().numpy() if isinstance(indices, torch.Tensor) else np.asarray(indices)
        if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
            raise ValueError(f"indices must be a 1-D integer array, got shape {idx.shape} dtype {idx.dtype}")
        idx = idx.astype(np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self._size):
            raise ValueError(f"indices must lie in [0, {self._size}), got [{idx.min()}, {idx.max()}]")
        return idx

    def _is_expert(self, idx: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _batch(self, idx: np.ndarray, weights: np.ndarray | None = None) -> Batch:
        a = self._arrays
        return make_batch(a["obs"][idx], a["action"][idx], a["reward"][idx], a["next_obs"][idx], a["done"][idx],
                          is_expert=self._is_expert(idx), weights=weights, indices=idx)

    def sample(self, n: int) -> Batch:
        """Draw ``n`` transitions uniformly with replacement.

        Raises:
            ValueError: if ``n`` is not a positive integer or the buffer is empty.
        """
        n = self._check_n(n)
        return self._batch(self._rng.integers(0, self._size, n))

    def sample_indices(self, indices) -> Batch:
        """Return the transitions stored at the given slots (weights one)."""
        return self._batch(self._check_indices(indices))

    def _base_state(self) -> dict[str, Any]:
        # Only the filled rows [0, size) are saved: every buffer here keeps its data contiguous there.
        state = {k: v[: self._size].copy() for k, v in self._arrays.items()}
        state.update(size=self._size, capacity=self._capacity, obs_dim=self.obs_dim, act_dim=self.act_dim,
                     rng=copy.deepcopy(self._rng.bit_generator.state))
        return state

    def _load_base(self, state: dict[str, Any]) -> None:
        if (state["obs_dim"], state["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError(f"state has dims ({state['obs_dim']}, {state['act_dim']}), "
                             f"buffer has ({self.obs_dim}, {self.act_dim})")
        size = int(state["size"])
        if size > self._capacity:
            raise ValueError(f"state holds {size} transitions, capacity is {self._capacity}")
        data = _check_transitions(self.obs_dim, self.act_dim, *(state[k] for k in _FIELDS)) if size else None
        if data is not None and len(data[0]) != size:
            raise ValueError(f"state arrays hold {len(data[0])} rows, size says {size}")
        self._size = size
        if data is not None:
            self._write(slice(0, size), data)
        self._rng.bit_generator.state = copy.deepcopy(state["rng"])


# ----------------------------------------------------------------------------- uniform buffers


class ReplayBuffer(TransitionStore):
    """FIFO ring buffer of transitions: the agent buffer ``R`` of SPEC §4 (memory 5e5).

    Args:
        capacity: Maximum number of transitions; the oldest are overwritten first.
        obs_dim: Observation size.
        act_dim: Action size.
        seed: Seed of the buffer's own sampling Generator.
        expert: Mark every sample ``is_expert=True`` (a bounded expert store); default False.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, seed: int | None = None,
                 expert: bool = False) -> None:
        super().__init__(capacity, obs_dim, act_dim, seed)
        self.expert = bool(expert)
        self._ptr = 0  # next slot to write

    def add_batch(self, obs, action, reward, next_obs, done) -> None:
        """Store n transitions at once; with more than ``capacity`` only the newest are kept.

        Raises:
            ValueError: on wrong shapes, NaN/inf in the data, or ``done`` other than 0/1.
        """
        data = _check_transitions(self.obs_dim, self.act_dim, obs, action, reward, next_obs, done)
        n = len(data[0])
        if n == 0:
            return
        if n > self._capacity:
            # The older ones would be overwritten within this very call; skipping them (pointer
            # included) leaves exactly the layout that n single adds would.
            self._ptr = (self._ptr + n - self._capacity) % self._capacity
            data, n = tuple(x[-self._capacity:] for x in data), self._capacity
        self._write((self._ptr + np.arange(n)) % self._capacity, data)
        self._ptr = (self._ptr + n) % self._capacity
        self._size = min(self._size + n, self._capacity)

    def _is_expert(self, idx: np.ndarray) -> np.ndarray:
        return np.full(len(idx), self.expert)

    def state_dict(self) -> dict[str, Any]:
        """Arrays (filled rows), write pointer, size and Generator state, for checkpointing."""
        return {**self._base_state(), "ptr": self._ptr}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict()``; the capacity must match."""
        if int(state["capacity"]) != self._capacity:
            raise ValueError(f"state capacity {state['capacity']} != buffer capacity {self._capacity}")
        self._load_base(state)
        self._ptr = int(state["ptr"]) % self._capacity


class ExpertBuffer(TransitionStore):
    """The permanent expert buffer ``R_E`` (SPEC §4): nothing is ever evicted.

    Holds the demonstrations and, during training, the human's interventions. The arrays double
    when full, so appends stay amortised O(1). Samples are marked ``is_expert=True``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        seed: Seed of the buffer's own sampling Generator.
        initial_capacity: Rows allocated up front; the arrays double whenever they fill.
    """

    def __init__(self, obs_dim: int, act_dim: int, seed: int | None = None, initial_capacity: int = 8192) -> None:
        super().__init__(initial_capacity, obs_dim, act_dim, seed)

    def add_batch(self, obs, action, reward, next_obs, done) -> None:
        """Append n transitions, growing the arrays as needed.

        Raises:
            ValueError: on wrong shapes, NaN/inf in the data, or ``done`` other than 0/1.
        """
        data = _check_transitions(self.obs_dim, self.act_dim, obs, action, reward, next_obs, done)
        n = len(data[0])
        self._reserve(self._size + n)
        self._write(slice(self._size, self._size + n), data)
        self._size += n

    def _reserve(self, rows: int) -> None:
        new = self._capacity
        while new < rows:
            new *= 2
        if new != self._capacity:
            self._alloc(new)

    def _is_expert(self, idx: np.ndarray) -> np.ndarray:
        return np.ones(len(idx), dtype=bool)

    def state_dict(self) -> dict[str, Any]:
        """Arrays (filled rows), size and Generator state, for checkpointing."""
        return self._base_state()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict()``, growing the arrays if the saved buffer was larger."""
        self._reserve(int(state["size"]))
        self._load_base(state)


# ----------------------------------------------------------------------------- mixing


class MixedSampler:
    """Draw batches that mix the expert buffer ``R_E`` and the agent buffer ``R`` (SPEC §4).

    Args:
        expert: The permanent expert buffer.
        agent: The FIFO agent buffer.
        expert_fraction: Share of each batch drawn from ``expert`` (CoL: 0.25).
        fallback_to_expert: While ``agent`` is empty, draw the whole batch from ``expert`` (the
            pre-training phase, "Pre-training samples R_E only").

    Raises:
        ValueError: if ``expert_fraction`` is outside [0, 1].
    """

    def __init__(self, expert: ExpertBuffer, agent: ReplayBuffer, expert_fraction: float = 0.25,
                 fallback_to_expert: bool = True) -> None:
        if not 0.0 <= float(expert_fraction) <= 1.0:  # also rejects NaN
            raise ValueError(f"expert_fraction must lie in [0, 1], got {expert_fraction!r}")
        self.expert, self.agent = expert, agent
        self.expert_fraction, self.fallback_to_expert = float(expert_fraction), bool(fallback_to_expert)

    def sample(self, n: int) -> Batch:
        """Draw ``round(n * expert_fraction)`` expert and the rest agent transitions, expert first.

        ``indices`` are slots of the buffer each sample came from; ``is_expert`` tells which.

        Raises:
            ValueError: if a buffer that must supply samples is empty.
        """
        n = _positive_int("n", n)
        if len(self.agent) == 0 and self.fallback_to_expert:
            return self.expert.sample(n)
        n_expert = round(n * self.expert_fraction)
        parts = [buf.sample(k) for buf, k in ((self.expert, n_expert), (self.agent, n - n_expert)) if k > 0]
        return Batch(*(torch.cat(field) for field in zip(*parts)))
