"""The live run's checkpoint files: which history a run's policies use, and loading a version
for flying. The one format and loader is col_core's (``col_core.learn.checkpoint``); the sim,
the benchmarks and the tests take these names from the worker package."""

from __future__ import annotations

import os
import re
from typing import TYPE_CHECKING

from col_core.envs.quadrotor.landing import ACT_DIM, OBS_DIM  # the store's feed
from col_core.learn.checkpoint import actor_of, history_of, read_checkpoint, require_history
from col_core.learn.history import History
from col_core.learn.networks import Actor

if TYPE_CHECKING:
    from app.store.rows import RunRow

VERSION_FILE = re.compile(r"^v(\d+)\.pt$")
"""A published version's file name, ``v<version>.pt``."""
LEARNER_FILE = "learner.pt"
"""The actor-critic learner between two judged versions (version selection), for restarts."""


def run_history(run: RunRow | None) -> History:
    """The observation history of a run's policies: ``config["history"]`` as the run was created
    with it (``SimLoop._create_run``); k = 0 for a run created before history existed. The sim and
    the worker both take it from here, so one run has one k."""
    config = (run.config if run is not None else None) or {}
    return History(int(config.get("history", 0)), OBS_DIM, ACT_DIM)


def load_checkpoint(path: str | os.PathLike, history: History | None = None) -> tuple[Actor, dict]:
    """Rebuild the policy of a checkpoint file for flying.

    Args:
        path: a ``v<version>.pt`` file.
        history: the history the caller flies with; a file trained with another (other k, or
            other observation / action sizes) is refused with ``HistoryMismatch``. None: accept any.

    Returns:
        The actor (eval mode) and the metadata: everything in the file but the weights and the
        optimiser state (version, run_id, n_samples, last_step_id, data_time, time, ...), with
        ``"history"`` as a ``History``.

    Raises:
        CheckpointError (a ValueError): unreadable file, not a policy; HistoryMismatch (a
        ValueError): another history than ``history``.
    """
    state = read_checkpoint(path)
    got = require_history(state, history, f"checkpoint {path}") if history is not None else history_of(state)
    actor = actor_of(state, f"checkpoint {path}")
    meta = {k: v for k, v in state.items() if k in _META}
    meta["history"] = got
    return actor, meta


#: What ``load_checkpoint`` hands back besides the actor (never weights or optimiser states).
_META = ("algo", "version", "run_id", "n_samples", "last_step_id", "data_time", "time", "phase", "loss_bc",
         "train_seconds", "scaled_on", "stage", "obs_dim", "act_dim", "config", "updates")
