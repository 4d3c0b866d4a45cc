"""A run as a Minari dataset (Farama's offline-RL format, ``minari.load_dataset``), written under
``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``) as Minari itself does.

Per episode: N+1 observations, N actions, rewards, terminations, truncations, and N+1 infos in
gymnasium's order (``infos[k]`` came with ``observations[k]``: k = 0 is the reset, k >= 1 the step
k-1 that led to it): ``human`` (who flew step k-1), ``agent_action`` (the agent's proposal
beside the executed action; NaN where none), ``handover``, ``stalled``, ``mode`` (an index into
``source.MODES``), ``label_<source>_<good|bad>`` (how many labels cover step k-1), ``gust``,
``wall_time``, and ``mj_state`` (MuJoCo's state at observation k, so every observation can be
replayed exactly). Episode metadata: the store's ids, mode, outcome, seed, model hash, and every
label with its labeler (JSON). Minari's episode ids are 0..n-1 in the run's episode order (Minari
reads ids as a range); the store's id is ``store_episode_id``.

Minari 0.5.4's traps, avoided here (and tested): HDF5 fails on ``infos=None`` (every episode has
infos); Arrow cannot read back 1-D numpy infos (1-D infos are written as lists) nor nested info
dicts (the infos are flat); Arrow re-measures the whole folder after every episode (quadratic:
measured once here); Pillow is imported but not declared (our ``export`` extra installs it); a
namespace needs >= 2 characters (checked first, with a clear error); ``DataCollector`` needs jax
(we build ``EpisodeBuffer``s from whole arrays). A dataset is written under a temporary name and renamed into place: a reader never sees
a partial one; an existing dataset is refused unless ``overwrite``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import uuid
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from app.export.source import MODES, DatasetExists, EpisodeExport, RunExport, read_run
from app.store import Store

FORMATS = ("hdf5", "arrow")


def check_dataset_id(dataset_id: str) -> str | None:
    """Minari's id rules, checked before anything is written; returns the namespace (or None)."""
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import validate_namespace

    head, _, _ = dataset_id.rpartition("/")
    if head and any(len(part) < 2 for part in head.split("/")):
        raise ValueError(f"dataset id {dataset_id!r}: Minari needs a namespace of at least 2 characters")
    namespace, _, _ = parse_dataset_id(dataset_id)  # ValueError: "(namespace/)name-v<version>"
    if namespace is not None:
        try:
            validate_namespace(namespace)
        except ValueError as e:
            raise ValueError(f"dataset id {dataset_id!r}: namespace {namespace!r} is not valid for Minari "
                             f"(letters, digits, - and _, at least 2 characters): {e}") from None  # fmt: skip
    return namespace


def episode_buffer(i: int, ep: EpisodeExport):
    """One episode as Minari's ``EpisodeBuffer`` (id ``i``), infos in gymnasium's order."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    c = ep.columns
    labels = {f"label_{k}": _listed(_after_reset(v, 0)) for k, v in ep.label_counts().items()}
    infos = {
        "human": _listed(_after_reset(c["human"], False)),
        "agent_action": _after_reset(c["agent_action"], np.nan),
        "handover": _listed(_after_reset(c["handover"], False)),
        "stalled": _listed(_after_reset(c["stalled"], False)),
        "mode": [MODES.index(ep.row.mode)] * (len(ep) + 1),
        **labels,
        "gust": _after_reset(c["gust"], np.nan),
        "wall_time": _listed(_after_reset(c["wall_time"], np.nan)),
        "mj_state": ep.mj_states,
    }
    return EpisodeBuffer(id=i, seed=int(ep.row.seed), observations=ep.observations, actions=c["action"],
                         rewards=c["reward"], terminations=c["terminated"], truncations=c["truncated"], infos=infos)


def episode_metadata(ep: EpisodeExport) -> dict[str, Any]:
    """What an episode's Minari metadata keeps of the store (HDF5 attributes: no None values)."""
    r = ep.row
    meta = {"store_episode_id": r.id, "store_run_id": r.run_id, "index": r.index, "mode": r.mode,
            "outcome": r.outcome, "return": float(r.ret), "model_hash": r.model_hash,
            "human_steps": r.human_steps, "interventions": r.interventions, "stalled_steps": r.stalled_steps,
            "labels": json.dumps([{k: getattr(lab, k) for k in ("id", "user_id", "user", "label", "source", "t_start", "t_end",
                                                         "window_s", "created_at")} for lab in ep.labels])}  # fmt: skip
    if r.success is not None:
        meta["success"] = bool(r.success)
    if r.policy_version is not None:
        meta["policy_version"] = int(r.policy_version)
    return meta


def env_spec(data: RunExport) -> gym.envs.registration.EnvSpec:
    """The run's env as a spec with a string entry point and the run's settings, so that
    ``dataset.recover_environment()`` builds it (``col_core`` installed) without registration."""
    spec = gym.spec(data.run.env_id)
    if not isinstance(spec.entry_point, str):
        raise ValueError(f"{spec.id}'s entry point is not a string: Minari could not recover it")
    return dataclasses.replace(spec, kwargs={**spec.kwargs, **data.env_kwargs})


def export_minari(store: Store, run_id: int, dataset_id: str, *, modes=None, data_format: str = "hdf5",
                  overwrite: bool = False) -> dict[str, Any]:
    """Write run ``run_id``'s completed episodes (of ``modes``) as Minari dataset ``dataset_id``;
    returns ``{"path", "episodes", "steps"}``. Rerunning on an unchanged run writes the same data."""
    if data_format not in FORMATS:
        raise ValueError(f"data_format must be one of {FORMATS}")
    namespace = check_dataset_id(dataset_id)
    from minari.storage.datasets_root_dir import get_dataset_path

    final = Path(get_dataset_path(dataset_id))
    if final.exists() and not overwrite:
        raise DatasetExists(f"Minari dataset {dataset_id!r} exists at {final}; pass --overwrite to replace it")
    data = read_run(store, run_id, modes)
    if not data.episodes:
        raise ValueError(f"run {run_id} has no completed episodes{' of ' + ', '.join(modes) if modes else ''} to export")
    root = Path(get_dataset_path())
    tmp = root / f".col-tmp-{uuid.uuid4().hex}"
    try:
        _write(tmp / "data", dataset_id, data, data_format)
        _ensure_namespace(namespace)
        _move_into_place(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"path": str(final), "episodes": len(data.episodes), "steps": data.steps}


def _write(path: Path, dataset_id: str, data: RunExport, data_format: str) -> None:
    from minari.dataset.minari_storage import MinariStorage
    from minari.utils import _generate_dataset_metadata  # Minari's own metadata, as create_dataset_from_buffers writes

    spec = env_spec(data)
    env = gym.make(spec)
    path.mkdir(parents=True)
    run = data.run
    description = (f"col run {run.id} ({run.name!r}) of {run.env_id}: {len(data.episodes)} completed episodes "
                   f"flown by people and the agent (infos: docs/data.md; mode codes {list(MODES)})")  # fmt: skip
    with warnings.catch_warnings():  # Minari warns for every metadata field left out (author, permalink, ...)
        warnings.simplefilter("ignore", UserWarning)
        meta = _generate_dataset_metadata(dataset_id, spec, None, "col (people and agent, Cycle-of-Learning)", None,
                                          None, None, None, None, None, 100, description, None)
    storage = MinariStorage.new(path, observation_space=env.observation_space, action_space=env.action_space,
                                env_spec=spec, data_format=data_format)
    storage.update_metadata(meta)
    # Minari 0.5.4 re-measures the whole dataset folder after every episode (Arrow: quadratic, 40 of
    # 48 s for an hour of flying); the size is measured once, at the end, instead.
    storage.get_size = lambda: 0
    try:
        storage.update_episodes(episode_buffer(i, ep) for i, ep in enumerate(data.episodes))
        storage.update_episode_metadata([episode_metadata(ep) for ep in data.episodes], range(len(data.episodes)))
    finally:
        del storage.get_size
    storage.update_metadata({"dataset_size": storage.get_size()})


def _ensure_namespace(namespace: str | None) -> None:
    if namespace is None:
        return
    from minari.namespace import create_namespace, list_local_namespaces

    if namespace not in list_local_namespaces():
        create_namespace(namespace, description="datasets exported by col")


def _move_into_place(tmp: Path, final: Path) -> None:
    """Rename the finished dataset into place; an old one (``overwrite``) is renamed away first
    and removed only once the new one is in place."""
    final.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if final.exists():
        old = final.parent / f".col-old-{uuid.uuid4().hex}"
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _after_reset(a: np.ndarray, fill) -> np.ndarray:
    """A per-step column as N+1 infos: ``fill`` at the reset, then step k-1's value at k."""
    a = np.asarray(a)
    first = np.full((1, *a.shape[1:]), fill, dtype=a.dtype)
    return np.concatenate([first, a])


def _listed(a: np.ndarray) -> list:
    """1-D infos as a list: Minari 0.5.4's Arrow storage cannot read 1-D numpy infos back."""
    return a.tolist()
