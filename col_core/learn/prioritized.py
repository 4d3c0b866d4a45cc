"""Proportional prioritized replay (Schaul et al. 2015) for the CoL+PER ablation (SPEC §4).

One buffer holds the expert and the agent transitions, with the DDPGfD expert bonus; it stores
and samples like the buffers of ``col_core.learn.buffers`` (same ``TransitionStore``, same
checks, the one ``Batch`` type) and adds importance weights and the slots to re-prioritise.
``SumTree`` is its vectorised sum tree.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from col_core.learn.buffers import TransitionStore, _as_array, _check_transitions, _one_transition, _positive_int
from col_core.learn.types import Batch


class SumTree:
    """A binary sum-tree over ``capacity`` non-negative leaves, vectorised over batches.

    Stored as one array of size ``2 * P`` (P = capacity rounded up to a power of two): node 1 is
    the root, node k has children 2k and 2k+1, leaves sit at ``P + i``; padding leaves stay 0.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = _positive_int("capacity", capacity)
        self._n_leaves = 1 << (self.capacity - 1).bit_length()
        self._depth = self._n_leaves.bit_length() - 1
        # float64: the root is a sum of up to 5e5 terms and descent subtracts from it repeatedly.
        self._tree = np.zeros(2 * self._n_leaves, np.float64)

    @property
    def total(self) -> float:
        """Sum of all leaves."""
        return float(self._tree[1])

    def get(self, indices) -> np.ndarray:
        """Leaf values at ``indices``."""
        return self._tree[self._n_leaves + np.asarray(indices, np.int64)]

    def leaves(self) -> np.ndarray:
        """A copy of all ``capacity`` leaf values."""
        return self._tree[self._n_leaves: self._n_leaves + self.capacity].copy()

    def update(self, indices, values) -> None:
        """Set leaves ``indices`` to ``values``; with repeated indices the last value wins.

        Parents are recomputed from their children (not adjusted by deltas), level by level, so
        rounding errors never accumulate over millions of updates.
        """
        idx, vals = np.asarray(indices, np.int64).reshape(-1), np.asarray(values, np.float64).reshape(-1)
        if idx.shape != vals.shape:
            raise ValueError(f"{idx.size} indices but {vals.size} values")
        if idx.size == 0:
            return
        if idx.min() < 0 or idx.max() >= self.capacity:
            raise ValueError(f"indices must lie in [0, {self.capacity})")
        if not (np.isfinite(vals).all() and (vals >= 0).all()):
            raise ValueError("sum-tree values must be finite and >= 0")
        # numpy leaves the winner of a repeated fancy-index assignment unspecified: keep the last.
        uniq, first_in_reversed = np.unique(idx[::-1], return_index=True)
        node = uniq + self._n_leaves
        self._tree[node] = vals[::-1][first_in_reversed]
        for _ in range(self._depth):
            node = node >> 1
            node = node[np.r_[True, node[1:] != node[:-1]]]  # sorted, so an O(n) dedupe
            self._tree[node] = self._tree[2 * node] + self._tree[2 * node + 1]

    def set_all(self, values) -> None:
        """Replace every leaf (missing trailing ones become 0) and rebuild the tree."""
        vals = np.asarray(values, np.float64).reshape(-1)
        if vals.size > self.capacity or not (np.isfinite(vals).all() and (vals >= 0).all()):
            raise ValueError(f"need at most {self.capacity} finite values >= 0")
        self._tree[:] = 0.0
        self._tree[self._n_leaves: self._n_leaves + vals.size] = vals
        lo = self._n_leaves
        while lo > 1:
            lo //= 2
            self._tree[lo: 2 * lo] = self._tree[2 * lo: 4 * lo: 2] + self._tree[2 * lo + 1: 4 * lo: 2]

    def find(self, u) -> np.ndarray:
        """Leaf index i for each prefix-sum target u (sum of leaves before i <= u < ... through i).

        One loop over tree levels, vectorised over the targets.
        """
        u = np.array(u, np.float64).reshape(-1)
        node = np.ones(u.size, np.int64)
        for _ in range(self._depth):
            left = 2 * node
            left_sum = self._tree[left]
            # Only go right where the right subtree has mass: rounding can push u to the very
            # total, and that must never land on an empty slot or a padding leaf.
            right = (u >= left_sum) & (self._tree[left + 1] > 0.0)
            u = np.where(right, u - left_sum, u)
            node = left + right
        return node - self._n_leaves


class PrioritizedReplay(TransitionStore):
    """Proportional prioritized replay (Schaul et al. 2015) over expert and agent data: CoL+PER.

    Layout (why): expert transitions occupy a permanent region at the front, slots [0, E); agent
    transitions live in a FIFO ring over [E, capacity). A contiguous expert region makes "never
    evict expert data" a matter of where the ring starts, so agent writes stay one vectorised
    modulo, whereas a ring that skips scattered protected slots would have to search for free
    slots on every add. Expert data added during training (interventions) extend the region at
    its boundary, displacing the agent transitions stored there (the oldest ones until the ring
    has wrapped); the agent ring shrinks accordingly. Filled slots are always [0, len).

    Priorities follow DDPGfD: p_i = |delta_i| + eps + eps_d * [i is expert]; P(i) = p_i^alpha /
    sum_k p_k^alpha; new transitions get the largest priority seen so far, so each is replayed at
    least once soon. Sampling is stratified: [0, total) is cut into n equal ranges with one draw
    in each. Importance weights w_i = (N * P(i))^-beta are divided by the batch maximum (max
    weight 1); beta is annealed from beta0 to 1 by the trainer (``anneal`` or the ``beta`` setter).

    Args:
        capacity: Total slots, expert plus agent.
        obs_dim: Observation size.
        act_dim: Action size.
        alpha: Priority exponent (0 = uniform).
        beta0: Initial importance-sampling exponent.
        eps: Small constant so no transition's priority reaches zero.
        eps_d: Priority bonus of expert transitions (DDPGfD's epsilon_D).
        seed: Seed of the buffer's own sampling Generator.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, alpha: float = 0.6, beta0: float = 0.4,
                 eps: float = 1e-6, eps_d: float = 1.0, seed: int | None = None) -> None:
        super().__init__(capacity, obs_dim, act_dim, seed)
        if not (math.isfinite(alpha) and alpha >= 0.0):
            raise ValueError(f"alpha must be >= 0, got {alpha!r}")
        if not (math.isfinite(eps) and eps > 0.0):
            raise ValueError(f"eps must be > 0, got {eps!r}")
        if not (math.isfinite(eps_d) and eps_d >= 0.0):
            raise ValueError(f"eps_d must be >= 0, got {eps_d!r}")
        self.alpha, self.eps, self.eps_d = float(alpha), float(eps), float(eps_d)
        self.beta0 = self._check_beta(beta0)
        self._beta = self.beta0
        self._tree = SumTree(self._capacity)
        self._n_expert = 0  # expert region is [0, _n_expert)
        self._n_agent = 0  # filled agent slots are [_n_expert, _n_expert + _n_agent)
        self._ptr = 0  # next agent slot, in [_n_expert, capacity)
        self._max_priority = 1.0

    @staticmethod
    def _check_beta(beta: float) -> float:
        if not 0.0 <= float(beta) <= 1.0:
            raise ValueError(f"beta must lie in [0, 1], got {beta!r}")
        return float(beta)

    @property
    def beta(self) -> float:
        """Current importance-sampling exponent."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = self._check_beta(value)

    def anneal(self, fraction: float) -> None:
        """Set beta = beta0 + fraction * (1 - beta0), fraction (of training done) clipped to [0, 1]."""
        self._beta = self.beta0 + min(max(float(fraction), 0.0), 1.0) * (1.0 - self.beta0)

    @property
    def n_expert(self) -> int:
        """Number of (permanent) expert transitions."""
        return self._n_expert

    def add(self, obs, action, reward, next_obs, done, expert: bool = False) -> None:
        """Store one transition; ``expert=True`` puts it in the permanent expert region."""
        self.add_batch(*_one_transition(self.obs_dim, self.act_dim, obs, action, reward, next_obs, done),
                       expert=expert)

    def add_batch(self, obs, action, reward, next_obs, done, expert: bool = False) -> None:
        """Store n transitions at the current maximum priority.

        Agent transitions beyond the ring's size keep only the newest ones.

        Raises:
            ValueError: on bad data, or when the expert region would fill the whole buffer.
        """
        data = _check_transitions(self.obs_dim, self.act_dim, obs, action, reward, next_obs, done)
        if len(data[0]) == 0:
            return
        slots = self._place_expert(len(data[0])) if expert else self._place_agent(len(data[0]))
        data = tuple(x[-len(slots):] for x in data)
        self._write(slots, data)
        self._tree.update(slots, np.full(len(slots), self._max_priority ** self.alpha))
        self._size = self._n_expert + self._n_agent

    def _place_agent(self, n: int) -> np.ndarray:
        region = self._capacity - self._n_expert
        if region == 0:
            raise ValueError("the buffer is full of expert transitions; no room for agent ones")
        if n > region:  # skip the ones overwritten within this call, as n single adds would
            self._ptr = self._n_expert + (self._ptr - self._n_expert + n - region) % region
            n = region
        slots = self._n_expert + (self._ptr - self._n_expert + np.arange(n)) % region
        self._ptr = self._n_expert + (self._ptr - self._n_expert + n) % region
        self._n_agent = min(self._n_agent + n, region)
        return slots

    def _place_expert(self, n: int) -> np.ndarray:
        e = self._n_expert
        if e + n >= self._capacity:
            raise ValueError(f"{e + n} expert transitions would leave no room for agent data "
                             f"(capacity {self._capacity})")
        # Agent data fill [e, e + n_agent) whether or not the ring wrapped; the first n of those
        # are displaced. The write pointer moves past the new boundary if it pointed inside it.
        self._n_agent -= min(n, self._n_agent)
        self._ptr = max(self._ptr, e + n)
        self._n_expert = e + n
        return np.arange(e, e + n)

    def _is_expert(self, idx: np.ndarray) -> np.ndarray:
        return idx < self._n_expert

    def sample(self, n: int) -> Batch:
        """Draw ``n`` transitions proportionally to priority^alpha (stratified).

        Returns:
            A Batch whose ``weights`` are the normalised importance weights and ``indices`` the
            slots, to pass back to ``update_priorities``.

        Raises:
            ValueError: if ``n`` is not a positive integer or the buffer is empty.
        """
        n = self._check_n(n)
        total = self._tree.total
        idx = self._tree.find((np.arange(n) + self._rng.random(n)) * (total / n))
        prob = self._tree.get(idx) / total
        w = (self._size * prob) ** -self._beta
        return self._batch(idx, weights=(w / w.max()).astype(np.float32))

    def update_priorities(self, indices, td_errors) -> None:
        """Set the priorities of sampled slots from their TD errors (|delta| + eps (+ eps_d)).

        Raises:
            ValueError: on slots outside [0, len), a length mismatch, or non-finite errors.
        """
        idx = self._check_indices(indices)
        td = _as_array(td_errors, "td_errors", np.float64)
        if td.size != idx.size or td.ndim > 2 or (td.ndim == 2 and td.shape[1] != 1):
            raise ValueError(f"td_errors must have shape ({idx.size},), got {td.shape}")
        td = td.reshape(-1)
        if not np.isfinite(td).all():
            raise ValueError("td_errors contains NaN or inf")
        prio = np.abs(td) + self.eps + self.eps_d * (idx < self._n_expert)
        if prio.size:
            self._max_priority = max(self._max_priority, float(prio.max()))
        self._tree.update(idx, prio ** self.alpha)

    def priorities(self) -> np.ndarray:
        """Stored values p_i^alpha of the filled slots [0, len)."""
        return self._tree.leaves()[: self._size]

    def state_dict(self) -> dict[str, Any]:
        """Arrays, priorities, region bookkeeping, beta and Generator state, for checkpointing."""
        return {**self._base_state(), "priorities": self.priorities(), "n_expert": self._n_expert,
                "n_agent": self._n_agent, "ptr": self._ptr, "max_priority": self._max_priority,
                "beta": self._beta}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict()``; the capacity must match."""
        if int(state["capacity"]) != self._capacity:
            raise ValueError(f"state capacity {state['capacity']} != buffer capacity {self._capacity}")
        if int(state["n_expert"]) + int(state["n_agent"]) != int(state["size"]):
            raise ValueError("state's n_expert + n_agent != size")
        if np.asarray(state["priorities"]).shape != (int(state["size"]),):
            raise ValueError("state's priorities must hold one value per stored transition")
        self._load_base(state)
        self._tree.set_all(state["priorities"])
        self._n_expert, self._n_agent = int(state["n_expert"]), int(state["n_agent"])
        self._ptr, self._max_priority = int(state["ptr"]), float(state["max_priority"])
        self.beta = state["beta"]
