"""Preference labels end to end in-process: the store (idempotent, validated), the
``/api/preferences`` routes (next pair by R_H's uncertainty, answers, roles) and R_H learnt from
stored answers by the actor-critic phase (``--reward-source preferences``)."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.actor_critic import ActorCriticPhase, ActorCriticSettings, episode_data
from app.main import Settings, create_app
from app.store import Store, StoreError, default_url
from col_core.learn.bc import BC, BCConfig
from col_core.learn.checkpoint import save_checkpoint
from col_core.learn.history import History
from col_core.learn.preferences import PreferenceRewardModel
from col_core.learn.reward import RewardModel
from tests.helpers import fly_episode


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """An app with auth on, a labeler, a viewer and 3 recorded episodes of their own run."""
    data = tmp_path_factory.mktemp("preferences")
    with Store(default_url(data)) as store:
        tokens = {name: store.create_user(name=name, role=role)[1]
                  for name, role in [("lab", "labeler"), ("lab2", "labeler"), ("vic", "viewer")]}
        run = store.create_run(name="recorded", env_id="test/Recorded-v0", config={})
        episodes = [fly_episode(store, run, i, seed=i, max_steps=40 + 10 * i) for i in range(3)]
    with TestClient(create_app(Settings(data_dir=data, viewer=False, worker=False, auth="on"))) as client:
        yield client, tokens, run, episodes, data


def h(tokens, name):
    return {"Authorization": f"Bearer {tokens[name]}"}


def body(a, b, answer="a", key="k1", a_range=(0, 9), b_range=(5, 14)):
    return {"a": {"episode_id": a, "t_start": a_range[0], "t_end": a_range[1]},
            "b": {"episode_id": b, "t_start": b_range[0], "t_end": b_range[1]}, "answer": answer, "client_id": key}


# ----------------------------------------------------------------------------- store
def test_store_keeps_an_answer_once_and_refuses_bad_ones(env):
    client, _, run, (e0, e1, _), _ = env
    store = client.app.state.col.store
    kw = dict(episode_a=e0, a_start=0, a_end=4, episode_b=e1, b_start=0, b_end=4, answer="same", client_id="s1")
    pid, created = store.add_preference(**kw)
    assert created and store.add_preference(**kw) == (pid, False)
    with pytest.raises(StoreError, match="already names"):
        store.add_preference(**{**kw, "answer": "b"})
    for bad, match in [(dict(answer="maybe"), "answer"), (dict(a_start=5, a_end=2), "start <= end"),
                       (dict(b_end=10**5), "not within"), (dict(episode_b=99999), "unknown"),
                       (dict(episode_b=e0, b_start=0, b_end=4), "same clip")]:
        with pytest.raises(StoreError, match=match):
            store.add_preference(**{**kw, **bad, "client_id": "s-bad"})
    rows = store.preferences_for_run(run)
    assert [(r.id, r.answer, r.user, r.episode_a, r.b_end) for r in rows] == [(pid, "same", None, e0, 4)]
    assert store.preferences(run + 1) == []


# ----------------------------------------------------------------------------- routes
def test_a_labeler_gets_a_pair_answers_it_and_retries(env):
    client, tokens, run, episodes, _ = env
    r = client.get(f"/api/preferences/next?run_id={run}", headers=h(tokens, "lab"))
    assert r.status_code == 200
    pair = r.json()
    assert pair["run_id"] == run and pair["scored_by"] is None and pair["uncertainty"] is None  # no R_H yet
    a, b = pair["a"], pair["b"]
    assert {a["episode_id"], b["episode_id"]} <= set(episodes) and (a != b)
    for clip in (a, b):
        assert 0 <= clip["t_start"] <= clip["t_end"] and clip["t_end"] - clip["t_start"] + 1 == 32
    answer = {"a": a, "b": b, "answer": "b", "client_id": "ui-1"}
    first = client.post("/api/preferences", json=answer, headers=h(tokens, "lab"))
    assert first.status_code == 201 and first.json()["created"]
    again = client.post("/api/preferences", json=answer, headers=h(tokens, "lab"))
    assert again.status_code == 200 and again.json() == {"id": first.json()["id"], "created": False}
    conflict = client.post("/api/preferences", json={**answer, "answer": "a"}, headers=h(tokens, "lab"))
    assert conflict.status_code == 409 and "already names" in conflict.json()["detail"]
    # the same key of another user is another answer
    other = client.post("/api/preferences", json={**answer, "answer": "a"}, headers=h(tokens, "lab2"))
    assert other.status_code == 201
    listed = client.get(f"/api/preferences?run_id={run}", headers=h(tokens, "lab")).json()
    mine = [p for p in listed if p["id"] == first.json()["id"]][0]
    assert (mine["answer"], mine["user"], mine["episode_a"], mine["a_start"]) == ("b", "lab", a["episode_id"], a["t_start"])
    # an answered pair is not offered to that labeler again
    for _ in range(5):
        nxt = client.get(f"/api/preferences/next?run_id={run}", headers=h(tokens, "lab")).json()
        assert {tuple(nxt["a"].values()), tuple(nxt["b"].values())} != {tuple(a.values()), tuple(b.values())}


def test_answers_are_validated(env):
    client, tokens, _, (e0, e1, _), _ = env
    lab = h(tokens, "lab")
    running = client.get("/api/state", headers=lab).json()["episode_id"]
    assert client.post("/api/preferences", json=body(e0, 99999, key="v1"), headers=lab).status_code == 404
    r = client.post("/api/preferences", json=body(e0, running, key="v2", b_range=(0, 0)), headers=lab)
    assert r.status_code == 409 and "still being flown" in r.json()["detail"]
    for bad in (body(e0, e1, answer="maybe"), body(e0, e1, b_range=(0, 10**4)), body(e0, e1, a_range=(5, 1)),
                body(e0, e0, b_range=(0, 9)), body(e0, e1, key="has space"), {**body(e0, e1), "a": {"episode_id": e0}}):
        assert client.post("/api/preferences", json=bad, headers=lab).status_code == 422, bad


def test_viewers_and_strangers_are_refused(env):
    client, tokens, run, (e0, e1, _), _ = env
    for headers, code in (({}, 401), (h(tokens, "vic"), 403)):
        assert client.get("/api/preferences/next", headers=headers).status_code == code
        assert client.get("/api/preferences", headers=headers).status_code == code
        assert client.post("/api/preferences", json=body(e0, e1, key="r1"), headers=headers).status_code == code


def test_next_pair_is_ordered_by_the_checkpoints_reward_model(env):
    client, tokens, run, episodes, data = env
    store = client.app.state.col.store
    ph = _phase(store, run, episodes)
    for j in range(3):  # a few answers, so the model is fitted and its P(A > B) differ between pairs
        store.add_preference(episode_a=episodes[2], a_start=30 + j, a_end=39 + j, episode_b=episodes[2], b_start=j,
                             b_end=9 + j, answer="a", client_id=f"q-{j}")
    ph.add_preferences(store.preferences_for_run(run))
    ph.fit_reward(30)
    path = data / "pref-ck.pt"
    save_checkpoint(path, ph.state_dict())
    store.add_checkpoint(run_id=run, version=7, path=str(path), n_samples=0, data_time=time.time(), metrics={})
    pair = client.get(f"/api/preferences/next?run_id={run}", headers=h(tokens, "lab2")).json()
    assert pair["scored_by"] == 7 and 0.0 <= pair["uncertainty"] <= 1.0
    # the offered pair is the most uncertain of the candidates: recompute every candidate's score
    from app.routes.preferences import CANDIDATES, RewardScorer, candidate_pairs
    from app.store.preferences import answered_clips
    from col_core.learn.preferences import uncertainty_scores

    uid = store.user_for_token(tokens["lab2"]).user_id
    done = answered_clips(store.preferences(run, uid, any_user=False))
    eps = [e for e in store.episodes(run) if e.ended_at is not None]
    cands = [p for p in candidate_pairs(eps, 32, CANDIDATES, np.random.default_rng([len(done), uid]))
             if frozenset(p) not in done]
    scorer = RewardScorer()
    scorer.model(store, run)
    s = uncertainty_scores([scorer.clip_return(store, x) for x, _ in cands], [scorer.clip_return(store, y) for _, y in cands])
    assert s.max() > s.min() and pair["uncertainty"] == pytest.approx(s.max())


# ----------------------------------------------------------------------------- R_H from stored answers
def _phase(store, run, episodes, source="preferences"):
    settings = ActorCriticSettings(reward_source=source, select_block=0)
    h1 = History(1, 15, 4)
    ph = ActorCriticPhase(settings, seed=0, bc_actor=BC(h1.feature_dim, 4, BCConfig.realtime(), seed=0).actor.state_dict(),
                          history=h1)
    for e in store.episodes(run):
        if e.ended_at is not None:
            ph.add_episode(episode_data(e, store.steps(e.id), h1))
    return ph


def test_the_actor_critic_learns_r_h_from_stored_answers(env):
    client, _, run, (e0, e1, e2), _ = env
    store = client.app.state.col.store
    # answers that prefer the later part of each flight (nearer the pad) to its start
    for i, ep in enumerate((e0, e1, e2)):
        for j in range(4):
            store.add_preference(episode_a=ep, a_start=20 + j, a_end=29 + j, episode_b=ep, b_start=j, b_end=9 + j,
                                 answer="a", client_id=f"ac-{ep}-{j}")
    store.add_preference(episode_a=e0, a_start=0, a_end=3, episode_b=e1, b_start=0, b_end=3, answer="skip",
                         client_id="ac-skip")
    ph = _phase(store, run, (e0, e1, e2))
    assert isinstance(ph.reward_model, PreferenceRewardModel)
    rows = store.preferences_for_run(run)
    n = ph.add_preferences(rows)
    assert n == len(rows) and ph.add_preferences(rows) == 0  # each answer once
    assert len(ph.preferences) == sum(r.answer != "skip" for r in rows)
    obs = ph.episodes[e0].obs
    assert np.all(ph.reward_model(obs, ph.episodes[e0].action) == 0)  # unfitted: no reward
    fit = ph.fit_reward(200)
    assert fit["accuracy"] > 0.8 and ph.metrics()["preferences_learned"] == len(ph.preferences)
    late = ph.reward_model.clip_return(obs[25:35], ph.episodes[e0].action[25:35])
    early = ph.reward_model.clip_return(obs[0:10], ph.episodes[e0].action[0:10])
    assert late > early
    # the sampler relabels with this R_H: a batch's reward is R_H(s, a) plus the stored R_I
    raw = ph.sampler.sampler.sample(16)
    want = ph.reward_model(raw.obs.numpy(), raw.action.numpy()) + raw.reward.numpy()
    assert np.allclose(ph.sampler.reward_fn(raw).numpy(), want, atol=1e-5) and np.abs(want).sum() > 0
    # resume: the checkpoint's R_H comes back; a learner of the other source refuses it
    state = ph.state_dict()
    again = ActorCriticPhase(ph.settings, seed=0, resume=state)
    assert np.allclose(again.reward_model(obs, ph.episodes[e0].action), ph.reward_model(obs, ph.episodes[e0].action))
    with pytest.raises(ValueError, match="PreferenceRewardModel"):
        ActorCriticPhase(replace(ph.settings, reward_source="good-bad"), seed=0, resume=state)
    assert isinstance(_phase(store, run, (e0,), "good-bad").reward_model, RewardModel)  # the default source


def test_reward_source_is_validated():
    with pytest.raises(ValueError, match="reward_source"):
        ActorCriticSettings(reward_source="vibes")


def test_the_preferences_bench_runs_on_a_tiny_budget():
    from col_core.bench.preferences import METHODS, report, run_seed

    args = {"episodes": 4, "clip_steps": 10, "test_pairs": 30, "fit_steps": 5, "round": 5, "budgets": [5, 10]}
    runs = run_seed({"seed": 0, "teachers": ["oracle", "mistaken"], "args": args})
    assert [r["teacher"] for r in runs] == ["oracle", "mistaken"] and runs[0]["scale"] > 0
    for r in runs:
        assert set(r["results"]) == set(METHODS)
        for by_budget in r["results"].values():
            assert set(by_budget) == {5, 10} and all(0.0 <= v <= 1.0 for acc in by_budget.values() for v in acc)
    text = report(runs, [5, 10], "col bench preferences --tiny", 1.0)
    assert "oracle    pref-uncertainty" in text and "mistaken  good-bad" in text


def test_the_live_worker_learns_r_h_from_the_runs_answers(tmp_path):
    from app.worker.trainer import LiveTrainer, WorkerConfig

    url = f"sqlite:///{tmp_path / 'col.db'}"
    store = Store(url)
    run = store.create_run(name="t", env_id="col/QuadrotorLanding-v0", config={})
    e0, e1 = (fly_episode(store, run, i, seed=i, max_steps=40) for i in range(2))
    settings = ActorCriticSettings(reward_source="preferences", select_block=0, refit_steps=20)
    worker = LiveTrainer(store, WorkerConfig(url, run, tmp_path / "ckpt", actor_critic=settings))
    h = worker.history
    ph = worker.phase = ActorCriticPhase(settings, seed=0, history=h,
                                         bc_actor=BC(h.feature_dim, 4, BCConfig.realtime(), seed=0).actor.state_dict())
    ph.pretrained = True
    assert len(worker._ac_poll()) == 2 and len(ph.preferences) == 0 and ph.reward_model.updates == 0
    store.add_preference(episode_a=e0, a_start=20, a_end=29, episode_b=e1, b_start=0, b_end=9, answer="a",
                         client_id="w1")
    store.add_label(episode_id=e0, user_id=None, label="good", t_start=0, t_end=5, source="replay", client_id="w2")  # not what this R_H learns from
    worker._ac_poll()
    assert len(ph.preferences) == 1 and ph.reward_model.updates == 20  # refitted on the new answer
    worker._ac_poll()
    assert ph.reward_model.updates == 20  # nothing new: no refit
    store.close()
