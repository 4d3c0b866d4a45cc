"""What every learner of the core is (``Algorithm``), and what one update hands back (``Metrics``).

BC, CoL and DDPG (and the offline cycle's and the live worker's learners built on them) share one
shape: ``act(obs)`` for flying, ``update(batch) -> Metrics`` for one gradient step, and
``state_dict`` / ``load_state_dict`` / ``from_state_dict`` for the one checkpoint format
(``checkpoint.py``). ``update``'s per-sample TD errors (the learners with a critic) come back
with its metrics, for prioritised replay, instead of as an attribute left on the learner.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from col_core.learn.types import Batch


class Metrics(dict):
    """One update's float metrics by name (a plain ``dict[str, float]`` to every caller), with
    ``td_errors``: the batch's per-sample TD errors ``[B]`` (detached), or None for a learner
    without a critic."""

    def __init__(self, values: dict[str, float] | None = None, td_errors: torch.Tensor | None = None):
        super().__init__(values or {})
        self.td_errors = td_errors


@runtime_checkable
class Algorithm(Protocol):
    """A learner: flies, updates on batches, saves and restores itself."""

    obs_dim: int
    act_dim: int
    updates: int
    config: Any

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action for one observation (float32, in [-1, 1])."""

    def update(self, batch: Batch) -> Metrics:
        """One gradient step on ``batch``."""

    def state_dict(self) -> dict:
        """Everything to resume: ``algo``, ``config``, sizes, networks, optimisers, ``updates``."""

    def load_state_dict(self, state: dict) -> None:
        """Restore what ``state_dict`` wrote (the sizes must match)."""


def from_state_dict(cls, state: dict, config_cls):
    """A learner of class ``cls`` rebuilt from its ``state_dict`` (sizes and config from it)."""
    from col_core.learn.checkpoint import config_from_dict

    learner = cls(int(state["obs_dim"]), int(state["act_dim"]), config_from_dict(config_cls, state["config"]))
    learner.load_state_dict(state)
    return learner
