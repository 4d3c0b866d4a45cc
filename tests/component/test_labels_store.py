"""Users, tokens and labels in the store, on both backends (``store_url`` in conftest.py): token
hashing and revocation, idempotent and race-safe labels, range validation, the labelling queue's
order and the agreement maths."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from sqlalchemy import false

from app.store import StepRecord, Store, StoreError, hash_token, public, repo, users
from app.store import labels as store_labels
from app.store.rows import Agreement, TokenUser


@pytest.fixture
def store(store_url):
    s = Store(store_url)
    yield s
    s.close()


def _ended(store, run, index, n_steps=10):
    ep = store.start_episode(run_id=run, index=index, mode="autonomous", seed=0, model_hash="abc")
    store.end_episode(episode_id=ep, outcome="landed", success=True, ret=1.0, n_steps=n_steps, human_steps=0, interventions=0)
    return ep


def _step(t):
    return StepRecord(t, 1000.0 + t, np.zeros(15), np.zeros(4), None, "agent", 0.0, False, False, False,
                      np.zeros(3), None)  # fmt: skip


# ----------------------------------------------------------------------------- users and tokens


def test_tokens_are_random_hashed_and_resolve_to_their_user(store):
    uid, token = store.create_user(name="lee", role="labeler")
    _, other = store.create_user(name="vic", role="viewer")
    assert len(token) == 43 and token != other  # 32 random bytes, URL-safe base64
    assert store.user_for_token(token) == TokenUser(user_id=uid, name="lee", role="labeler", token_id=1)
    assert store.user_for_token("x" + token[1:]) is None and store.user_for_token("") is None
    assert store.user_for_token(None) is None and store.user_for_token("y" * 10_000) is None
    with store._engine.connect() as conn:
        rows = conn.exec_driver_sql("SELECT token_hash, prefix FROM tokens ORDER BY id").all()
    assert rows[0] == (hash_token(token), token[:6])
    listed = store.users()
    assert [(u.name, u.role, u.revoked_at) for u in listed] == [("lee", "labeler", None),
                                                                          ("vic", "viewer", None)]  # fmt: skip
    assert set(public(listed[0].tokens[0])) == {"id", "prefix", "created_at", "revoked_at", "last_used_at"}
    assert token not in repr(listed) and hash_token(token) not in repr(listed)


def test_user_names_and_roles_are_validated(store):
    store.create_user(name="ana", role="trainer")
    for name, role in [("ana", "viewer"), ("", "viewer"), ("a b", "viewer"), ("-x", "viewer"), ("x" * 65, "viewer"),
                       ("bob", "admin")]:  # fmt: skip
        with pytest.raises(StoreError):
            store.create_user(name=name, role=role)
    assert [u.name for u in store.users()] == ["ana"]


def test_revoking_a_token_or_a_user(store):
    uid, first = store.create_user(name="lee", role="labeler")
    second = store.add_token(user_id=uid)
    assert store.user_for_token(second).token_id == 2
    assert store.revoke_token(prefix_or_id=first[:6]) == 1
    assert store.user_for_token(first) is None and store.user_for_token(second) is not None
    assert store.revoke_token(prefix_or_id=first[:6]) == 1  # again: a no-op
    third = store.add_token(user_id=uid)
    assert store.revoke_user(name="lee") == 2  # second and third were active
    assert store.user_for_token(second) is None and store.user_for_token(third) is None
    assert store.users()[0].revoked_at is not None
    assert all(t.revoked_at is not None for t in store.users()[0].tokens)
    with pytest.raises(StoreError, match="revoked"):
        store.add_token(user_id=uid)
    with pytest.raises(StoreError):
        store.revoke_user(name="nobody")
    with pytest.raises(StoreError):
        store.revoke_token(prefix_or_id="zzzzzz")
    _, again = store.create_user(name="bea", role="viewer")
    assert store.revoke_token(prefix_or_id=3) == 3 and store.user_for_token(again) is not None  # by id


def test_a_prefix_shared_by_two_active_tokens_is_refused(store, monkeypatch):
    made = iter(["samepfxAAAA", "samepfxBBBB"])
    monkeypatch.setattr(users, "_new_token", lambda: (t := next(made), hash_token(t)))
    uid, a = store.create_user(name="lee", role="labeler")
    b = store.add_token(user_id=uid)
    with pytest.raises(StoreError, match="revoke one by id"):
        store.revoke_token(prefix_or_id="samepf")
    assert store.user_for_token(a) and store.user_for_token(b)
    store.revoke_token(prefix_or_id=1)
    assert store.revoke_token(prefix_or_id="samepf") == 2 and store.user_for_token(b) is None


def test_last_used_at_is_written_at_most_once_a_minute(store, monkeypatch):
    _, token = store.create_user(name="lee", role="labeler")
    used = lambda: store.users()[0].tokens[0].last_used_at
    assert used() is None
    store.user_for_token(token)
    first = used()
    assert first is not None
    store.user_for_token(token)
    assert used() == first
    monkeypatch.setattr(users, "LAST_USED_EVERY_S", 0.0)
    store.user_for_token(token)
    assert used() > first


# ----------------------------------------------------------------------------- labels


def test_a_retried_label_is_stored_once(store):
    uid, _ = store.create_user(name="lee", role="labeler")
    other, _ = store.create_user(name="vic", role="labeler")
    run = store.create_run(name="r", env_id="quad", config={})
    ep = _ended(store, run, 0)
    first = store.add_label(episode_id=ep, user_id=uid, label="good", t_start=0, t_end=9, source="replay", window_s=None, client_id="key-1")
    assert first[1] is True
    assert store.add_label(episode_id=ep, user_id=uid, label="good", t_start=0, t_end=9, source="replay", window_s=None, client_id="key-1") == (first[0], False)
    assert store.add_label(episode_id=ep, user_id=other, label="bad", t_start=2, t_end=3, source="replay", window_s=None, client_id="key-1")[1] is True  # keys are per user
    local = store.add_label(episode_id=ep, user_id=None, label="bad", t_start=0, t_end=4, source="live", window_s=1.5, client_id="key-1")
    assert local[1] is True and store.add_label(episode_id=ep, user_id=None, label="bad", t_start=0, t_end=4, source="live", window_s=1.5, client_id="key-1") == (local[0], False)
    with pytest.raises(StoreError, match="already names label"):
        store.add_label(episode_id=ep, user_id=uid, label="bad", t_start=0, t_end=9, source="replay", window_s=None, client_id="key-1")  # same key, another label
    generated = store.add_label(episode_id=ep, user_id=uid, label="bad", t_start=5, t_end=5, source="simulated")
    assert generated[1] is True
    got = store.labels(ep)
    assert len(got) == 4 and [g.user for g in got] == ["lee", "vic", None, "lee"]
    assert (got[2].window_s, got[2].source, got[2].t_start, got[2].t_end) == (1.5, "live", 0, 4)
    assert len(got[3].client_id) == 32 and got[0].created_at > 0


def test_two_threads_racing_the_same_label_store_one_row(store):
    uid, _ = store.create_user(name="lee", role="labeler")
    run = store.create_run(name="r", env_id="quad", config={})
    ep = _ended(store, run, 0)
    results, errors = [], []
    rounds = 10
    barrier = threading.Barrier(2)

    def post(i):
        try:
            barrier.wait()
            results.append((i, store.add_label(episode_id=ep, user_id=uid, label="good", t_start=0, t_end=9, source="replay", window_s=None, client_id=f"race-{i}")))
        except Exception as e:  # noqa: BLE001 (reported below)
            errors.append(e)

    for i in range(rounds):
        threads = [threading.Thread(target=post, args=(i,)) for _ in range(2)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    assert errors == []
    assert len(store.labels(ep)) == rounds
    for i in range(rounds):
        pair = [r for j, r in results if j == i]
        assert sorted(created for _, created in pair) == [False, True] and pair[0][0] == pair[1][0]


def test_a_lost_race_is_caught_and_answers_the_winner(store, monkeypatch):
    """Both lookups miss (as when another transaction commits in between): the insert's
    IntegrityError is turned into the winner's id."""
    uid, _ = store.create_user(name="lee", role="labeler")
    ep = _ended(store, store.create_run(name="r", env_id="quad", config={}), 0)
    winner, _ = store.add_label(episode_id=ep, user_id=uid, label="good", t_start=0, t_end=9, source="live", window_s=2.0, client_id="k")
    real, misses = store_labels._label_key, iter([True, True])
    monkeypatch.setattr(store_labels, "_label_key", lambda u, c: false() if next(misses, False) else real(u, c))
    assert store.add_label(episode_id=ep, user_id=uid, label="good", t_start=0, t_end=9, source="live", window_s=2.0, client_id="k") == (winner, False)
    assert len(store.labels(ep)) == 1


def test_label_values_and_ranges_are_validated(store):
    uid, _ = store.create_user(name="lee", role="labeler")
    run = store.create_run(name="r", env_id="quad", config={})
    ep = _ended(store, run, 0, n_steps=10)
    assert store.add_label(episode_id=ep, user_id=uid, label="bad", t_start=9, t_end=9, source="replay")[1]
    bad = [
        dict(t_start=0, t_end=10),  # past the last step
        dict(t_start=5, t_end=4), dict(t_start=-1, t_end=3), dict(t_start=0.5, t_end=3),
        dict(label="meh"), dict(source="dream"), dict(window_s=float("nan")), dict(window_s=-1.0),
        dict(client_id=""), dict(client_id="k" * 129), dict(episode_id=99999), dict(user_id=99999),
    ]  # fmt: skip
    for b in bad:
        args = dict(episode_id=ep, user_id=uid, label="good", t_start=0, t_end=3, source="replay", window_s=None,
                    client_id=None) | b  # fmt: skip
        with pytest.raises(StoreError):
            store.add_label(**args)
    open_ep = store.start_episode(run_id=run, index=1, mode="autonomous", seed=0, model_hash="abc")
    assert store.add_label(episode_id=open_ep, user_id=uid, label="good", t_start=0, t_end=repo.LIVE_SLACK_STEPS - 1, source="live", window_s=1.0)[1]  # none committed
    store.add_steps(episode_id=open_ep, steps=[_step(t) for t in range(5)])
    assert store.add_label(episode_id=open_ep, user_id=uid, label="good", t_start=2, t_end=4 + repo.LIVE_SLACK_STEPS, source="live", window_s=1.0)[1]
    with pytest.raises(StoreError, match="open"):
        store.add_label(episode_id=open_ep, user_id=uid, label="good", t_start=2, t_end=5 + repo.LIVE_SLACK_STEPS, source="live", window_s=1.0)
    assert len(store.labels(ep)) == 1 and len(store.labels(open_ep)) == 2


def test_the_queue_puts_unlabelled_then_disputed_then_newest_first(store):
    me, _ = store.create_user(name="me", role="labeler")
    voters = [store.create_user(name=n, role="labeler")[0] for n in ("a", "b", "c")]
    run, other_run = store.create_run(name="r", env_id="quad", config={}), store.create_run(name="o", env_id="quad", config={})

    def votes(ep, *labels):
        for user, label in zip(voters, labels, strict=False):
            store.add_label(episode_id=ep, user_id=user, label=label, t_start=0, t_end=0, source="replay")

    e = [_ended(store, run, i) for i in range(6)]
    votes(e[0], "good", "good", "good")  # unanimous
    votes(e[1], "good", "bad")  # 50/50
    votes(e[3], "good", "good", "bad")  # 2/3
    store.add_label(episode_id=e[5], user_id=me, label="good", t_start=0, t_end=0, source="replay")  # done by me
    store.start_episode(run_id=run, index=6, mode="autonomous", seed=0, model_hash="abc")  # still open
    _ended(store, run, 7, n_steps=0)  # nothing to label
    elsewhere = _ended(store, other_run, 0)

    ids = lambda rows: [r.id for r in rows]
    assert ids(store.label_queue(run, me)) == [e[4], e[2], e[1], e[3], e[0]]
    assert ids(store.label_queue(run, me, limit=2)) == [e[4], e[2]]
    assert ids(store.label_queue(run, None)) == [e[4], e[2], e[1], e[3], e[5], e[0]]  # the local trainer
    assert ids(store.label_queue(None, me)) == [elsewhere, e[4], e[2], e[1], e[3], e[0]]
    row = store.label_queue(run, me)[3]
    assert (row.good, row.bad, row.run_id, row.n_steps) == (2, 1, run, 10)


def test_agreement_is_the_majority_share(store):
    voters = [store.create_user(name=n, role="labeler")[0] for n in ("a", "b", "c", "d")]
    run = store.create_run(name="r", env_id="quad", config={})
    e = [_ended(store, run, i) for i in range(4)]
    for ep, labels in zip(e, [[], ["good", "good", "good", "bad"], ["good", "bad"], ["bad", "bad"]], strict=True):
        for user, label in zip(voters, labels, strict=False):
            store.add_label(episode_id=ep, user_id=user, label=label, t_start=0, t_end=1, source="replay")
    assert store.agreement(e[0]) == Agreement(good=0, bad=0, agreement=None)
    assert store.agreement(e[1]) == Agreement(good=3, bad=1, agreement=0.75)
    assert store.agreement(e[2]) == Agreement(good=1, bad=1, agreement=0.5)
    assert store.agreement(e[3]) == Agreement(good=0, bad=2, agreement=1.0)
    assert store.agreement(12345) == Agreement(good=0, bad=0, agreement=None)
    assert [lab.episode_id for lab in store.labels_for_run(run)] == [e[1]] * 4 + [e[2]] * 2 + [e[3]] * 2
    assert store.labels_for_run(run + 1) == []


def test_tokens_never_start_with_a_dash_so_their_prefix_works_on_a_command_line():
    from app.store.users import _new_token

    assert not any(_new_token()[0].startswith("-") for _ in range(2000))  # ~1 in 64 would without the rule
