"""Per-step records and their bytes: ``StepRecord`` (what the sim hands ``Store.add_steps``),
``StoreError``, and the serialisation of arrays (little-endian float32 blobs for observations,
actions and gusts, float64 for the MuJoCo state, so SQLite and PostgreSQL hold the same bytes),
validated before anything is written; the CSV rows of an export."""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from col_core import vocab

from col_core.envs.quadrotor.landing import ACT_DIM, OBS_DIM

GUST_DIM = 3
CONTROLLERS = vocab.values(vocab.Controller)
MODES = vocab.values(vocab.Modality)
OUTCOMES = vocab.values(vocab.Outcome)

_F32, _F64 = np.dtype("<f4"), np.dtype("<f8")


class StoreError(ValueError):
    """A refused write or an unknown id; nothing was written."""


@dataclass(frozen=True)
class StepRecord:
    """One control step as the sim hands it to ``Store.add_steps``."""

    t: int
    """Step index within the episode."""
    wall_time: float
    """Unix time at which the step was taken."""
    obs: ArrayLike
    """float32[15] observation the action was chosen from."""
    action: ArrayLike
    """float32[4] action executed."""
    agent_action: ArrayLike | None
    """float32[4] the agent's proposal (None when no agent was consulted)."""
    controller: str
    """Who flew the step: "human" or "agent"."""
    reward: float
    terminated: bool
    truncated: bool
    handover: bool
    """The controller changed at this step."""
    mj_state: ArrayLike
    """float64 MuJoCo state vector (any length)."""
    gust: ArrayLike | None
    """float32[3] wind gust, or None."""
    stalled: bool = False
    """The agent flew it only because the person's held input went stale (a page stall)."""
    requested: bool = False
    """The agent asked the person to take over at this step (requested interventions)."""


# ----------------------------------------------------------------------------- serialisation


def _vector(x: ArrayLike, dtype: np.dtype, n: int | None, what: str, i: int) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise StoreError(f"step {i}: {what} is not numeric: {e}") from None
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        want = f"({n},)" if n is not None else "1-D"
        raise StoreError(f"step {i}: {what} must have shape {want}, got {a.shape}")
    return a


def _require_finite(rows: list[np.ndarray], what: str, index: list[int] | None = None) -> None:
    """One vectorised check; ``index`` maps rows to step numbers when some steps have none."""
    finite = np.isfinite(np.stack(rows)).all(axis=1)
    if not finite.all():
        i = int(np.argmin(finite))
        raise StoreError(f"step {i if index is None else index[i]}: {what} has a non-finite value")


def _encode_steps(steps: Sequence[StepRecord]) -> list[dict[str, Any]]:
    """Validate every record, then return the row dicts (episode_id/run_id still to be set)."""
    obs, act, agent, agent_at = [], [], [], []
    rows = []
    for i, r in enumerate(steps):
        if r.controller not in CONTROLLERS:
            raise StoreError(f"step {i}: controller must be one of {CONTROLLERS}, got {r.controller!r}")
        try:
            t = operator.index(r.t)
        except TypeError:
            raise StoreError(f"step {i}: t must be an integer, got {r.t!r}") from None
        try:
            reward, wall = float(r.reward), float(r.wall_time)
        except (TypeError, ValueError):
            raise StoreError(f"step {i}: reward and wall_time must be numbers") from None
        if not (math.isfinite(reward) and math.isfinite(wall)):
            raise StoreError(f"step {i}: reward and wall_time must be finite, got {reward}, {wall}")
        obs.append(_vector(r.obs, _F32, OBS_DIM, "obs", i))
        act.append(_vector(r.action, _F32, ACT_DIM, "action", i))
        a = None if r.agent_action is None else _vector(r.agent_action, _F32, ACT_DIM, "agent_action", i)
        if a is not None:
            agent.append(a)
            agent_at.append(i)
        gust = None if r.gust is None else _vector(r.gust, _F32, GUST_DIM, "gust", i).tobytes()
        rows.append({
            "t": t, "wall_time": wall, "controller": r.controller, "reward": reward,
            "terminated": bool(r.terminated), "truncated": bool(r.truncated), "handover": bool(r.handover),
            "stalled": bool(r.stalled), "requested": bool(r.requested), "obs": obs[-1].tobytes(), "action": act[-1].tobytes(),
            "agent_action": None if a is None else a.tobytes(),
            "mj_state": _vector(r.mj_state, _F64, None, "mj_state", i).tobytes(), "gust": gust,
        })  # fmt: skip
    _require_finite(obs, "obs")
    _require_finite(act, "action")
    if agent:
        _require_finite(agent, "agent_action", agent_at)
    return rows


def _decode(blob: bytes | None, dtype: np.dtype) -> np.ndarray | None:
    """Bytes -> a writable native-order array (None stays None)."""
    return None if blob is None else np.frombuffer(blob, dtype).astype(dtype.newbyteorder("="))


def _decode_many(blobs: Sequence[bytes], width: int) -> np.ndarray:
    """Equal-length float32 blobs -> float32[N, width] in one pass."""
    return np.frombuffer(b"".join(blobs), _F32).reshape(-1, width).astype(np.float32)


def _csv_rows(chunk: Sequence[Any]) -> list[list[Any]]:
    """Rows of export_steps_csv for one chunk; arrays written as shortest float32 strings."""
    # Rows are unpacked by position: Row.index and Row.t are taken by the tuple/Row API.
    obs = _decode_many([r[10] for r in chunk], OBS_DIM).astype(str).tolist()
    act = _decode_many([r[11] for r in chunk], ACT_DIM).astype(str).tolist()
    none = [""] * ACT_DIM
    out = []
    for (index, mode, t, wall, who, reward, term, trunc, hand, stall, _, _, agent), o, a in zip(chunk, obs, act,
                                                                                              strict=True):
        agent = none if agent is None else np.frombuffer(agent, _F32).astype(str).tolist()
        out.append([index, mode, t, wall, who, reward, int(term), int(trunc), int(hand), int(stall), *o, *a,
                    *agent])
    return out
