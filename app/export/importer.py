"""A Minari dataset into the store: a new run whose episodes are demonstrations.

What col's own exports carry comes back as it was (who flew each step, the agent's proposals,
hand-overs, stalls, MuJoCo states, gusts, seeds, outcomes); a dataset recorded elsewhere has
every step flown by a person and an empty MuJoCo state. Labels are not imported (their labelers
are users of another store). ``col serve`` resumes the newest run, so the worker learns from the
imported demonstrations when the trainer is next started.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from col_core import vocab
from col_core.learn.datasets import check_spaces
from col_core.learn.history import DEFAULT_HISTORY

from app.export.source import COMPLETE
from app.store import StepRecord, Store


def import_minari(store: Store, dataset_id: str, run_name: str | None = None) -> dict[str, Any]:
    """Load Minari dataset ``dataset_id`` and store it as a new run; returns ``{"run_id", "episodes", "steps"}``."""
    import minari

    ds = minari.load_dataset(dataset_id)
    spec = ds.spec.env_spec
    if spec is None:
        raise ValueError(f"dataset {dataset_id!r} names no env: it cannot become a run")
    check_spaces(dataset_id, ds.observation_space, ds.action_space, gym.make(spec))
    config = {"history": DEFAULT_HISTORY, "gusts": bool(spec.kwargs.get("gusts", True)),
              "imported_from": f"minari:{dataset_id}"}  # fmt: skip
    run_id = store.create_run(name=run_name or f"minari:{dataset_id}", env_id=spec.id, config=config)
    metas = list(ds.storage.get_episode_metadata(ds.episode_indices))
    steps = 0
    for i, (ep, meta) in enumerate(zip(ds.iterate_episodes(), metas, strict=True)):
        steps += _import_episode(store, run_id, i, ep, meta)
    return {"run_id": run_id, "episodes": len(metas), "steps": steps}


def _import_episode(store: Store, run_id: int, index: int, ep, meta: dict) -> int:
    infos = ep.infos or {}
    obs = np.asarray(ep.observations, np.float32)
    n = len(ep.actions)
    human = np.asarray(infos["human"], bool)[1:] if "human" in infos else np.ones(n, bool)
    states = np.asarray(infos["mj_state"], np.float64) if "mj_state" in infos else np.empty((n + 1, 0))
    records = [StepRecord(
        t=t, wall_time=_finite(infos, "wall_time", t + 1, 0.0), obs=obs[t], action=ep.actions[t],
        agent_action=_row(infos, "agent_action", t + 1), controller="human" if human[t] else "agent",
        reward=float(ep.rewards[t]), terminated=bool(ep.terminations[t]), truncated=bool(ep.truncations[t]),
        handover=bool(np.asarray(infos["handover"])[t + 1]) if "handover" in infos else t > 0 and human[t] != human[t - 1],
        mj_state=states[t], gust=_row(infos, "gust", t + 1),
        stalled=bool(np.asarray(infos["stalled"])[t + 1]) if "stalled" in infos else False,
    ) for t in range(n)]  # fmt: skip
    outcome = meta.get("outcome")
    terminated = bool(ep.terminations[-1]) if n else False
    if outcome not in COMPLETE:
        outcome = (vocab.Outcome.MISSED if terminated else vocab.Outcome.TIMEOUT).value
    seed = int(meta.get("seed", index))
    ep_id = store.start_episode(run_id=run_id, index=index, mode=vocab.Modality.DEMONSTRATION.value, seed=seed,
                                model_hash=str(meta.get("model_hash", "imported")))
    store.add_steps(episode_id=ep_id, steps=records)
    store.end_episode(episode_id=ep_id, outcome=outcome, success=bool(meta["success"]) if "success" in meta else None,
                      ret=float(np.sum(ep.rewards, dtype=np.float64)), n_steps=n, human_steps=int(human.sum()),
                      interventions=0, stalled_steps=sum(r.stalled for r in records), final_obs=obs[-1],
                      final_mj_state=states[-1] if states.shape[1] else None)  # fmt: skip
    return n


def _row(infos: dict, key: str, k: int) -> np.ndarray | None:
    """Row ``k`` of a per-step info, None where it is missing or NaN (nothing recorded)."""
    if key not in infos:
        return None
    row = np.asarray(infos[key][k], np.float32)
    return None if not np.isfinite(row).all() else row


def _finite(infos: dict, key: str, k: int, default: float) -> float:
    if key not in infos:
        return default
    v = float(np.asarray(infos[key])[k])
    return v if np.isfinite(v) else default
