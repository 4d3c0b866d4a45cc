"""A run as three tables for analysis (pandas, polars, R, a spreadsheet): ``episodes``, ``steps``
and ``labels``, as CSV or parquet, with named columns (``obs_x`` .. ``obs_pad_radius``,
``action_roll`` .. : ``Store.step_array_columns``).

Every episode is listed (also open, aborted and interrupted ones: the store as it is). Parquet keeps
every value bit for bit (float32 stays float32) and the MuJoCo state as a list column; CSV
writes the shortest strings that read back to the same float32 / float64 and leaves the MuJoCo
state out. Each file is written under a temporary name and renamed into place.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from col_core.envs.quadrotor.landing import ACTION_NAMES, OBS_NAMES

from app.store import Store, StoreError

FORMATS = ("csv", "parquet")
GUST_AXES = ("x", "y", "z")


def steps_table(store: Store, run_id: int, *, mj_state: bool = True) -> pa.Table:
    """Every step of a run in episode order: the episode's id, index and mode, then the step."""
    eps = {e.id: e for e in store.episodes(run_id)}
    parts = []
    for eid, c in store.episode_columns(run_id):
        n = len(c["t"])
        cols: dict[str, Any] = {
            "episode_id": np.full(n, eid, np.int64), "episode": np.full(n, eps[eid].index, np.int64),
            "mode": pa.array([eps[eid].mode] * n, pa.string()), "t": c["t"], "wall_time": c["wall_time"],
            "controller": pa.array(np.where(c["human"], "human", "agent"), pa.string()), "reward": c["reward"],
            "terminated": c["terminated"], "truncated": c["truncated"], "handover": c["handover"],
            "stalled": c["stalled"],
        }  # fmt: skip
        cols |= _named("obs", OBS_NAMES, c["obs"]) | _named("action", ACTION_NAMES, c["action"])
        cols |= _named("agent_action", ACTION_NAMES, c["agent_action"]) | _named("gust", GUST_AXES, c["gust"])
        if mj_state:
            cols["mj_state"] = list_column(c["mj_state"])
        parts.append(pa.table(cols))
    if not parts:
        raise StoreError(f"run {run_id} has no steps")
    return pa.concat_tables(parts)


def episodes_table(store: Store, run_id: int) -> pa.Table:
    """A run's episodes with their summaries, label counts and final observation (NaN before 0006)."""
    rows = store.episodes(run_id)
    if not rows:
        raise StoreError(f"run {run_id} has no episodes")
    finals = store.final_states(run_id)
    cols: dict[str, Any] = {f.name: [getattr(r, f.name) for r in rows] for f in dataclasses.fields(rows[0])}
    final = np.full((len(rows), len(OBS_NAMES)), np.nan, np.float32)
    for i, r in enumerate(rows):
        obs = finals.get(r.id, (None, None))[0]
        if obs is not None:
            final[i] = obs
    return pa.table(cols | _named("final_obs", OBS_NAMES, final))


def labels_table(store: Store, run_id: int) -> pa.Table:
    """Every label of a run: episode, labeler (id and name; none = the local trainer), source, range."""
    rows = store.labels_for_run(run_id)
    keys = ("id", "episode_id", "user_id", "user", "label", "source", "t_start", "t_end", "window_s", "created_at",
            "client_id")  # fmt: skip
    types = {"id": pa.int64(), "episode_id": pa.int64(), "user_id": pa.int64(), "t_start": pa.int64(),
             "t_end": pa.int64(), "window_s": pa.float64(), "created_at": pa.float64()}  # fmt: skip
    return pa.table({k: pa.array([getattr(r, k) for r in rows], types.get(k, pa.string())) for k in keys})


def export_tables(store: Store, run_id: int, out_dir: str | Path, fmt: str = "parquet") -> dict[str, Any]:
    """Write ``episodes``, ``steps`` and ``labels`` of a run into ``out_dir``; returns the paths and row counts."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = {"episodes": episodes_table(store, run_id), "steps": steps_table(store, run_id, mj_state=fmt == "parquet"),
              "labels": labels_table(store, run_id)}  # fmt: skip
    result: dict[str, Any] = {}
    for name, table in tables.items():
        path = out / f"{name}.{fmt}"
        write_table(table, path)
        result[name] = {"path": str(path), "rows": table.num_rows}
    return result


def write_table(table: pa.Table, path: Path) -> None:
    """One table as parquet or CSV (by the suffix), atomically."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            pq.write_table(table, tmp)
        else:
            import pyarrow.csv as pcsv

            pcsv.write_csv(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _named(prefix: str, names, a: np.ndarray) -> dict[str, np.ndarray]:
    return {f"{prefix}_{n}": np.ascontiguousarray(a[:, i]) for i, n in enumerate(names)}


def list_column(a: np.ndarray) -> pa.Array:
    """[N, S] values as one fixed-size list column (no copy per row); S = 0 (a run imported
    without MuJoCo states) as empty lists, which a fixed-size list cannot hold."""
    if a.shape[1] == 0:
        return pa.array([[]] * len(a), pa.list_(pa.from_numpy_dtype(a.dtype)))
    return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(a).reshape(-1)), a.shape[1])
