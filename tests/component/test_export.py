"""Data out of the store and back in (docs/data.md): episodes flown through the real sim loop by
the scripted pilot as the person (take-overs, the agent's proposals, gusts) with live and replay
labels, exported to Minari (read back in a fresh process), LeRobot v3, parquet and CSV, imported
back, trained on (BC, and d3rlpy as a user outside the project)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from sqlalchemy import create_engine, text

from app.control import ControlState
from app.export import tables
from app.export.importer import import_minari
from app.export.lerobot import export_lerobot
from app.export.minari import export_minari
from app.export.source import MODES, DatasetExists, read_run, transitions
from app.sim import SimConfig, SimLoop
from app.store import Store
from col_core.envs.quadrotor.landing import OBS_NAMES
from col_core.envs.quadrotor.state import replay, set_mj_state
from col_core.learn.bc import BC, BCConfig
from col_core.learn.datasets import DatasetMismatch, minari_transitions
from col_core.learn.demos import with_history
from col_core.learn.history import History
from col_core.pilots import QuadrotorPilot
from tests.helpers import fly_with_pilot, minari_in_fresh_process

def _fly(store: Store, mode: str, steps: int, takeover) -> int:
    """Tick a real sim loop by hand, the scripted pilot's sticks as the person's input."""
    control = ControlState()
    sim = SimLoop(store, control, SimConfig(mode=mode, gusts=True))
    fly_with_pilot(sim, control, steps, takeover)
    sim.stop()
    return sim.run_id


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A run with completed intervention episodes (human and agent steps), labels of two labelers."""
    path = tmp_path_factory.mktemp("store") / "col.db"
    store = Store(f"sqlite:///{path}")
    run = _fly(store, "intervention", 700, takeover=lambda i: (i // 40) % 2 == 0)
    eps = [e for e in store.episodes(run) if e.outcome in ("landed", "missed", "timeout")]
    assert len(eps) >= 2
    alice, _ = store.create_user(name="alice", role="labeler")
    store.add_label(episode_id=eps[0].id, user_id=alice, label="good", t_start=3, t_end=40, source="replay")
    store.add_label(episode_id=eps[0].id, user_id=None, label="bad", t_start=30, t_end=50, source="live", window_s=2.0)
    store.add_label(episode_id=eps[1].id, user_id=alice, label="bad", t_start=0, t_end=10, source="replay")
    yield store, run, path
    store.close()


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


def test_the_final_state_is_stored_and_a_replay_from_the_seed_recomputes_it_bit_for_bit(recorded):
    store, run, path = recorded
    data = read_run(store, run)
    env = gym.make("col/QuadrotorLanding-v0", gusts=True)
    for ep in data.episodes:
        obs, states = replay(env, ep.row.seed, ep.columns["action"], ep.columns["mj_state"])
        np.testing.assert_array_equal(obs, ep.observations)  # every observation, the last one included
        np.testing.assert_array_equal(states[-1], ep.final_mj_state)
    # an episode recorded before migration 0006 has no final state: the export replays it, to the same arrays
    engine = create_engine(f"sqlite:///{path}")
    ids = [e.row.id for e in data.episodes]
    with engine.begin() as conn:
        saved = conn.execute(text(f"SELECT id, final_obs, final_mj_state FROM episodes WHERE id IN ({ids[0]})")).all()
        conn.execute(text(f"UPDATE episodes SET final_obs = NULL, final_mj_state = NULL WHERE id = {ids[0]}"))
    try:
        again = read_run(store, run)
        np.testing.assert_array_equal(again.episodes[0].observations, data.episodes[0].observations)
        np.testing.assert_array_equal(again.episodes[0].mj_states, data.episodes[0].mj_states)
    finally:
        with engine.begin() as conn:
            conn.execute(text("UPDATE episodes SET final_obs = :o, final_mj_state = :m WHERE id = :i"),
                         {"i": saved[0][0], "o": saved[0][1], "m": saved[0][2]})
        engine.dispose()


@pytest.mark.parametrize("fmt", ["hdf5", "arrow"])
def test_minari_export_reads_back_bit_for_bit_in_a_fresh_process_and_replays(recorded, minari_root, tmp_path, fmt):
    store, run, _ = recorded
    out = export_minari(store, run, "col/landing-v0", data_format=fmt)
    data = read_run(store, run)
    assert out["episodes"] == len(data.episodes) and out["steps"] == data.steps
    summary, got = minari_in_fresh_process("col/landing-v0", tmp_path)
    assert summary["n"] == len(data.episodes) and summary["kwargs"]["gusts"] is True
    size = sum(p.stat().st_size for p in Path(out["path"]).rglob("*") if p.is_file()) / 1e6
    assert abs(summary["size_mb"] - size) < 0.2  # measured once, at the end, yet the whole dataset's
    labels_seen = 0
    for i, ep in enumerate(data.episodes):
        c = ep.columns
        for key, want in (("observations", ep.observations), ("actions", c["action"]), ("rewards", c["reward"]),
                          ("terminations", c["terminated"]), ("truncations", c["truncated"]),
                          ("infos/mj_state", ep.mj_states)):  # fmt: skip
            assert got[f"{i}/{key}"].dtype == want.dtype, key
            np.testing.assert_array_equal(got[f"{i}/{key}"], want, err_msg=key)
        for key in ("human", "handover", "stalled", "agent_action", "gust", "wall_time"):  # k >= 1: step k-1
            np.testing.assert_array_equal(got[f"{i}/infos/{key}"][1:], c[key], err_msg=key)
        assert not got[f"{i}/infos/human"][0] and np.isnan(got[f"{i}/infos/agent_action"][0]).all()
        assert (got[f"{i}/infos/mode"] == MODES.index("intervention")).all()
        for key, counts in ep.label_counts().items():
            np.testing.assert_array_equal(got[f"{i}/infos/label_{key}"][1:], counts)
        meta = summary["meta"][i]
        assert meta["store_episode_id"] == ep.row.id and meta["seed"] == ep.row.seed
        assert meta["outcome"] == ep.row.outcome and meta["mode"] == "intervention"
        stored = [(lab.user_id, lab.source, lab.label, lab.t_start, lab.t_end) for lab in ep.labels]
        assert [(lab["user_id"], lab["source"], lab["label"], lab["t_start"], lab["t_end"])
                for lab in json.loads(meta["labels"])] == stored  # fmt: skip
        labels_seen += len(stored)
    assert labels_seen == 3
    assert got["0/infos/human"].any() and not got["0/infos/human"][1:].all()  # both controllers are in it
    # the recovered env, from the stored MuJoCo state, flies the actions to the same final position
    np.testing.assert_array_equal(got["replayed_final_obs"], data.episodes[0].final_obs)
    env = gym.make("col/QuadrotorLanding-v0")
    set_mj_state(env, data.episodes[0].final_mj_state)
    np.testing.assert_array_equal(got["replayed_position"], env.unwrapped.drone_position())


def test_minari_export_is_idempotent_never_partial_and_checks_ids(recorded, minari_root):
    store, run, _ = recorded
    export_minari(store, run, "col/same-v0")
    first = minari_transitions("col/same-v0", gym.make("col/QuadrotorLanding-v0"))
    with pytest.raises(DatasetExists, match="--overwrite"):
        export_minari(store, run, "col/same-v0")
    export_minari(store, run, "col/same-v0", overwrite=True)
    second = minari_transitions("col/same-v0", gym.make("col/QuadrotorLanding-v0"))
    for k, v in vars(first).items():
        np.testing.assert_array_equal(getattr(second, k), v)
    with pytest.raises(ValueError, match="at least 2 characters"):  # Minari 0.5.4: a 1-character namespace
        export_minari(store, run, "c/one-v0")
    with pytest.raises(ValueError, match="no completed episodes"):
        export_minari(store, run, "col/none-v0", modes=["rl"])
    leftovers = [p.name for p in minari_root.rglob("*") if p.name.startswith(".col-")]
    assert leftovers == [] and not (minari_root / "col" / "none-v0").exists()


def test_minari_import_into_the_store_gives_back_the_recorded_steps(recorded, minari_root):
    store, run, _ = recorded
    export_minari(store, run, "col/back-v0", data_format="arrow")
    out = import_minari(store, "col/back-v0", run_name="imported")
    orig, back = read_run(store, run), read_run(store, out["run_id"])
    assert store.get_run(out["run_id"]).config["imported_from"] == "minari:col/back-v0"
    assert len(back.episodes) == len(orig.episodes) and out["steps"] == orig.steps
    for a, b in zip(orig.episodes, back.episodes, strict=True):
        assert b.row.mode == "demonstration" and b.row.seed == a.row.seed
        assert b.row.outcome == a.row.outcome and b.row.human_steps == a.row.human_steps
        for key in ("obs", "action", "agent_action", "human", "handover", "stalled", "reward", "terminated",
                    "truncated", "mj_state", "gust", "wall_time"):  # fmt: skip
            np.testing.assert_array_equal(b.columns[key], a.columns[key], err_msg=key)
        np.testing.assert_array_equal(b.final_obs, a.final_obs)
        np.testing.assert_array_equal(b.final_mj_state, a.final_mj_state)


def test_bc_on_the_minari_import_learns_the_same_weights_as_from_the_store(recorded, minari_root):
    store, run, _ = recorded
    export_minari(store, run, "col/bc-v0")
    env = gym.make("col/QuadrotorLanding-v0")
    history = History.of(env, 1)
    from_store = with_history(transitions(read_run(store, run)), history).only_human()
    from_minari = with_history(minari_transitions("col/bc-v0", env), history).only_human()
    weights = []
    for t in (from_store, from_minari):
        torch.manual_seed(0)
        bc = BC(history.feature_dim, history.act_dim, BCConfig(epochs=3), seed=3)
        bc.set_obs_scaling(t.obs.mean(0), t.obs.std(0))
        bc.fit(t.obs, t.action)
        weights.append(bc.state_dict())
    assert len(from_store) == sum(e.row.human_steps for e in read_run(store, run).episodes)
    flat = lambda sd: {k: v for k, v in _tensors(sd)}  # noqa: E731
    a, b = flat(weights[0]), flat(weights[1])
    assert a.keys() == b.keys() and a
    for k in a:
        assert torch.equal(a[k], b[k]), k


def _tensors(obj, prefix=""):
    if isinstance(obj, torch.Tensor):
        yield prefix, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _tensors(v, f"{prefix}/{k}")


def test_demos_from_a_dataset_of_another_env_is_refused_with_both_spaces(recorded, minari_root):
    store, run, _ = recorded
    export_minari(store, run, "col/quad-v0")
    with pytest.raises(DatasetMismatch, match="observation space"):
        minari_transitions("col/quad-v0", gym.make("LunarLanderContinuous-v3"))
    from col_core.learn.run import RunConfig
    from col_core.learn.run import run as train

    with pytest.raises(DatasetMismatch, match="LunarLander"):
        train(RunConfig(env_id="LunarLanderContinuous-v3", algo="bc", demos_from="minari:col/quad-v0"))


def test_lerobot_v3_export_follows_the_format_and_keeps_every_value(recorded, tmp_path):
    import pandas as pd

    store, run, _ = recorded
    root = tmp_path / "lerobot"
    out = export_lerobot(store, run, root)
    data = read_run(store, run)
    info = json.loads((root / "meta" / "info.json").read_text())
    # lerobot v3's DatasetInfo fields and path templates (lerobot/datasets/utils.py, CODEBASE_VERSION "v3.0")
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10.5
    for key in ("features", "total_episodes", "total_frames", "total_tasks", "chunks_size", "data_files_size_in_mb",
                "video_files_size_in_mb", "data_path", "video_path", "robot_type", "splits"):  # fmt: skip
        assert key in info, key
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["total_episodes"] == len(data.episodes) == out["episodes"] and info["total_frames"] == data.steps
    assert info["splits"] == {"train": f"0:{len(data.episodes)}"}
    feats = info["features"]
    for key in ("observation.state", "action", "next.reward", "next.done", "timestamp", "frame_index",
                "episode_index", "index", "task_index", "complementary_info.human", "complementary_info.agent_action",
                "complementary_info.mj_state"):  # fmt: skip
        assert key in feats and {"dtype", "shape", "names"} <= feats[key].keys(), key
    assert feats["observation.state"]["names"] == list(OBS_NAMES)
    frames = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    assert set(frames.column_names) == set(feats)
    for name, f in feats.items():  # the parquet columns are what info.json says
        col = frames.schema.field(name).type
        width = col.list_size if hasattr(col, "list_size") else 1
        assert [width] == f["shape"], name
    episodes = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    for key in ("episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                "dataset_to_index", "meta/episodes/chunk_index", "meta/episodes/file_index"):  # fmt: skip
        assert key in episodes[0], key
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    assert tasks.index.name == "task" and list(tasks["task_index"]) == [0]
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 15 and stats["action"]["count"] == [data.steps]
    # every frame: the store's values, bit for bit; episodes are contiguous index ranges
    assert frames.column("index").to_pylist() == list(range(data.steps))
    for row, ep in zip(episodes, data.episodes, strict=True):
        part = frames.slice(row["dataset_from_index"], row["dataset_to_index"] - row["dataset_from_index"])
        c = ep.columns
        assert row["length"] == len(ep) and row["complementary_info.store_episode_id"] == ep.row.id
        np.testing.assert_array_equal(_matrix(part, "observation.state"), c["obs"])
        np.testing.assert_array_equal(_matrix(part, "action"), c["action"])
        np.testing.assert_array_equal(_matrix(part, "complementary_info.agent_action"), c["agent_action"])
        np.testing.assert_array_equal(_matrix(part, "complementary_info.mj_state"), c["mj_state"])
        np.testing.assert_array_equal(part.column("next.reward").to_numpy(), c["reward"])
        np.testing.assert_array_equal(part.column("next.done").to_numpy(), c["terminated"] | c["truncated"])
        np.testing.assert_array_equal(part.column("complementary_info.human").to_numpy(), c["human"])
        np.testing.assert_array_equal(np.asarray(row["complementary_info.final_observation.state"], np.float32),
                                      ep.final_obs)
    with pytest.raises(DatasetExists):
        export_lerobot(store, run, root)


def _matrix(table, name: str) -> np.ndarray:
    col = table.column(name).combine_chunks()
    return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)


def test_parquet_and_csv_tables_have_named_columns_and_the_stores_values(recorded, tmp_path):
    store, run, _ = recorded
    tables.export_tables(store, run, tmp_path / "pq", "parquet")
    tables.export_tables(store, run, tmp_path / "csv", "csv")
    steps = pq.read_table(tmp_path / "pq" / "steps.parquet")
    n = sum(e.n_steps for e in store.episodes(run))
    assert steps.num_rows == n  # every episode, the aborted one too
    obs_cols = [f"obs_{name}" for name in OBS_NAMES]
    assert {"stalled", "handover", "controller", *obs_cols, "action_throttle", "agent_action_yaw"} <= set(
        steps.column_names)
    cols = dict(store.episode_columns(run))
    got = np.stack([steps.column(c).to_numpy() for c in obs_cols], 1)
    want = np.concatenate([cols[e]["obs"] for e in sorted(cols)])
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(_matrix(steps, "mj_state"), np.concatenate([cols[e]["mj_state"] for e in sorted(cols)]))
    import pyarrow.csv as pcsv

    csv_steps = pcsv.read_csv(tmp_path / "csv" / "steps.csv")
    np.testing.assert_array_equal(np.stack([csv_steps.column(c).to_numpy().astype(np.float32) for c in obs_cols], 1),
                                  want)  # fmt: skip
    labels = pq.read_table(tmp_path / "pq" / "labels.parquet").to_pylist()
    assert sorted(lab["user"] or "" for lab in labels) == ["", "alice", "alice"]
    episodes = pq.read_table(tmp_path / "pq" / "episodes.parquet")
    assert "final_obs_pad_radius" in episodes.column_names and "final_obs" not in episodes.column_names


def test_d3rlpy_trains_on_an_exported_dataset(recorded, minari_root, tmp_path, monkeypatch):
    """A user outside the project: d3rlpy's MDPDataset from our Minari export, TD3+BC for 300 steps."""
    import d3rlpy

    store, run, _ = recorded
    export_minari(store, run, "col/d3-v0")
    t = minari_transitions("col/d3-v0", gym.make("col/QuadrotorLanding-v0"))
    ends = t.done.astype(bool) | t.truncated
    dataset = d3rlpy.dataset.MDPDataset(t.obs, t.action, t.reward, t.done, timeouts=t.truncated & ~t.done.astype(bool))
    assert dataset.size() == int(ends.sum())
    monkeypatch.chdir(tmp_path)  # d3rlpy writes its logs under the working folder
    algo = d3rlpy.algos.TD3PlusBCConfig(batch_size=64).create(device="cpu:0")
    losses = algo.fit(dataset, n_steps=300, n_steps_per_epoch=100, show_progress=False,
                      logger_adapter=d3rlpy.logging.NoopAdapterFactory())  # fmt: skip
    assert len(losses) == 3 and all(np.isfinite(v) for _, m in losses for v in m.values())
    actions = algo.predict(t.obs[:32])
    assert actions.shape == (32, 4) and np.abs(actions).max() <= 1.0


def test_the_export_and_import_commands(recorded, minari_root, tmp_path, capsys):
    from app.cli import main

    store, run, path = recorded
    db = ["--db", f"sqlite:///{path}"]
    assert main(["export", "minari", *db, "--run", str(run), "--modes", "intervention", "--format", "arrow",
                 "col/cli-v0"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["episodes"] == len(read_run(store, run).episodes)
    with pytest.raises(SystemExit):  # exists: a usage error naming --overwrite, not a traceback
        main(["export", "minari", *db, "--run", str(run), "col/cli-v0"])
    assert "--overwrite" in capsys.readouterr().err
    assert main(["import", "minari", *db, "col/cli-v0", "--run-name", "from-cli"]) == 0
    new_run = json.loads(capsys.readouterr().out)["run_id"]
    assert store.get_run(new_run).name == "from-cli"
    assert main(["export", "lerobot", *db, "--run", str(run), str(tmp_path / "lr")]) == 0
    assert (tmp_path / "lr" / "meta" / "info.json").is_file()
    for fmt in ("csv", "parquet"):
        assert main(["export", fmt, *db, "--run", str(run), str(tmp_path / fmt)]) == 0
        assert {p.name for p in (tmp_path / fmt).iterdir()} == {f"{n}.{fmt}" for n in ("episodes", "steps", "labels")}


def test_col_train_seeds_its_demonstrations_from_a_minari_export(recorded, minari_root, tmp_path):
    from col_core.learn.run import RunConfig
    from col_core.learn.run import run as train
    from col_core.learn.trainer import TrainConfig

    store, run, _ = recorded
    export_minari(store, run, "col/train-v0")
    cfg = RunConfig(env_id="col/QuadrotorLanding-v0", algo="bc", demos_from="minari:col/train-v0",
                    algo_overrides={"epochs": 2}, train=TrainConfig(final_eval_episodes=1))  # fmt: skip
    final = train(cfg, out=tmp_path / "run")
    human = sum(e.row.human_steps for e in read_run(store, run).episodes)
    assert final["demo_samples"] == human and final["history"] == 1
    assert (tmp_path / "run" / "checkpoints" / "final.pt").is_file()


def test_a_dataset_recorded_elsewhere_imports_as_demonstrations_and_trains(minari_root, tmp_path):
    """A Minari dataset made by someone else (Minari's own writer, no col infos): every step is a
    person's, no MuJoCo state; it becomes a run of demonstrations and D_H."""
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from col_core.learn.demos import collect

    env = gym.make("col/QuadrotorLanding-v0")
    demos, _ = collect(env, QuadrotorPilot(), 2, seed=7)
    buffers = []
    for i in range(2):
        sel = demos.episode == i
        obs = np.vstack([demos.obs[sel], demos.next_obs[sel][-1:]])
        buffers.append(EpisodeBuffer(id=i, observations=obs, actions=demos.action[sel], rewards=demos.reward[sel],
                                     terminations=demos.done[sel].astype(bool), truncations=demos.truncated[sel],
                                     infos={"step": list(range(sel.sum() + 1))}))  # fmt: skip
    minari.create_dataset_from_buffers("elsewhere/pilot-v0", buffers, env="col/QuadrotorLanding-v0",
                                       algorithm_name="scripted", description="not col")  # fmt: skip
    t = minari_transitions("elsewhere/pilot-v0", env)
    assert t.human.all() and len(t) == len(demos)
    np.testing.assert_array_equal(t.obs, demos.obs)
    store = Store(f"sqlite:///{tmp_path / 'col.db'}")
    out = import_minari(store, "elsewhere/pilot-v0")
    back = read_run(store, out["run_id"])
    assert [e.row.mode for e in back.episodes] == ["demonstration"] * 2
    assert all(e.columns["human"].all() and e.columns["mj_state"].shape[1] == 0 for e in back.episodes)
    np.testing.assert_array_equal(np.concatenate([e.columns["obs"] for e in back.episodes]), demos.obs)
    tables.export_tables(store, out["run_id"], tmp_path / "t", "parquet")  # the imported run exports like any
    export_lerobot(store, out["run_id"], tmp_path / "lr")
    steps = pq.read_table(tmp_path / "t" / "steps.parquet")
    assert steps.num_rows == len(demos) and steps.column("mj_state").to_pylist()[0] == []
    store.close()
