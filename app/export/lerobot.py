"""A run as a LeRobotDataset v3.0 folder, written with pyarrow (no ``lerobot`` import: it needs
Python >= 3.12). The layout and ``meta/info.json`` follow lerobot's v3 format::

    meta/info.json                                   codebase_version "v3.0", fps, features, paths
    meta/stats.json                                  min / max / mean / std / count per numeric feature
    meta/tasks.parquet                               task_index, indexed by the task's text
    meta/episodes/chunk-000/file-000.parquet         one row per episode: length, tasks, its rows'
                                                     dataset_from_index..dataset_to_index, its data file
    data/chunk-000/file-000.parquet                  one row per frame (step), episodes packed in files

Frames: ``observation.state`` (float32[15], named as ``landing.OBS_NAMES``), ``action`` (the
executed one), ``next.reward``, ``next.done`` (terminated or truncated), ``timestamp``,
``frame_index``, ``episode_index``, ``index``, ``task_index``, and ours as ``complementary_info.*``:
``human``, ``agent_action``, ``handover``, ``stalled``, ``terminated``, ``truncated``, ``mode`` (an
index into ``source.MODES``), ``gust``, ``wall_time``, ``mj_state``, ``label_<source>_<good|bad>``.
The episodes table also keeps each episode's final observation and MuJoCo state and the store's
ids. ``fps`` is 10.5 (the task's control rate), not an integer. Written under a temporary name and
renamed into place: a reader never sees a partial dataset.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from col_core.envs.quadrotor.landing import ACTION_NAMES, CONTROL_HZ, OBS_NAMES

from app.export.source import MODES, DatasetExists, EpisodeExport, read_run
from app.export.tables import list_column
from app.store import Store

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk folder (lerobot's default)
DATA_FILES_SIZE_IN_MB = 100  # a data file is closed past this size (lerobot's default)
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TASK = "Land the quadrotor on the pad on top of the vehicle."


def features(state_dim: int) -> dict[str, dict[str, Any]]:
    """``info.json``'s features: dtype, shape and names of every frame column."""
    f = lambda dtype, shape, names=None: {"dtype": dtype, "shape": list(shape), "names": names}  # noqa: E731
    out = {
        "observation.state": f("float32", (len(OBS_NAMES),), list(OBS_NAMES)),
        "action": f("float32", (len(ACTION_NAMES),), list(ACTION_NAMES)),
        "next.reward": f("float64", (1,)), "next.done": f("bool", (1,)),
        "timestamp": f("float32", (1,)), "frame_index": f("int64", (1,)), "episode_index": f("int64", (1,)),
        "index": f("int64", (1,)), "task_index": f("int64", (1,)),
        "complementary_info.human": f("bool", (1,)),
        "complementary_info.agent_action": f("float32", (len(ACTION_NAMES),), list(ACTION_NAMES)),
        "complementary_info.handover": f("bool", (1,)), "complementary_info.stalled": f("bool", (1,)),
        "complementary_info.terminated": f("bool", (1,)), "complementary_info.truncated": f("bool", (1,)),
        "complementary_info.mode": f("int64", (1,), list(MODES)),
        "complementary_info.gust": f("float32", (3,), ["x", "y", "z"]),
        "complementary_info.wall_time": f("float64", (1,)),
        "complementary_info.mj_state": f("float64", (state_dim,)),
    }  # fmt: skip
    for key in EpisodeExport.label_keys():
        out[f"complementary_info.label_{key}"] = f("int32", (1,))
    return out


def frames(ep: EpisodeExport, episode_index: int, first_index: int) -> pa.Table:
    """One episode's frames (rows ``first_index`` ..)."""
    c, n = ep.columns, len(ep)
    cols: dict[str, Any] = {
        "observation.state": list_column(c["obs"]), "action": list_column(c["action"]), "next.reward": c["reward"],
        "next.done": c["terminated"] | c["truncated"], "timestamp": (np.arange(n) / CONTROL_HZ).astype(np.float32),
        "frame_index": np.arange(n, dtype=np.int64), "episode_index": np.full(n, episode_index, np.int64),
        "index": np.arange(first_index, first_index + n, dtype=np.int64), "task_index": np.zeros(n, np.int64),
        "complementary_info.human": c["human"], "complementary_info.agent_action": list_column(c["agent_action"]),
        "complementary_info.handover": c["handover"], "complementary_info.stalled": c["stalled"],
        "complementary_info.terminated": c["terminated"], "complementary_info.truncated": c["truncated"],
        "complementary_info.mode": np.full(n, MODES.index(ep.row.mode), np.int64),
        "complementary_info.gust": list_column(c["gust"]), "complementary_info.wall_time": c["wall_time"],
        "complementary_info.mj_state": list_column(c["mj_state"]),
    }  # fmt: skip
    for key, counts in ep.label_counts().items():
        cols[f"complementary_info.label_{key}"] = counts
    return pa.table(cols)


def export_lerobot(store: Store, run_id: int, out_dir: str | Path, *, modes=None, overwrite: bool = False) -> dict:
    """Write run ``run_id``'s completed episodes (of ``modes``) as a LeRobotDataset v3 in ``out_dir``."""
    final = Path(out_dir)
    if final.exists() and not overwrite:
        raise DatasetExists(f"{final} exists; pass --overwrite to replace it")
    data = read_run(store, run_id, modes)
    if not data.episodes:
        raise ValueError(f"run {run_id} has no completed episodes to export")
    tmp = final.parent / f".{final.name}.tmp-{uuid.uuid4().hex}"
    try:
        _write(tmp, data.episodes, data.run)
        if final.exists():
            old = final.parent / f".{final.name}.old-{uuid.uuid4().hex}"
            os.replace(final, old)
            shutil.rmtree(old, ignore_errors=True)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"path": str(final), "episodes": len(data.episodes), "frames": data.steps}


def _write(root: Path, episodes: list[EpisodeExport], run: dict) -> None:
    (root / "meta").mkdir(parents=True)
    writer, rows, stats = _DataFiles(root), [], _Stats()
    index = 0
    for i, ep in enumerate(episodes):
        table = frames(ep, i, index)
        chunk, file = writer.add(table)
        stats.add(table)
        rows.append(_episode_row(ep, i, index, chunk, file))
        index += len(ep)
    writer.close()
    _write_parquet(pa.Table.from_pylist(rows), root / EPISODES_PATH.format(chunk_index=0, file_index=0))
    _write_tasks(root / "meta" / "tasks.parquet")
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": "col-quadrotor", "total_episodes": len(episodes),
        "total_frames": index, "total_tasks": 1, "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB, "video_files_size_in_mb": 200, "fps": CONTROL_HZ,
        "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH, "video_path": None,
        "features": features(episodes[0].columns["mj_state"].shape[1]),
        "col": {"run_id": run.id, "run_name": run.name, "env_id": run.env_id, "mode_codes": list(MODES)},
    }  # fmt: skip
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    (root / "meta" / "stats.json").write_text(json.dumps(stats.result(), indent=2))


def _episode_row(ep: EpisodeExport, i: int, first: int, chunk: int, file: int) -> dict[str, Any]:
    r = ep.row
    return {
        "episode_index": i, "tasks": [TASK], "length": len(ep), "data/chunk_index": chunk, "data/file_index": file,
        "dataset_from_index": first, "dataset_to_index": first + len(ep),
        "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
        "complementary_info.store_episode_id": r.id, "complementary_info.store_run_id": r.run_id,
        "complementary_info.index": r.index, "complementary_info.mode": r.mode,
        "complementary_info.outcome": r.outcome, "complementary_info.seed": int(r.seed),
        "complementary_info.model_hash": r.model_hash,
        "complementary_info.final_observation.state": ep.final_obs.tolist(),
        "complementary_info.final_mj_state": ep.final_mj_state.tolist(),
    }  # fmt: skip


class _DataFiles:
    """Frames packed into ``data/chunk-XXX/file-YYY.parquet``: a file is closed once it passes
    ``DATA_FILES_SIZE_IN_MB``, a chunk folder holds ``CHUNKS_SIZE`` files; an episode stays in one file."""

    def __init__(self, root: Path):
        self.root, self.n_files, self.bytes, self.writer = root, 0, 0, None

    def add(self, table: pa.Table) -> tuple[int, int]:
        if self.writer is not None and self.bytes >= DATA_FILES_SIZE_IN_MB * 2**20:
            self.close()
            self.n_files += 1
        chunk, file = divmod(self.n_files, CHUNKS_SIZE)
        if self.writer is None:
            path = self.root / DATA_PATH.format(chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.writer, self.bytes = pq.ParquetWriter(path, table.schema), 0
        self.writer.write_table(table)
        self.bytes += table.nbytes
        return chunk, file

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class _Stats:
    """lerobot's ``meta/stats.json``: per numeric feature min, max, mean, std and count."""

    def __init__(self):
        self.parts: dict[str, list[np.ndarray]] = {}

    def add(self, table: pa.Table) -> None:
        for name in ("observation.state", "action", "next.reward", "complementary_info.agent_action"):
            col = table.column(name).combine_chunks()
            a = np.asarray(col.flatten()).reshape(len(col), -1) if pa.types.is_fixed_size_list(col.type) else \
                np.asarray(col).reshape(-1, 1)  # fmt: skip
            self.parts.setdefault(name, []).append(a.astype(np.float64))

    def result(self) -> dict[str, dict[str, list]]:
        """NaN (an agent's proposal where none was recorded) left out; a column of nothing but NaN
        has null statistics (strict JSON has no NaN)."""
        out = {}
        for name, parts in self.parts.items():
            a = np.concatenate(parts)
            with warnings.catch_warnings():  # an all-NaN column warns, and gives NaN: null below
                warnings.simplefilter("ignore", RuntimeWarning)
                values = {"min": np.nanmin(a, 0), "max": np.nanmax(a, 0), "mean": np.nanmean(a, 0),
                          "std": np.nanstd(a, 0)}  # fmt: skip
            out[name] = {k: [None if np.isnan(x) else float(x) for x in v] for k, v in values.items()}
            out[name]["count"] = [len(a)]
        return out


def _write_parquet(table: pa.Table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _write_tasks(path: Path) -> None:
    """``tasks.parquet`` as lerobot writes it from pandas: ``task_index`` indexed by the task's
    text (the pandas metadata names ``task`` as the index, so ``pd.read_parquet`` restores it)."""
    pandas_meta = {"index_columns": ["task"], "column_indexes": [], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
    ], "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.0.0"}  # fmt: skip
    table = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([TASK], pa.string())})
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), path)
