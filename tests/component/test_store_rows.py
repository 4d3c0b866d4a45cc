"""The store's typed rows (``app.store.rows``) on both backends: each write read back is a frozen
row whose every field has its declared type (no int where a float is declared, no 0/1 for a
bool, None only where the column may be NULL), the rows' fields are the tables' columns, the JSON
of a row keeps the field order, and every write method refuses positional arguments."""

from __future__ import annotations

import dataclasses
import json
import types
import typing

import numpy as np
import pytest

from app.store import StepRecord, Store, public, rows
from app.store.models import Checkpoint, Episode, Label, Metric, PreferenceLabel, Run, Step, Switch, Token, User

ROW_TYPES = [getattr(rows, n) for n in rows.__all__ if dataclasses.is_dataclass(getattr(rows, n, None))]


@pytest.fixture
def store(store_url):
    s = Store(store_url)
    yield s
    s.close()


def _conforms(value, hint) -> bool:
    """Whether ``value`` is exactly of ``hint`` (bool is not an int here, nor an int a float)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_conforms(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is typing.Any:
        return True
    if origin is dict:
        return type(value) is dict and all(_conforms(k, args[0]) and _conforms(v, args[1]) for k, v in value.items())
    if origin is tuple:
        return type(value) is tuple and all(_conforms(v, args[0]) for v in value)
    return type(value) is hint


def _typed(row):
    """``row`` after checking every field against its annotation."""
    hints = typing.get_type_hints(type(row))
    wrong = {f.name: (getattr(row, f.name), hints[f.name]) for f in dataclasses.fields(row)
             if not _conforms(getattr(row, f.name), hints[f.name])}  # fmt: skip
    assert not wrong, f"{type(row).__name__}: {wrong}"
    return row


def _step(t, who="human", agent=None, gust=None):
    return StepRecord(t, 1000.0 + t, np.full(15, t, np.float32), np.full(4, 0.5, np.float32), agent, who, 1.0,
                      False, False, t == 1, np.arange(6.0), gust, stalled=t == 2)


def _recorded(store):
    """A run with an ended episode (3 steps), an open one, a label, an answer, a checkpoint, a metric
    and a switch; returns (run, ended, open)."""
    run = store.create_run(name="r", env_id="quad", config={"history": 1, "lr": 0.001})
    ended = store.start_episode(run_id=run, index=0, mode="intervention", seed=7, model_hash="h")
    store.add_steps(episode_id=ended, steps=[_step(0), _step(1, "agent", np.zeros(4), np.ones(3)), _step(2, "agent")])
    store.end_episode(episode_id=ended, outcome="landed", success=True, ret=3.0, n_steps=3, human_steps=1,
                      interventions=1, stalled_steps=1, final_obs=np.zeros(15), final_mj_state=np.zeros(6))
    opened = store.start_episode(run_id=run, index=1, mode="evaluation", seed=8, model_hash="h", policy_version=2)
    store.add_label(episode_id=ended, user_id=None, label="good", t_start=0, t_end=2, source="live", window_s=1.5)
    return run, ended, opened


def test_every_read_is_a_frozen_row_of_the_declared_types(store):
    run, ended, opened = _recorded(store)
    uid, token = store.create_user(name="lee", role="labeler")
    store.add_label(episode_id=ended, user_id=uid, label="bad", t_start=1, t_end=1, source="replay", client_id="k")
    store.add_preference(episode_a=ended, a_start=0, a_end=1, episode_b=ended, b_start=1, b_end=2, answer="a",
                         user_id=uid, client_id="p")  # fmt: skip
    store.add_checkpoint(run_id=run, version=1, path="v1.pt", n_samples=3, data_time=1002.0, metrics={"loss": 0.5})
    store.add_metrics(run_id=run, rows=[{"time": 1.0, "version": 1, "name": "loss", "value": 0.5},
                                        {"time": 2.0, "version": None, "name": "seen", "value": 3}])
    store.add_switch(run_id=run, episode_index=1, from_mode="intervention", to_mode="evaluation", reason="manual")
    got = _typed(store.get_run(run))
    assert isinstance(got, rows.RunRow) and (got.episodes, got.steps, got.human_steps) == (2, 3, 1)
    assert got.config == {"history": 1, "lr": 0.001} and got.status == "active"
    assert [_typed(r).id for r in store.list_runs()] == [run]
    assert _typed(store.counts(run)) == rows.RunCounts(episodes=2, steps=3, human_steps=1)
    ep = _typed(store.get_episode(ended))
    assert type(ep) is rows.EpisodeRow and (ep.success, ep.ret, ep.policy_version) == (True, 3.0, None)
    eps = [_typed(e) for e in store.episodes(run)]
    assert [type(e) for e in eps] == [rows.EpisodeWithVotes] * 2 and (eps[0].good, eps[0].bad) == (1, 1)
    assert (eps[1].ended_at, eps[1].outcome, eps[1].success, eps[1].policy_version) == (None, None, None, 2)
    steps = [_typed(s) for s in store.steps(ended)]
    assert [s.t for s in steps] == [0, 1, 2] and steps[0].agent_action is None and steps[1].gust.dtype == np.float32
    assert steps[0].obs.dtype == np.float32 and steps[0].mj_state.dtype == np.float64 and steps[2].stalled is True
    feed = _typed(store.step_feed(run))
    assert len(feed) == 3 and feed.human.tolist() == [True, False, False] and feed.obs.shape == (3, 15)
    labels = [_typed(lab) for lab in store.labels(ended)]
    assert [(lab.user, lab.source, lab.window_s) for lab in labels] == [(None, "live", 1.5), ("lee", "replay", None)]
    assert type(_typed(store.label_by_key(uid, "k"))) is rows.LabelRow
    assert _typed(store.agreement(ended)) == rows.Agreement(good=1, bad=1, agreement=0.5)
    assert store.label_queue(run, uid) == [] and store.label_queue(run) == []  # lee and the local trainer labelled it
    assert [type(_typed(q)) for q in store.label_queue(run, user_id=12345)] == [rows.EpisodeWithVotes]
    (pref,) = store.preferences(run)
    assert _typed(pref).user == "lee" and type(_typed(store.preference_by_key(uid, "p"))) is rows.PreferenceRow
    assert _typed(store.latest_checkpoint(run)).metrics == {"loss": 0.5}
    metrics = [_typed(m) for m in store.metrics(run)]
    assert [(m.version, m.value) for m in metrics] == [(1, 0.5), (None, 3.0)]  # a stored int reads back as a float
    assert _typed(store.latest_metric(run, "seen")).value == 3.0
    assert _typed(store.switches(run)[0]).to_mode == "evaluation"
    user = _typed(store.users()[0])
    assert user.name == "lee" and [type(_typed(t)) for t in user.tokens] == [rows.TokenRow]
    assert _typed(store.user_for_token(token)) == rows.TokenUser(user_id=uid, name="lee", role="labeler", token_id=1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ep.outcome = "missed"  # rows are snapshots: nothing writes through them
    assert not hasattr(ep, "__dict__")  # slots


COLUMNS_LEFT_OUT = {Episode: {"final_obs", "final_mj_state"}, Token: {"user_id", "token_hash"}}


@pytest.mark.parametrize(("row", "model", "extra"), [
    (rows.RunRow, Run, ["episodes", "steps", "human_steps"]), (rows.EpisodeRow, Episode, []),
    (rows.EpisodeWithVotes, Episode, ["good", "bad"]), (rows.StepRow, Step, []), (rows.CheckpointRow, Checkpoint, []),
    (rows.MetricRow, Metric, []), (rows.SwitchRow, Switch, []), (rows.UserRow, User, ["tokens"]),
    (rows.TokenRow, Token, []), (rows.LabelRow, Label, []), (rows.LabelWithUser, Label, ["user"]),
    (rows.PreferenceRow, PreferenceLabel, []), (rows.PreferenceWithUser, PreferenceLabel, ["user"]),
])  # fmt: skip
def test_a_rows_fields_are_its_tables_columns_in_order(row, model, extra):
    # the JSON the browser reads is the fields in this order (a column added to the table must be added here)
    columns = [c.key for c in model.__table__.columns if c.key not in COLUMNS_LEFT_OUT.get(model, ())]
    assert [f.name for f in dataclasses.fields(row)] == columns + extra


def test_every_row_type_is_frozen_and_slotted():
    for cls in ROW_TYPES:
        assert cls.__dataclass_params__.frozen and "__slots__" in cls.__dict__, cls


def test_public_is_the_json_object_in_field_order(store):
    run, ended, _ = _recorded(store)
    store.create_user(name="ana", role="viewer")
    ep = store.episodes(run)[0]
    assert list(public(ep)) == [f.name for f in dataclasses.fields(ep)] and public(ep)["good"] == 1
    assert json.loads(json.dumps(public(store.get_run(run))))["config"] == {"history": 1, "lr": 0.001}
    (user,) = [public(u) for u in store.users()]
    assert list(user["tokens"][0]) == ["id", "prefix", "created_at", "revoked_at", "last_used_at"]


WRITES = [
    ("create_run", ("r", "quad", {})), ("set_run_status", (1, "finished")),
    ("start_episode", (1, 0, "demonstration", 0, "h")), ("set_label", (1, "good")), ("add_steps", (1, [_step(0)])),
    ("end_episode", (1, "landed", True, 1.0, 1, 1, 0)), ("add_checkpoint", (1, 1, "v1.pt", 1, 1.0, {})),
    ("add_metrics", (1, [{"time": 1.0, "name": "x", "value": 1.0}])), ("add_switch", (1,)),
    ("create_user", ("lee", "labeler")), ("add_token", (1,)), ("revoke_token", ("abcdef",)), ("revoke_user", ("lee",)),
    ("add_label", (1, None, "good", 0, 0, "replay")), ("add_preference", (1, 0, 0, 1, 1, 1, "a")),
]  # fmt: skip


@pytest.mark.parametrize(("method", "args"), WRITES, ids=[w[0] for w in WRITES])
def test_a_write_refuses_positional_arguments_and_writes_nothing(sqlite_url, method, args):
    with Store(sqlite_url) as store:
        with pytest.raises(TypeError, match="positional"):
            getattr(store, method)(*args)
        assert store.list_runs() == [] and store.users() == []
