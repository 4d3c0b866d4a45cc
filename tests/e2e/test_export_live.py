"""Round trip of what simulated people record through a real server (``app/bench/cycle_live.py`` at
toy sizes: demonstrations, interventions, evaluations with live presses and replay labels, RL):
the store exported to Minari and read back in a fresh process bit for bit, an episode replayed in
the recovered env to the same final position, the parquet tables, and the import back."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest

from app.bench.cycle_live import STAGES, LiveCycleConfig, run_participant
from app.export.importer import import_minari
from app.export.minari import export_minari
from app.export.source import MODES, read_run
from app.export.tables import export_tables
from app.store import Store
from col_core.envs.quadrotor.landing import OBS_NAMES
from col_core.envs.quadrotor.state import set_mj_state
from tests.helpers import minari_in_fresh_process

pytestmark = pytest.mark.timeout(480)


def test_what_people_record_through_a_server_exports_and_comes_back_bit_for_bit(tmp_path, monkeypatch):
    cfg = LiveCycleConfig(demo_episodes=1, intervention_episodes=1, evaluation_episodes=2, rl_episodes=1,
                          participants=1, pace=5.0, eval_episodes=3, worker_args="--ac-pretrain-steps 50",
                          timeout_s=300)  # fmt: skip
    run_participant(cfg, 0, tmp_path, log=lambda *_: None)  # the server has stopped: the store is complete
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    store = Store(f"sqlite:///{tmp_path / 'p0' / 'col.db'}")
    run = store.list_runs()[-1].id
    data = read_run(store, run)
    assert {e.row.mode for e in data.episodes} == set(STAGES)
    assert {lab.source for e in data.episodes for lab in e.labels} == {"live", "replay"}
    export_minari(store, run, "col/live-v0")
    summary, got = minari_in_fresh_process("col/live-v0", tmp_path)
    assert summary["n"] == len(data.episodes)
    for i, ep in enumerate(data.episodes):
        np.testing.assert_array_equal(got[f"{i}/observations"], ep.observations)
        np.testing.assert_array_equal(got[f"{i}/actions"], ep.columns["action"])
        np.testing.assert_array_equal(got[f"{i}/rewards"], ep.columns["reward"])
        np.testing.assert_array_equal(got[f"{i}/terminations"], ep.columns["terminated"])
        np.testing.assert_array_equal(got[f"{i}/truncations"], ep.columns["truncated"])
        np.testing.assert_array_equal(got[f"{i}/infos/mj_state"], ep.mj_states)
        np.testing.assert_array_equal(got[f"{i}/infos/human"][1:], ep.columns["human"])
        np.testing.assert_array_equal(got[f"{i}/infos/agent_action"][1:], ep.columns["agent_action"])
        assert (got[f"{i}/infos/mode"] == MODES.index(ep.row.mode)).all()
        for key, counts in ep.label_counts().items():
            np.testing.assert_array_equal(got[f"{i}/infos/label_{key}"][1:], counts)
    env = gym.make("col/QuadrotorLanding-v0")
    set_mj_state(env, data.episodes[0].final_mj_state)
    np.testing.assert_array_equal(got["replayed_position"], env.unwrapped.drone_position())
    np.testing.assert_array_equal(got["replayed_final_obs"], data.episodes[0].final_obs)
    # parquet: the same steps with named columns
    export_tables(store, run, tmp_path / "tables", "parquet")
    steps = pq.read_table(tmp_path / "tables" / "steps.parquet")
    cols = dict(store.episode_columns(run))
    want = np.concatenate([cols[e]["obs"] for e in sorted(cols)])
    np.testing.assert_array_equal(np.stack([steps.column(f"obs_{n}").to_numpy() for n in OBS_NAMES], 1), want)
    # and back into the store as demonstrations
    back = read_run(store, import_minari(store, "col/live-v0")["run_id"])
    for a, b in zip(data.episodes, back.episodes, strict=True):
        np.testing.assert_array_equal(b.observations, a.observations)
        np.testing.assert_array_equal(b.mj_states, a.mj_states)
        np.testing.assert_array_equal(b.columns["human"], a.columns["human"])
    store.close()
