"""The store on both backends (a SQLite file and a PostgreSQL database, see ``store_url`` in
conftest.py): schema and migrations, exact round trips of arrays, floats, booleans and JSON,
validation, the worker's feed, checkpoints, metrics, CSV export, threads sharing one store, and two
processes sharing one database (including a writer killed with SIGKILL mid-transaction).
SQLite-only: the pragmas and the file; PostgreSQL-only: the column types."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, inspect
from sqlalchemy.engine import make_url

from app.store import StepRecord, Store, StoreError, public, repo
from app.store.models import Base
from app.store.rows import RunCounts
from tests.helpers import REPO_ROOT

REVISIONS = [r.revision for r in reversed(list(ScriptDirectory.from_config(repo.alembic_config()).walk_revisions()))]
HEAD = REVISIONS[-1]


@pytest.fixture
def url(store_url):
    return store_url


@pytest.fixture
def store(url):
    s = Store(url)
    yield s
    s.close()


def _backend(url):
    return make_url(url).get_backend_name()


def _rec(t, controller="human", k=0.0, agent=None, handover=False, wall=None, reward=1.0):
    """A valid step whose obs/action encode (t, k) so that rows can be told apart."""
    obs = (np.arange(15, dtype=np.float32) + np.float32(t) + np.float32(k)).astype(np.float32)
    action = np.array([t, -t, k, 0.5], np.float32)
    wall = 1000.0 + t if wall is None else wall
    return StepRecord(t, wall, obs, action, agent, controller, reward, False, False, handover, np.arange(7.0), None)


def _episode(store, run=None, index=0, mode="demonstration"):
    run = store.create_run(name="r", env_id="quad", config={"lr": 1e-3}) if run is None else run
    return run, store.start_episode(run_id=run, index=index, mode=mode, seed=7, model_hash="abc")


def _child(code, *args, stdin=None):
    """A second Python process running `code` from the repository root."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code), *args],
        cwd=REPO_ROOT, env=env, stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


# ----------------------------------------------------------------------------- schema


def _schema_matches_models(conn):
    tables = set(inspect(conn).get_table_names())
    assert {"alembic_version", "runs", "episodes", "steps", "checkpoints", "metrics"} <= tables
    assert conn.exec_driver_sql("SELECT version_num FROM alembic_version").scalars().all() == [HEAD]
    assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    index_names = {ix["name"] for ix in inspect(conn).get_indexes("steps")}
    assert {"ix_steps_run_controller_id", "ix_steps_episode_id", "ix_steps_run_id"} <= index_names


def test_migrations_create_the_schema_of_the_models(store):
    with store._engine.connect() as conn:
        _schema_matches_models(conn)


def test_migrations_one_at_a_time_from_empty_to_head_down_to_base_and_up_again(url):
    _, engine = repo._make_engine(url)  # the store's own engine settings (SQLite: pragmas, BEGIN IMMEDIATE)

    def migrate(fn, rev):
        with engine.begin() as conn:
            fn(repo.alembic_config(conn), rev)

    def version():
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_heads()

    try:
        assert version() == ()
        for rev in REVISIONS:
            migrate(command.upgrade, rev)
            assert version() == (rev,)
        with engine.connect() as conn:
            _schema_matches_models(conn)
        migrate(command.downgrade, "base")
        with engine.connect() as conn:
            assert set(inspect(conn).get_table_names()) <= {"alembic_version"}
        assert version() == ()
        migrate(command.upgrade, "head")
    finally:
        engine.dispose()
    with Store(url) as s:  # a store opens the migrated database as it is
        assert s.list_runs() == []
        with s._engine.connect() as conn:
            _schema_matches_models(conn)


def test_reopening_is_a_no_op_upgrade_that_keeps_data(url):
    with Store(url) as s:
        run = s.create_run(name="keep", env_id="quad", config={"a": [1, 2]})
    with Store(url) as s:
        assert s.get_run(run).config == {"a": [1, 2]}
        with s._engine.connect() as conn:
            assert conn.exec_driver_sql("SELECT count(*) FROM alembic_version").scalar() == 1


OPEN_AT_ONCE = """
import sys
from app.store import Store
print("ready", flush=True)
sys.stdin.readline()
with Store(sys.argv[1]) as s:
    s.create_run(name="r", env_id="quad", config={})
print("ok", flush=True)
"""


def test_processes_opening_an_empty_database_at_once_migrate_it_once(url, request):
    children = [_child(OPEN_AT_ONCE, url, stdin=subprocess.PIPE) for _ in range(3)]
    for c in children:
        assert c.stdout.readline().strip() == "ready", c.stderr.read()
    for c in children:  # released together: each finds an empty database
        c.stdin.write("go\n")
        c.stdin.flush()
    results = [c.communicate(timeout=60) for c in children]
    for c, (out, err) in zip(children, results, strict=True):
        assert c.returncode == 0 and out.strip().endswith("ok"), err
    with Store(url) as s:
        assert len(s.list_runs()) == 3
        with s._engine.connect() as conn:
            _schema_matches_models(conn)


def test_sqlite_pragmas_and_file(sqlite_url):
    with Store(sqlite_url) as store, store._engine.connect() as conn:
        pragma = lambda name: conn.exec_driver_sql(f"PRAGMA {name}").scalar()
        assert pragma("journal_mode") == "wal"
        assert pragma("foreign_keys") == 1
        assert pragma("synchronous") == 1  # NORMAL
        assert pragma("busy_timeout") == repo.BUSY_TIMEOUT_MS
    assert Path(sqlite_url.removeprefix("sqlite:///")).is_file()  # its folder was created


@pytest.mark.postgresql
def test_postgresql_column_types(pg_url):
    with Store(pg_url) as store, store._engine.connect() as conn:
        ins = inspect(conn)
        types = {(t, c["name"]): str(c["type"]) for t in ("runs", "episodes", "steps") for c in ins.get_columns(t)}
        assert {types["steps", k] for k in ("obs", "action", "agent_action", "mj_state", "gust")} == {"BYTEA"}
        assert {types["steps", k] for k in ("wall_time", "reward")} == {"DOUBLE PRECISION"}
        assert {types["steps", k] for k in ("terminated", "truncated", "handover")} == {"BOOLEAN"}
        assert types["episodes", "success"] == "BOOLEAN" and types["runs", "config"] == "JSON"
        assert conn.exec_driver_sql("SHOW server_encoding").scalar() == "UTF8"


# ----------------------------------------------------------------------------- values


def test_json_floats_booleans_and_big_integers_round_trip(store):
    config = {"lr": 1e-3, "third": 1 / 3, "tiny": 5e-324, "big": 2**62, "neg": -(2**53) - 1, "none": None,
              "flags": [True, False], "nested": {"ünïcødé ☃": ["a", {"b": [1.5, -0.0]}]}, "empty": {}}  # fmt: skip
    run = store.create_run(name="naïve ☃", env_id="col/Quadrotor-v0", config=config)
    got = store.get_run(run)
    assert got.config == config and got.name == "naïve ☃"
    assert json.dumps(got.config, sort_keys=True) == json.dumps(config, sort_keys=True)  # same floats, same types
    assert type(got.created_at) is float
    metrics = {"loss": np.nextafter(1.0, 2.0).item(), "n": 3, "ok": True, "per": [0.1, 0.2]}
    store.add_checkpoint(run_id=run, version=1, path="v1.pt", n_samples=2**31 - 1, data_time=1700000000.000001, metrics=metrics)
    ck = store.latest_checkpoint(run)
    assert ck.metrics == metrics and ck.data_time == 1700000000.000001 and ck.n_samples == 2**31 - 1
    values = [np.nextafter(1.0, 2.0).item(), 5e-324, 1.7976931348623157e308, -0.0, 1 / 3, -1e-300]
    store.add_metrics(run_id=run, rows=[{"time": 1700000000.0 + i * 1e-6, "version": 2**31 - 1, "name": "v", "value": v}
                            for i, v in enumerate(values)])  # fmt: skip
    got = store.metrics(run)
    assert [m.value for m in got] == values  # (SQLite REAL keeps no -0.0: compares equal to 0.0)
    assert [m.time for m in got] == [1700000000.0 + i * 1e-6 for i in range(len(values))]
    ep = store.start_episode(run_id=run, index=0, mode="evaluation", seed=0, model_hash="h")
    store.end_episode(episode_id=ep, outcome="missed", success=False, ret=5e-324, n_steps=0, human_steps=0, interventions=0)
    e = store.get_episode(ep)
    assert e.success is False and e.ret == 5e-324
    ep2 = store.start_episode(run_id=run, index=1, mode="evaluation", seed=0, model_hash="h")
    store.end_episode(episode_id=ep2, outcome="timeout", success=None, ret=None, n_steps=0, human_steps=0, interventions=0)
    assert store.get_episode(ep2).success is None and store.get_episode(ep2).ret is None


def test_seeds_beyond_32_bits(store, url, request):
    # The sim's seeds are config.seed * 100_003 + index: `col serve --seed 21475` already passes 2**31.
    run = store.create_run(name="r", env_id="quad", config={})
    ep = store.start_episode(run_id=run, index=0, mode="demonstration", seed=21475 * 100_003, model_hash="abc")
    ep2 = store.start_episode(run_id=run, index=1, mode="demonstration", seed=2**63 - 1, model_hash="abc")
    assert store.get_episode(ep).seed == 21475 * 100_003 and store.get_episode(ep2).seed == 2**63 - 1


# ----------------------------------------------------------------------------- runs and episodes


def test_runs_and_counts(store):
    a, ea = _episode(store)
    b, eb = _episode(store)
    store.start_episode(run_id=a, index=1, mode="intervention", seed=0, model_hash="abc", policy_version=3)
    store.add_steps(episode_id=ea, steps=[_rec(0), _rec(1, "agent"), _rec(2)])
    store.add_steps(episode_id=eb, steps=[_rec(0, "agent")])
    assert store.counts(a) == RunCounts(episodes=2, steps=3, human_steps=2)
    by_id = {r.id: r for r in store.list_runs()}
    assert (by_id[a].episodes, by_id[a].steps, by_id[a].human_steps) == (2, 3, 2)
    assert (by_id[b].episodes, by_id[b].steps, by_id[b].human_steps) == (1, 1, 0)
    assert store.get_run(a).status == "active" and store.get_run(999) is None
    store.set_run_status(run_id=a, status="finished")
    assert store.get_run(a).status == "finished"
    assert [e.index for e in store.episodes(a)] == [0, 1]
    assert store.episodes(a)[1].policy_version == 3
    with pytest.raises(StoreError):
        store.start_episode(run_id=a, index=1, mode="intervention", seed=0, model_hash="abc")  # index taken in this run
    with pytest.raises(StoreError):
        store.start_episode(run_id=a, index=2, mode="flying", seed=0, model_hash="abc")


def test_end_episode_once_and_unknown_ids(store):
    _, ep = _episode(store)
    store.add_steps(episode_id=ep, steps=[_rec(0)])
    store.end_episode(episode_id=ep, outcome="landed", success=True, ret=12.5, n_steps=1, human_steps=1, interventions=0)
    got = store.get_episode(ep)
    assert (got.outcome, got.success, got.ret, got.n_steps) == ("landed", True, 12.5, 1)
    assert got.ended_at >= got.started_at
    with pytest.raises(StoreError, match="already ended"):
        store.end_episode(episode_id=ep, outcome="missed", success=False, ret=0.0, n_steps=1, human_steps=1, interventions=0)
    assert store.get_episode(ep).outcome == "landed"
    with pytest.raises(StoreError, match="already ended"):
        store.add_steps(episode_id=ep, steps=[_rec(1)])
    with pytest.raises(StoreError, match="unknown"):
        store.end_episode(episode_id=12345, outcome="landed", success=True, ret=0.0, n_steps=0, human_steps=0, interventions=0)
    with pytest.raises(StoreError, match="unknown"):
        store.add_steps(episode_id=12345, steps=[_rec(0)])
    with pytest.raises(StoreError, match="unknown"):
        store.set_label(episode_id=12345, label="good")
    with pytest.raises(StoreError):
        store.start_episode(run_id=12345, index=0, mode="demonstration", seed=0, model_hash="abc")  # no such run (foreign key)
    store.set_label(episode_id=ep, label="good")
    assert store.get_episode(ep).label == "good" and store.get_episode(12345) is None


def test_mark_interrupted_closes_only_open_episodes_with_recomputed_counts(store):
    run, done = _episode(store)
    store.add_steps(episode_id=done, steps=[_rec(0)])
    store.end_episode(episode_id=done, outcome="landed", success=True, ret=9.0, n_steps=5, human_steps=4, interventions=3)  # deliberately not what the steps say
    open_ = store.start_episode(run_id=run, index=1, mode="intervention", seed=0, model_hash="abc")
    store.add_steps(episode_id=open_, steps=[
        _rec(0, "agent", reward=0.5), _rec(1, "human", handover=True, reward=1.0), _rec(2, "human", reward=1.0),
        _rec(3, "agent", handover=True, reward=0.5), _rec(4, "human", handover=True, reward=2.0),
    ])  # fmt: skip
    empty = store.start_episode(run_id=run, index=2, mode="autonomous", seed=0, model_hash="abc")
    assert store.mark_interrupted() == 2
    o, e, d = store.get_episode(open_), store.get_episode(empty), store.get_episode(done)
    assert o.outcome == "interrupted" and o.ended_at is not None
    assert (o.n_steps, o.human_steps, o.interventions, o.ret) == (5, 3, 2, 5.0)
    assert (e.outcome, e.n_steps, e.human_steps, e.interventions) == ("interrupted", 0, 0, 0)
    assert (d.outcome, d.n_steps, d.human_steps, d.interventions, d.ret) == ("landed", 5, 4, 3, 9.0)
    assert store.mark_interrupted() == 0


# ----------------------------------------------------------------------------- steps


def test_steps_round_trip_exactly(store):
    run, ep = _episode(store)
    rng = np.random.default_rng(0)
    special = np.array([np.finfo(np.float32).tiny / 2, np.finfo(np.float32).max, -0.0, 1e-38, 1 / 3], np.float32)
    obs = rng.standard_normal((3, 15)).astype(np.float32)
    obs[0, :5] = special
    recs = [
        StepRecord(0, 1700000000.123456, obs[0], rng.standard_normal(4).astype(np.float32), None, "human",
                   -1.25, False, False, False, rng.standard_normal(37), None),
        StepRecord(1, 1700000000.223456, obs[1], rng.standard_normal(4).astype(np.float32),
                   rng.standard_normal(4).astype(np.float32), "agent", 0.1, False, True, True,
                   np.array([np.pi, -1e300, 5e-324]), np.array([0.1, -0.2, 0.3], np.float32)),
        StepRecord(2, 1700000000.323456, list(obs[2]), [0.0, 1.0, -1.0, 0.25], None, "human",
                   3.0, True, False, True, [1.0], None),
    ]  # fmt: skip
    store.add_steps(episode_id=ep, steps=recs)
    got = store.steps(ep)
    assert [g.t for g in got] == [0, 1, 2]
    for g, r in zip(got, recs, strict=True):
        assert g.obs.dtype == np.float32 and g.action.dtype == np.float32
        assert g.mj_state.dtype == np.float64
        np.testing.assert_array_equal(g.obs, np.asarray(r.obs, np.float32))
        np.testing.assert_array_equal(g.action, np.asarray(r.action, np.float32))
        np.testing.assert_array_equal(g.mj_state, np.asarray(r.mj_state, np.float64))
        assert (g.agent_action is None) == (r.agent_action is None)
        assert (g.gust is None) == (r.gust is None)
        assert (g.controller, g.reward, g.wall_time) == (r.controller, r.reward, r.wall_time)
        assert type(g.reward) is type(g.wall_time) is float
        flags = (g.terminated, g.truncated, g.handover)
        assert flags == (r.terminated, r.truncated, r.handover) and {type(f) for f in flags} == {bool}
        assert g.episode_id == ep and g.run_id == run
    np.testing.assert_array_equal(got[1].agent_action, recs[1].agent_action)
    assert got[1].mj_state.tobytes() == np.array([np.pi, -1e300, 5e-324]).tobytes()  # bit for bit
    np.testing.assert_array_equal(got[1].gust, recs[1].gust)
    assert np.signbit(got[0].obs[2])  # -0.0 kept
    got[0].obs[0] = 1.0  # decoded arrays are writable copies


BAD = {
    "obs too short": dict(obs=np.zeros(14, np.float32)),
    "obs 2-D": dict(obs=np.zeros((1, 15), np.float32)),
    "action too long": dict(action=np.zeros(5, np.float32)),
    "NaN in obs": dict(obs=np.r_[np.zeros(14), np.nan].astype(np.float32)),
    "inf in action": dict(action=np.array([0, 0, np.inf, 0], np.float32)),
    "NaN in agent_action": dict(agent_action=np.array([0, np.nan, 0, 0], np.float32)),
    "agent_action wrong length": dict(agent_action=np.zeros(3, np.float32)),
    "bad controller": dict(controller="robot"),
    "gust wrong length": dict(gust=np.zeros(2, np.float32)),
    "NaN reward": dict(reward=float("nan")),
    "non-integer t": dict(t=1.5),
    "text obs": dict(obs=["a"] * 15),
}


@pytest.mark.parametrize("bad", BAD.values(), ids=BAD.keys())
def test_a_bad_record_refuses_the_whole_batch(store, bad):
    run, ep = _episode(store)
    batch = [_rec(t) for t in range(5)]
    batch[3] = replace(batch[3], **bad)
    with pytest.raises(StoreError, match="step 3"):
        store.add_steps(episode_id=ep, steps=batch)
    assert store.counts(run).steps == 0 and store.steps(ep) == []
    store.add_steps(episode_id=ep, steps=[_rec(t) for t in range(5)])
    store.add_steps(episode_id=ep, steps=[])
    assert store.counts(run).steps == 5


def test_concurrent_writer_threads_share_one_store(store):
    run = store.create_run(name="r", env_id="quad", config={})
    eps = [store.start_episode(run_id=run, index=i, mode="demonstration", seed=0, model_hash="abc") for i in range(4)]
    errors = []

    def write(ep):
        try:
            for b in range(10):
                store.add_steps(episode_id=ep, steps=[_rec(b * 5 + t) for t in range(5)])
        except Exception as e:  # noqa: BLE001 - reported by the assertion below
            errors.append(e)

    threads = [threading.Thread(target=write, args=(ep,)) for ep in eps]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert errors == []
    steps = [store.steps(ep) for ep in eps]
    assert [[s.t for s in st] for st in steps] == [list(range(50))] * 4  # each batch whole and in order
    assert len({s.id for st in steps for s in st}) == 200
    assert store.counts(run) == RunCounts(episodes=4, steps=200, human_steps=200)
    assert store.human_samples(run)[2].shape == (200, 15)


# ----------------------------------------------------------------------------- the worker's feed


def test_human_samples_filters_by_run_controller_and_after_id(store):
    run, ep = _episode(store)
    _, ep_other = _episode(store)
    recs = [_rec(t, "human" if t % 3 else "agent", wall=2000.0 - t) for t in range(9)]  # wall not monotone
    store.add_steps(episode_id=ep, steps=recs)
    store.add_steps(episode_id=ep_other, steps=[_rec(t, "human", k=100) for t in range(4)])
    human = [r for r in recs if r.controller == "human"]

    last, newest, obs, act = store.human_samples(run)
    assert obs.shape == (6, 15) and act.shape == (6, 4) and obs.dtype == act.dtype == np.float32
    np.testing.assert_array_equal(obs, np.stack([r.obs for r in human]))
    np.testing.assert_array_equal(act, np.stack([r.action for r in human]))
    assert newest == max(r.wall_time for r in human)
    step_ids = [s.id for s in store.steps(ep) if s.controller == "human"]
    assert last == step_ids[-1]

    again = store.human_samples(run, after_id=last)
    assert again[0] == last and again[1] is None and again[2].shape == (0, 15) and again[3].shape == (0, 4)

    mid = store.human_samples(run, after_id=step_ids[2])
    np.testing.assert_array_equal(mid[2], np.stack([r.obs for r in human[3:]]))
    capped = store.human_samples(run, limit=2)
    assert capped[0] == step_ids[1] and len(capped[2]) == 2

    store.add_steps(episode_id=ep, steps=[_rec(9, "human", k=0.5), _rec(10, "agent")])
    new_last, _, new_obs, _ = store.human_samples(run, after_id=last)
    assert new_last > last and len(new_obs) == 1
    np.testing.assert_array_equal(new_obs[0], _rec(9, k=0.5).obs)


# ----------------------------------------------------------------------------- checkpoints, metrics


def test_checkpoints_latest_by_version(store):
    run = store.create_run(name="r", env_id="quad", config={})
    other = store.create_run(name="o", env_id="quad", config={})
    assert store.latest_checkpoint(run) is None
    for v in (1, 3, 2):
        store.add_checkpoint(run_id=run, version=v, path=f"data/checkpoints/run-{run}/v{v}.pt", n_samples=10 * v, data_time=100.0 + v, metrics={"loss": 1.0 / v})
    latest = store.latest_checkpoint(run)
    assert (latest.version, latest.n_samples, latest.data_time) == (3, 30, 103.0)
    assert latest.path.endswith("v3.pt") and latest.metrics == {"loss": 1.0 / 3}
    assert [c.version for c in store.checkpoints(run)] == [1, 2, 3]
    with pytest.raises(StoreError):
        store.add_checkpoint(run_id=run, version=3, path="dup.pt", n_samples=0, data_time=0.0, metrics={})
    assert store.latest_checkpoint(other) is None and store.checkpoints(other) == []


def test_metrics_after_id_and_nan_refused(store):
    run = store.create_run(name="r", env_id="quad", config={})
    store.add_metrics(run_id=run, rows=[{"time": 1.0, "version": None, "name": "loss", "value": 0.5},
                            {"time": 2.0, "version": 1, "name": "loss", "value": 0.25}])  # fmt: skip
    rows = store.metrics(run)
    assert [(m.name, m.value, m.version) for m in rows] == [("loss", 0.5, None), ("loss", 0.25, 1)]
    assert rows[0].id < rows[1].id
    assert [m.value for m in store.metrics(run, after_id=rows[0].id)] == [0.25]
    assert store.metrics(run, after_id=rows[1].id) == []
    with pytest.raises(StoreError, match="finite"):
        store.add_metrics(run_id=run, rows=[{"time": 3.0, "version": 2, "name": "ok", "value": 1.0},
                                {"time": 3.0, "version": 2, "name": "loss", "value": float("nan")}])  # fmt: skip
    with pytest.raises(StoreError):
        store.add_metrics(run_id=run, rows=[{"time": 3.0, "name": "no value"}])
    assert len(store.metrics(run)) == 2


# ----------------------------------------------------------------------------- columns for the exports


def test_episode_columns_and_final_states_are_the_stored_steps(store, monkeypatch):
    from app.store import columns

    monkeypatch.setattr(columns, "CHUNK", 3)  # episodes cut across chunks
    run, ep = _episode(store)
    _, ep2 = _episode(store, run, index=1, mode="intervention")
    agent = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
    store.add_steps(episode_id=ep, steps=[_rec(t, "human") for t in range(5)])
    store.add_steps(episode_id=ep2, steps=[_rec(t, "agent", k=1.0, agent=agent) for t in range(4)])
    final, state = np.full(15, 2.5, np.float32), np.linspace(0, 1, 7)
    store.end_episode(episode_id=ep, outcome="landed", success=True, ret=1.0, n_steps=5, human_steps=5, interventions=0, final_obs=final, final_mj_state=state)
    store.end_episode(episode_id=ep2, outcome="timeout", success=False, ret=0.0, n_steps=4, human_steps=0, interventions=0)  # no final state (as before migration 0006)
    cols = dict(store.episode_columns(run))
    assert list(cols) == [ep, ep2]
    for eid in (ep, ep2):
        rows = store.steps(eid)
        np.testing.assert_array_equal(cols[eid]["obs"], np.stack([r.obs for r in rows]))
        np.testing.assert_array_equal(cols[eid]["mj_state"], np.stack([r.mj_state for r in rows]))
        assert cols[eid]["t"].tolist() == [r.t for r in rows]
        assert cols[eid]["human"].tolist() == [r.controller == "human" for r in rows]
    assert np.isnan(cols[ep]["agent_action"]).all() and (cols[ep2]["agent_action"] == agent).all()
    assert np.isnan(cols[ep]["gust"]).all()
    finals = store.final_states(run)
    np.testing.assert_array_equal(finals[ep][0], final)
    np.testing.assert_array_equal(finals[ep][1], state)
    assert finals[ep2] == (None, None)
    assert "final_obs" not in public(store.get_episode(ep)) and "final_obs" not in public(store.episodes(run)[0])  # JSON-safe
    assert list(dict(store.episode_columns(run, [ep2]))) == [ep2]
    with pytest.raises(StoreError, match="final_obs"):
        _, ep3 = _episode(store, run, index=2)
        store.end_episode(episode_id=ep3, outcome="landed", success=True, ret=1.0, n_steps=0, human_steps=0, interventions=0, final_obs=np.zeros(3))


# ----------------------------------------------------------------------------- CSV export


def test_export_csv_header_and_rows(store, monkeypatch):
    monkeypatch.setattr(repo, "CSV_CHUNK", 3)  # several chunks for 8 rows
    run, ep = _episode(store)
    ep2 = store.start_episode(run_id=run, index=1, mode="intervention", seed=0, model_hash="abc")
    store.add_steps(episode_id=ep, steps=[_rec(t, "human") for t in range(5)])
    agent = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
    store.add_steps(episode_id=ep2, steps=[_rec(t, "agent", agent=agent) for t in range(3)])
    f = io.StringIO()
    assert store.export_steps_csv(run, f) == 8
    f.seek(0)
    rows = list(csv.DictReader(f))
    header = list(rows[0])
    assert header[:10] == ["episode", "mode", "t", "wall_time", "controller", "reward", "terminated", "truncated",
                           "handover", "stalled"]  # fmt: skip
    names = ["x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "p", "q", "r", "pad_u", "pad_v", "pad_radius"]
    sticks = ["roll", "pitch", "yaw", "throttle"]
    assert header[10:] == [f"obs_{n}" for n in names] + [f"action_{n}" for n in sticks] + [
        f"agent_action_{n}" for n in sticks
    ]
    assert len(rows) == 8
    assert [(r["episode"], r["mode"], r["t"]) for r in rows[4:6]] == [("0", "demonstration", "4"),
                                                                      ("1", "intervention", "0")]  # fmt: skip
    assert rows[0]["agent_action_roll"] == "" and np.float32(rows[5]["agent_action_roll"]) == agent[0]
    assert np.float32(rows[7]["obs_pad_radius"]) == _rec(2).obs[14] and rows[7]["controller"] == "agent"
    assert rows[0]["handover"] == "0" and rows[0]["stalled"] == "0" and float(rows[1]["wall_time"]) == 1001.0


# ----------------------------------------------------------------------------- two processes


READER = """
import json, sys, time
from app.store import Store
store = Store(sys.argv[1]); run, expected = int(sys.argv[2]), int(sys.argv[3])
print("ready", flush=True)
last, seen, polls, t0 = 0, 0, 0, time.time()
while seen < expected and time.time() - t0 < 30:
    new_last, _, obs, act = store.human_samples(run, after_id=last)
    assert new_last >= last and obs.shape[0] == act.shape[0]
    assert (obs[:, 0] >= 0).all()  # every row decoded from a whole record
    seen, last, polls = seen + len(obs), new_last, polls + 1
    store.add_metrics(run_id=run, rows=[{"time": time.time(), "version": None, "name": "seen", "value": seen}])
print(json.dumps({"seen": seen, "polls": polls}), flush=True)
"""


def test_a_second_process_reads_and_writes_while_this_one_writes(url):
    store = Store(url)
    run, ep = _episode(store)
    n_batches, per_batch = 40, 30
    expected = n_batches * per_batch // 2
    child = _child(READER, url, str(run), str(expected))
    assert child.stdout.readline().strip() == "ready", child.stderr.read()
    for b in range(n_batches):
        store.add_steps(episode_id=ep, steps=[_rec(b * per_batch + t, "human" if t % 2 else "agent") for t in range(per_batch)])
    out, err = child.communicate(timeout=60)
    assert child.returncode == 0, err
    result = json.loads(out.strip().splitlines()[-1])
    assert result["seen"] == expected
    assert len(store.metrics(run)) == result["polls"]  # every write of the reader landed too
    store.close()


# The child commits an episode of 10 steps, then, in a transaction it never commits, copies them
# (t + 10) and labels the episode; it prints the count its transaction sees and waits to be killed.
WRITER_KILLED = """
import sys, time
import numpy as np
from app.store import Store, StepRecord
store = Store(sys.argv[1])
run = store.create_run(name="r", env_id="quad", config={})
ep = store.start_episode(run_id=run, index=0, mode="demonstration", seed=0, model_hash="abc")
store.add_steps(episode_id=ep, steps=[StepRecord(t, 1.0 + t, np.zeros(15), np.zeros(4), None, "human", 0.0, False,
                                                 False, False, np.zeros(3), None) for t in range(10)])
COPY = ("INSERT INTO steps (episode_id, run_id, t, wall_time, obs, action, agent_action, controller, reward, "
        "terminated, truncated, handover, mj_state, gust) SELECT episode_id, run_id, t + 10, wall_time, obs, "
        "action, agent_action, controller, reward, terminated, truncated, handover, mj_state, gust FROM steps")
if sys.argv[1].startswith("sqlite"):
    import sqlite3
    raw = sqlite3.connect(sys.argv[1].removeprefix("sqlite:///"), isolation_level=None)
    raw.execute("BEGIN IMMEDIATE")
    run_sql = lambda sql: raw.execute(sql)
else:
    from sqlalchemy import create_engine
    raw = create_engine(sys.argv[1]).connect()  # its transaction begins at the first statement
    run_sql = lambda sql: raw.exec_driver_sql(sql)
run_sql(COPY)
run_sql("UPDATE episodes SET label = 'uncommitted'")  # PostgreSQL: holds the episode's row lock
print(run_sql("SELECT count(*) FROM steps").fetchone()[0], flush=True)
time.sleep(60)
"""


def _open_transactions(url):
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return conn.exec_driver_sql(
                "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() "
                "AND state IN ('idle in transaction', 'idle in transaction (aborted)')").scalar()  # fmt: skip
    finally:
        engine.dispose()


def test_committed_steps_survive_a_killed_writer(url):
    child = _child(WRITER_KILLED, url)
    try:
        assert child.stdout.readline().strip() == "20", child.stderr.read()  # 20 inside its open transaction
        with Store(url) as reader:  # SQLite WAL / PostgreSQL MVCC: readable while the writer holds its transaction
            assert reader.counts(1).steps == 10 and reader.get_episode(1).label is None
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.communicate(timeout=10)
    assert child.returncode == -signal.SIGKILL
    if _backend(url) == "postgresql":  # the server notices the dead client and rolls its transaction back
        deadline = time.monotonic() + 10
        while _open_transactions(url) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _open_transactions(url) == 0
    with Store(url) as store:
        assert store.counts(1) == RunCounts(episodes=1, steps=10, human_steps=10)
        assert [s.t for s in store.steps(1)] == list(range(10))
        assert store.mark_interrupted() == 1  # (on PostgreSQL this waits for the dead writer's row lock)
        ep = store.get_episode(1)
        assert (ep.outcome, ep.n_steps, ep.human_steps, ep.label) == ("interrupted", 10, 10, None)
        _, ep2 = _episode(store, run=1, index=1)  # the database takes writes again
        store.add_steps(episode_id=ep2, steps=[_rec(0)])
        assert store.counts(1).steps == 11
        last, _, obs, _ = store.human_samples(1)
        assert len(obs) == 11 and last == store.steps(ep2)[0].id  # the feed skips the lost rows' ids


def test_switches_are_logged_in_order_and_refuse_a_non_change(store):
    run = store.create_run(name="r", env_id="env", config={})
    other = store.create_run(name="o", env_id="env", config={})
    store.add_switch(run_id=run, episode_index=4, from_mode="demonstration", to_mode="intervention",
                     reason="budget: 4 demonstration episodes", at=10.0)
    store.add_switch(run_id=run, episode_index=8, from_mode="intervention", to_mode="evaluation", reason="manual")
    store.add_switch(run_id=other, episode_index=1, from_mode="demonstration", to_mode="rl", reason="manual")
    rows = store.switches(run)
    assert [(r.episode_index, r.from_mode, r.to_mode, r.reason) for r in rows] == [
        (4, "demonstration", "intervention", "budget: 4 demonstration episodes"),
        (8, "intervention", "evaluation", "manual")]
    assert rows[0].time == 10.0 and rows[1].time > 10.0
    with pytest.raises(StoreError):
        store.add_switch(run_id=run, episode_index=9, from_mode="rl", to_mode="rl", reason="manual")
    assert len(store.switches(run)) == 2
