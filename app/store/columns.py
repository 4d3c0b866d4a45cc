"""Columnar reads of whole episodes for the exports (``app.export``): ``ColumnsMixin`` of ``Store``.

One query per run, streamed in chunks, blobs decoded in bulk (``np.frombuffer`` over the joined
bytes): the per-step dicts of ``Store.steps`` cost ~10x more per row.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
import numpy as np
from sqlalchemy import select

from app.store.codec import _F32, _F64, ACT_DIM, GUST_DIM, OBS_DIM
from app.store.models import Episode, Step

CHUNK = 5000  # rows fetched at a time
_COLS = (Step.episode_id, Step.t, Step.wall_time, Step.controller, Step.reward, Step.terminated, Step.truncated,
         Step.handover, Step.stalled, Step.requested, Step.obs, Step.action, Step.agent_action, Step.mj_state, Step.gust)


class ColumnsMixin:
    """``Store``'s columnar reads (its ``_engine``)."""

    def episode_columns(self, run_id: int, episode_ids: Iterable[int] | None = None) -> Iterator[tuple[int, dict]]:
        """``(episode_id, columns)`` of a run's episodes in step order: ``t`` int64[N],
        ``wall_time`` float64, ``human``, ``terminated``, ``truncated``, ``handover``, ``stalled``,
        ``requested`` bool, ``reward`` float64, ``obs`` float32[N, 15], ``action`` and ``agent_action``
        float32[N, 4] (NaN where none was recorded), ``mj_state`` float64[N, S], ``gust``
        float32[N, 3] (NaN where none). Only ``episode_ids`` when given; episodes without steps
        are not listed."""
        q = select(*_COLS).where(Step.run_id == run_id).order_by(Step.episode_id, Step.id)
        if episode_ids is not None:
            q = q.where(Step.episode_id.in_(list(episode_ids)))
        current, pending = None, None  # the episode still open at a chunk's end, as column tuples
        with self._engine.connect() as conn:
            for chunk in conn.execution_options(yield_per=CHUNK).execute(q).partitions():
                cols = list(zip(*chunk, strict=True))  # rows -> columns in C, no per-row Python
                eids = np.asarray(cols[0], np.int64)
                bounds = [0, *(np.flatnonzero(eids[1:] != eids[:-1]) + 1).tolist(), len(eids)]
                for a, b in zip(bounds, bounds[1:]):
                    seg, eid = [c[a:b] for c in cols], int(eids[a])
                    if pending is not None and eid != current:
                        yield current, _columns(pending)
                        pending = None
                    pending = seg if pending is None else [p + s for p, s in zip(pending, seg, strict=True)]
                    current = eid
        if pending is not None:
            yield current, _columns(pending)

    def final_states(self, run_id: int) -> dict[int, tuple[np.ndarray | None, np.ndarray | None]]:
        """``{episode_id: (final_obs float32[15], final_mj_state float64[S])}`` of a run; None
        for an episode recorded before they were kept (migration 0006)."""
        q = select(Episode.id, Episode.final_obs, Episode.final_mj_state).where(Episode.run_id == run_id)
        with self._engine.connect() as conn:
            return {i: (_vec(o, _F32), _vec(m, _F64)) for i, o, m in conn.execute(q)}


def _vec(blob: bytes | None, dtype: np.dtype) -> np.ndarray | None:
    return None if blob is None else np.frombuffer(blob, dtype).astype(dtype.newbyteorder("="))


def _blobs(values: list[bytes | None], dtype: np.dtype, width: int) -> np.ndarray:
    """Equal-length blobs (None: a NaN row) -> [N, width] native-order array in one pass."""
    if all(v is not None for v in values):
        return np.frombuffer(b"".join(values), dtype).reshape(len(values), width).astype(dtype.newbyteorder("="))
    out = np.full((len(values), width), np.nan, dtype.newbyteorder("="))
    present = [i for i, v in enumerate(values) if v is not None]
    if present:
        out[present] = _blobs([values[i] for i in present], dtype, width)
    return out


def _columns(cols: list[tuple]) -> dict[str, np.ndarray]:
    """One episode's columns (tuples in ``_COLS`` order) as arrays."""
    (_, t, wall, who, reward, term, trunc, hand, stall, req, obs, act, agent, state, gust) = cols
    widths = {len(s) for s in state}
    if len(widths) != 1:
        raise ValueError("an episode's MuJoCo states differ in length")
    return {
        "t": np.asarray(t, np.int64), "wall_time": np.asarray(wall, np.float64),
        "human": np.asarray([c == "human" for c in who], bool), "reward": np.asarray(reward, np.float64),
        "terminated": np.asarray(term, bool), "truncated": np.asarray(trunc, bool),
        "handover": np.asarray(hand, bool), "stalled": np.asarray(stall, bool),
        "requested": np.asarray(req, bool),
        "obs": _blobs(list(obs), _F32, OBS_DIM), "action": _blobs(list(act), _F32, ACT_DIM),
        "agent_action": _blobs(list(agent), _F32, ACT_DIM),
        "mj_state": _blobs(list(state), _F64, widths.pop() // 8), "gust": _blobs(list(gust), _F32, GUST_DIM),
    }  # fmt: skip
