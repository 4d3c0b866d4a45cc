"""The one checkpoint format and its loader (``col train``, the offline cycle, the live worker).

A checkpoint is a plain dict saved with ``torch.save``: the learner's ``state_dict()`` (``algo``,
``config``, ``obs_dim``, ``act_dim``, ``updates``, the networks and optimisers), the
``history`` it was trained with (``History.to_dict()``; ``obs_dim`` is then the feature size),
and free metadata of the writer (``env_id``, ``version``, ``run_id``, ...). Only tensors and
plain Python values go in, so it loads with ``weights_only=True``: a checkpoint file cannot
run code. Files are written atomically (temporary file, then rename).
"""

from __future__ import annotations

import os
from dataclasses import fields
from pathlib import Path

import torch

from col_core.learn.history import History, HistoryMismatch
from col_core.learn.networks import Actor, EnsembleActor, make_actor

ALGOS = ("BC", "CoL", "DDPG")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, not a policy, other sizes or history."""


def checkpoint(learner, history: History, **meta) -> dict:
    """What to save for ``learner`` (BC, CoL or DDPG) trained on ``history``'s features."""
    state = learner.state_dict()
    if int(state["obs_dim"]) != history.feature_dim:
        raise ValueError(f"the learner's input size {state['obs_dim']} is not history k={history.k}'s "
                         f"feature size {history.feature_dim}")
    return {**state, "history": history.to_dict(), **meta}


def save_checkpoint(path: str | os.PathLike, state: dict) -> None:
    """Write atomically: a reader never sees a half-written checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def read_checkpoint(path: str | os.PathLike) -> dict:
    """The validated state in a checkpoint file (``CheckpointError`` if it is not one)."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path} does not exist") from None
    except Exception as e:  # pickle, zip and EOF errors all mean the same thing here
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file: {type(e).__name__}: {e}") from e
    return validate(state, str(path))


def validate(state, where: str = "checkpoint") -> dict:
    need = ("algo", "config", "obs_dim", "act_dim", "actor")
    if not isinstance(state, dict) or any(k not in state for k in need):
        raise CheckpointError(f"{where} is not a policy checkpoint (needs {', '.join(need)})")
    if state["algo"] not in ALGOS:
        raise CheckpointError(f"{where}: unknown algorithm {state['algo']!r}; expected one of {ALGOS}")
    h = history_of(state, where)
    if h.feature_dim != int(state["obs_dim"]):
        raise CheckpointError(f"{where}: input size {state['obs_dim']} does not match its history "
                              f"(k={h.k}: {h.feature_dim})")
    return state


def history_of(state: dict, where: str = "checkpoint") -> History:
    """The history a checkpoint was trained with (k = 0 for files older than history)."""
    try:
        if state.get("history") is None:
            return History(0, int(state["obs_dim"]), int(state["act_dim"]))
        return History.from_dict(state["history"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{where}: bad history entry {state.get('history')!r}: {e}") from e


def require_history(state: dict, want: History, where: str = "checkpoint") -> History:
    """``want`` if the checkpoint was trained with it, else ``HistoryMismatch`` (a ValueError)."""
    got = history_of(state, where)
    want.require(got, where)
    return got


def actor_of(state: dict, where: str = "checkpoint") -> Actor | EnsembleActor:
    """The checkpoint's actor alone (eval mode), for flying."""
    validate(state, where)
    try:
        cfg = state["config"]
        hidden, activation = tuple(int(h) for h in cfg["hidden"]), str(cfg["activation"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{where}: no network sizes in its config ({e!r})") from e
    actor = make_actor(int(state["obs_dim"]), int(state["act_dim"]), hidden, activation,
                       ensemble=int(cfg.get("ensemble", 1)))
    try:
        actor.load_state_dict(state["actor"])
    except RuntimeError as e:
        raise CheckpointError(f"{where}: weights do not match its config: {e}") from e
    return actor.eval()


def config_from_dict(cls, d: dict):
    """A config dataclass from its ``asdict`` form (tuples and nested configs restored)."""
    from col_core.learn.losses import LossWeights

    known = {f.name for f in fields(cls)}
    kw = {k: v for k, v in d.items() if k in known}
    if "hidden" in kw:
        kw["hidden"] = tuple(int(h) for h in kw["hidden"])
    if isinstance(kw.get("weights"), dict):
        kw["weights"] = LossWeights(**kw["weights"])
    return cls(**kw)


def learner_of(state: dict, where: str = "checkpoint"):
    """The whole learner (BC, CoL or DDPG, optimisers included) rebuilt from a checkpoint."""
    from col_core.learn.bc import BC
    from col_core.learn.col import CoL
    from col_core.learn.ddpg import DDPG

    validate(state, where)
    cls = {"BC": BC, "CoL": CoL, "DDPG": DDPG}[state["algo"]]
    try:
        return cls.from_state_dict(state)
    except (KeyError, RuntimeError, ValueError) as e:
        raise CheckpointError(f"{where}: cannot load into {state['algo']}: {e}") from e


__all__ = ["CheckpointError", "HistoryMismatch", "checkpoint", "save_checkpoint", "read_checkpoint", "validate",
           "history_of", "require_history", "actor_of", "learner_of", "config_from_dict"]
