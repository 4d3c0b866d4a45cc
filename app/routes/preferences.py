"""Preference labels over HTTP: "A or B?" between two clips of a run's ended episodes.

- ``GET /api/preferences/next``: the pair to ask this labeler next, of ``run_id`` (default: the
  run of the newest ended episode). Candidates are random clips
  (``CLIP_S`` seconds, starts on a half-clip grid so a pair recurs and is offered once per user)
  of the run's newest ended episodes; they are ordered by the reward model's uncertainty
  (``col_core.learn.preferences.uncertainty_scores``: P(A > B) nearest 0.5) when the run's newest
  checkpoint carries one (the actor-critic's R_H), else in their random order.
- ``POST /api/preferences``: an answer (a / b / same / skip), validated against the stored
  episodes, idempotent by ``client_id`` (a retry: 200 with the first id; the key with another
  answer: 409).
- ``GET /api/preferences``: the stored answers (newest ``limit``), of a run or all.

Every route needs at least the labeler role (``app.auth``); with auth off the local trainer may.
The clips are watched with the replay route (``/api/episodes/{id}/replay``), as on ``/label``.
"""

from __future__ import annotations

import threading
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request, Response
from pydantic import BaseModel, Field, StrictInt

from app.auth import Labeler
from app.openapi import answers, invalid
from app.routes.deps import StoreId
from app.routes.labels import StoreDep
from app.routes.schemas import ClientId
from app.store import Store, StoreError, public
from app.store.preferences import answered_clips
from app.store.rows import EpisodeRow
from col_core import vocab

router = APIRouter(tags=["preferences"])
CLIP_S = 3.0
"""Length of a clip, s (about 32 steps at 10.5 Hz); a shorter episode is shown whole."""
QUEUE_EPISODES = 12
"""The newest this many ended episodes of the run give the candidates."""
CANDIDATES = 48
LIST_LIMIT_MAX = 1000


class ClipBody(BaseModel):
    """Steps ``t_start..t_end`` (inclusive) of a recorded episode."""

    episode_id: StoreId
    t_start: StrictInt = Field(ge=0)
    t_end: StrictInt = Field(ge=0)


class PreferenceCreate(BaseModel):
    """An answer to "A or B?": which clip shows the better flying."""

    a: ClipBody
    b: ClipBody
    answer: vocab.Preference
    client_id: ClientId
    """Idempotency key: a retry with it is stored once."""


class PreferenceCreated(BaseModel):
    id: int
    created: bool
    """False when the client_id had been stored already (a retry): the first answer's id."""


class PairPublic(BaseModel):
    """The pair to ask next (``a`` and ``b`` None when the run has no pair left for this user)."""

    run_id: int | None
    a: ClipBody | None
    b: ClipBody | None
    uncertainty: float | None
    """The reward model's uncertainty of the pair (1: P(A > B) = 0.5); None without a model."""
    scored_by: int | None
    """Version of the checkpoint whose R_H ordered the candidates (None: random order)."""
    candidates: int
    """Candidate pairs not yet answered by this user."""


# ----------------------------------------------------------------------------- the queue
def candidate_pairs(episodes: list[EpisodeRow], clip_steps: int, n: int, rng: np.random.Generator) -> list[tuple]:
    """``n`` random pairs of distinct clips ``((episode_id, start, end), (...))`` of these episodes;
    starts lie on a grid of half a clip."""
    clips = []
    for e in episodes:
        length = min(clip_steps, int(e.n_steps))
        step = max(1, clip_steps // 2)
        clips += [(int(e.id), s, s + length - 1) for s in range(0, int(e.n_steps) - length + 1, step)]
    if len(clips) < 2:
        return []
    out = []
    for _ in range(n):
        i, j = rng.choice(len(clips), size=2, replace=False)
        out.append((clips[i], clips[j]))
    return out


class RewardScorer:
    """The newest checkpoint's R_H with the run's step features, cached by checkpoint path."""

    def __init__(self):
        self._lock = threading.Lock()
        self._path: str | None = None
        self._model = self._history = None
        self._features: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def model(self, store: Store, run_id: int):
        from col_core.learn.checkpoint import CheckpointError, history_of, read_checkpoint
        from col_core.learn.preferences import PreferenceRewardModel
        from col_core.learn.reward import RewardModel

        ck = store.latest_checkpoint(run_id)
        if ck is None:
            return None, None
        with self._lock:
            if ck.path != self._path:
                self._path, self._model, self._features = ck.path, None, {}
                try:
                    state = read_checkpoint(ck.path)
                except CheckpointError:
                    return None, None
                rm = state.get("reward_model")
                kinds = {"RewardModel": RewardModel, "PreferenceRewardModel": PreferenceRewardModel}
                if isinstance(rm, dict) and rm.get("algo") in kinds:
                    self._model, self._history = kinds[rm["algo"]].from_state_dict(rm), history_of(state)
            return self._model, (ck.version if self._model is not None else None)

    def clip_return(self, store: Store, clip: tuple[int, int, int]) -> float:
        episode_id, lo, hi = clip
        if episode_id not in self._features:
            steps = store.steps(episode_id)
            obs = np.stack([s.obs for s in steps]).astype(np.float32)
            act = np.stack([s.action for s in steps]).astype(np.float32)
            self._features[episode_id] = (self._history.episode_features(obs, act), act)
        f, a = self._features[episode_id]
        return float(np.sum(self._model(f[lo:hi + 1], a[lo:hi + 1])))


def _scorer(request: Request) -> RewardScorer:
    scorer = getattr(request.app.state, "preference_scorer", None)
    if scorer is None:
        scorer = request.app.state.preference_scorer = RewardScorer()
    return scorer


def next_pair(store: Store, scorer: RewardScorer, run_id: int | None, user_id: int | None, control_hz: float) -> dict:
    """The most uncertain unanswered candidate pair of the run (see the module's docstring)."""
    from col_core.learn.preferences import select_pairs, uncertainty_scores

    if run_id is None:
        run_id = store.newest_recorded_run()
    empty = {"run_id": run_id, "a": None, "b": None, "uncertainty": None, "scored_by": None, "candidates": 0}
    if run_id is None or store.get_run(run_id) is None:
        return empty
    episodes = [e for e in store.episodes(run_id) if e.ended_at is not None and e.n_steps > 0]
    episodes = sorted(episodes, key=lambda e: e.id)[-QUEUE_EPISODES:]
    done = answered_clips(store.preferences(run_id, user_id, any_user=False))
    rng = np.random.default_rng([len(done), 0 if user_id is None else user_id])
    pairs = [p for p in candidate_pairs(episodes, max(1, round(CLIP_S * control_hz)), CANDIDATES, rng)
             if frozenset(p) not in done]
    pairs = list(dict.fromkeys(pairs))
    if not pairs:
        return empty
    model, version = scorer.model(store, run_id)
    score = None
    if model is not None:
        with scorer._lock:
            ra = [scorer.clip_return(store, a) for a, _ in pairs]
            rb = [scorer.clip_return(store, b) for _, b in pairs]
        scores = uncertainty_scores(ra, rb)
        best = int(select_pairs(scores, 1)[0])
        score = float(scores[best])
    else:
        best = 0
    clip = lambda c: {"episode_id": c[0], "t_start": c[1], "t_end": c[2]}
    return {"run_id": run_id, "a": clip(pairs[best][0]), "b": clip(pairs[best][1]), "uncertainty": score,
            "scored_by": version, "candidates": len(pairs)}


# ----------------------------------------------------------------------------- routes
@router.get("/api/preferences/next", summary="The pair of clips to compare next, the most uncertain first")
def get_next(request: Request, user: Labeler, store: StoreDep, run_id: StoreId | None = None) -> PairPublic:
    hz = request.app.state.col.sim.config.control_hz
    return PairPublic(**next_pair(store, _scorer(request), run_id, user.user_id, hz))


def _clip_checked(store: Store, clip: ClipBody, field: str) -> None:
    ep = store.get_episode(clip.episode_id)
    if ep is None:
        raise HTTPException(404, f"no episode {clip.episode_id}")
    if ep.ended_at is None:
        raise HTTPException(409, f"episode {ep.id} is still being flown; compare it once it has ended")
    if clip.t_start > clip.t_end or clip.t_end >= ep.n_steps:
        raise invalid(("body", field, "t_end"), f"need 0 <= t_start <= t_end < {ep.n_steps} (the episode's steps), "
                                                f"got {clip.t_start}..{clip.t_end}", clip.t_end)  # fmt: skip


@router.post("/api/preferences", status_code=201, summary="Answer A or B? between two clips of ended episodes",
             responses={200: {"description": "a retry: the answer stored under this client_id"},
                        **answers(404, 409, description_409="an episode is still being flown, or the client_id "
                                                             "names another answer")})  # fmt: skip
def add_preference(body: PreferenceCreate, response: Response, user: Labeler, store: StoreDep) -> PreferenceCreated:
    _clip_checked(store, body.a, "a")
    _clip_checked(store, body.b, "b")
    if (body.a.episode_id, body.a.t_start, body.a.t_end) == (body.b.episode_id, body.b.t_start, body.b.t_end):
        raise invalid(("body", "b"), "clips A and B are the same clip", None)
    try:
        pid, created = store.add_preference(
            episode_a=body.a.episode_id, a_start=body.a.t_start, a_end=body.a.t_end, episode_b=body.b.episode_id,
            b_start=body.b.t_start, b_end=body.b.t_end, answer=body.answer.value, user_id=user.user_id,
            client_id=body.client_id)  # fmt: skip
    except StoreError as exc:  # the clips were checked above: this client_id names another answer
        raise HTTPException(409, str(exc)) from None
    if not created:
        response.status_code = 200
    return PreferenceCreated(id=pid, created=created)


@router.get("/api/preferences", summary="Stored answers to A or B?, oldest first (the newest `limit`)")
def list_preferences(user: Labeler, store: StoreDep, run_id: StoreId | None = None,
                     limit: Annotated[int, Query(ge=1, le=LIST_LIMIT_MAX)] = 100) -> list[dict[str, Any]]:  # fmt: skip
    return [public(p) for p in store.preferences(run_id, limit=limit)]
