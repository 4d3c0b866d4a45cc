"""Remote labeling: the ``/label`` page and its API (queue, replay, labels of recorded episodes).

A labeler picks an ended episode from the queue (``Store.label_queue``: episodes nobody labelled
first, then the most disputed), watches its replay in the page's 3D view and labels the whole
episode or a range of its steps good or bad (``Store.add_label(source="replay")``). Every route
needs at least the labeler role (``app.auth``); with auth off the one local trainer may do all.

The replay is built from the stored observations (``col_core.envs.quadrotor.landing``: obs[0:3] =
x - pad_x, y - pad_y, z; obs[3:6] = roll, pitch, yaw) and a scene read once from the task's MuJoCo
model (pad centre and radius, the van's boxes). It is columnar (one array per quantity) so that a
400-step episode is a few kB of JSON rather than 400 objects.
"""

from __future__ import annotations

import functools
import json
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field, StrictInt

from app import auth
from app.auth import Labeler, Principal, page_user
from app.openapi import answers, invalid
from app.routes.deps import StoreId
from app.routes.schemas import ClientId
from app.store import Store, StoreError, public
from app.store.rows import EpisodeRow, StepRow
from col_core import vocab

ASSETS = Path(__file__).resolve().parent.parent.parent / "frontend_assets"
CONTROLLER_CODES = ("agent", "human")  # replay["steps"]["controller"][i] indexes this
DECIMALS = 4  # m and rad in the replay: 0.1 mm / 0.1 mrad, well below float32 noise at 10 m
QUEUE_LIMIT_MAX = 200

router = APIRouter(tags=["labels"])
PageLabeler = Annotated[Principal | None, page_user("labeler")]


def _store(request: Request) -> Store:
    return request.app.state.col.store


StoreDep = Annotated[Store, Depends(_store)]


class ReplayLabelCreate(BaseModel):
    """A good / bad judgement of steps ``t_start..t_end`` (inclusive) of a recorded episode."""

    label: Literal[vocab.values(vocab.Label)]
    t_start: StrictInt = Field(ge=0)
    t_end: StrictInt = Field(ge=0)
    client_id: ClientId
    """Idempotency key (1-64 characters of ``[A-Za-z0-9-_.:]``): a retry with it is stored once."""


class LabelCreated(BaseModel):
    id: int
    created: bool
    """False when the client_id had been stored already (a retry): the first label's id."""


# ----------------------------------------------------------------------------- the scene


@functools.cache
def scene() -> dict[str, Any]:
    """Pad and van of the landing task, read once from its MuJoCo model (world frame, z up, metres).

    ``pad``: ``centre`` [x, y, z] of its top surface and ``radius``; ``van``: the boxes of the
    ``vehicle`` body, each ``{name, size: full extents [x, y, z], pos, quat: [w, x, y, z]}``.
    """
    import mujoco

    from col_core.envs.quadrotor.landing import QuadrotorLandingEnv

    model = QuadrotorLandingEnv(gusts=False).model
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    vehicle = model.body("vehicle").id
    boxes = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != vehicle or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
        boxes.append({"name": model.geom(g).name, "size": _rounded(2 * model.geom_size[g]),
                      "pos": _rounded(data.geom_xpos[g]), "quat": _rounded(quat)})  # fmt: skip
    return {"pad": {"centre": _rounded(model.site("pad_centre").pos), "radius": float(model.geom("pad").size[0])},
            "van": boxes}  # fmt: skip


def _rounded(a) -> list:
    return np.round(np.asarray(a, dtype=np.float64), DECIMALS).tolist()


def replay_steps(steps: list[StepRow]) -> dict[str, list]:
    """The per-step columns of a replay from ``Store.steps`` rows: t, pos, euler, controller, reward."""
    pad = scene()["pad"]["centre"]
    obs = np.stack([s.obs for s in steps]).astype(np.float64) if steps else np.zeros((0, 15))
    return {
        "t": [int(s.t) for s in steps],
        "pos": _rounded(obs[:, 0:3] + np.array([pad[0], pad[1], 0.0])),  # obs x, y are relative to the pad
        "euler": _rounded(obs[:, 3:6]),
        "controller": [CONTROLLER_CODES.index(s.controller) for s in steps],
        "reward": [round(float(s.reward), 6) for s in steps],
    }


def replay(episode: EpisodeRow, columns: dict[str, list], control_hz: float) -> dict[str, Any]:
    """The replay JSON of an ended episode (see docs/api.md, "Remote labeling")."""
    return {"episode": public(episode), "dt": 1.0 / control_hz, "n_steps": len(columns["t"]), **scene(),
            "controller_codes": list(CONTROLLER_CODES), "steps": columns}  # fmt: skip


class ReplayCache:
    """The step columns of the last ``size`` replays served (an ended episode's steps never change).

    Labelers fetch the same few episodes (the queue puts the same ones first for everybody), and
    decoding a 400-step episode holds the GIL for ~25 ms, time the sim's loop thread would wait.
    """

    def __init__(self, size: int = 64):
        self.size = size
        self._items: OrderedDict[int, dict[str, list]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, store: Store, episode_id: int) -> dict[str, list]:
        with self._lock:
            if episode_id in self._items:
                self._items.move_to_end(episode_id)
                return self._items[episode_id]
        columns = replay_steps(store.steps(episode_id))  # outside the lock: a duplicate build is harmless
        with self._lock:
            self._items[episode_id] = columns
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return columns


def _replays(request: Request) -> ReplayCache:
    cache = getattr(request.app.state, "label_replays", None)
    if cache is None:  # one per app (and so per store); a rare second one made by a race is dropped
        cache = request.app.state.label_replays = ReplayCache()
    return cache


# ----------------------------------------------------------------------------- routes


def _episode_or_404(store: Store, episode_id: int) -> EpisodeRow:
    ep = store.get_episode(episode_id)
    if ep is None:
        raise HTTPException(404, f"no episode {episode_id}")
    return ep


def _ended_or_409(ep: EpisodeRow) -> EpisodeRow:
    if ep.ended_at is None:
        raise HTTPException(409, f"episode {ep.id} is still being flown; label it once it has ended")
    return ep


@router.get("/label", response_class=FileResponse, summary="The remote labeling page")
def label_page(request: Request, user: PageLabeler):
    return auth.page_response(request, user, ASSETS / "label.html")


@router.get("/api/label/queue", summary="Ended episodes this user has not labelled, the most useful first")
def queue(user: Labeler, store: StoreDep, run_id: StoreId | None = None,
          limit: Annotated[int, Query(ge=1, le=QUEUE_LIMIT_MAX)] = 20) -> list[dict]:  # fmt: skip
    rows = []
    for r in store.label_queue(run_id, user.user_id, limit):
        total = r.good + r.bad
        rows.append(public(r) | {"agreement": max(r.good, r.bad) / total if total else None})
    return rows


@router.get("/api/episodes/{episode_id}/replay", summary="An ended episode's flight, for the 3D replay",
            response_class=Response, responses={200: {"content": {"application/json": {}}}, **answers(404, 409)})  # fmt: skip
def episode_replay(episode_id: StoreId, request: Request, user: Labeler, store: StoreDep) -> Response:
    ep = _ended_or_409(_episode_or_404(store, episode_id))
    body = replay(ep, _replays(request).get(store, episode_id), request.app.state.col.sim.config.control_hz)
    return Response(json.dumps(body, separators=(",", ":")), media_type="application/json")  # C encoder: ~0.3 ms


@router.post("/api/episodes/{episode_id}/labels", status_code=201, summary="Label steps of an ended episode",
             responses={200: {"description": "a retry: the label stored under this client_id"}, **answers(404, 409)})  # fmt: skip
def add_label(episode_id: StoreId, body: ReplayLabelCreate, response: Response, user: Labeler,
              store: StoreDep) -> LabelCreated:  # fmt: skip
    ep = _ended_or_409(_episode_or_404(store, episode_id))
    if body.t_start > body.t_end or body.t_end >= ep.n_steps:
        raise invalid(("body", "t_end"), f"need 0 <= t_start <= t_end < {ep.n_steps} (the episode's steps), "
                                         f"got {body.t_start}..{body.t_end}", body.t_end)  # fmt: skip
    try:
        label_id, created = store.add_label(episode_id=episode_id, user_id=user.user_id, label=body.label,
                                            t_start=body.t_start, t_end=body.t_end, source="replay", window_s=None,
                                            client_id=body.client_id)  # fmt: skip
    except StoreError as exc:  # the range was checked above: this client_id names another label
        raise HTTPException(409, str(exc)) from None
    if not created:
        response.status_code = 200
    return LabelCreated(id=label_id, created=created)


@router.get("/api/episodes/{episode_id}/labels", summary="An episode's labels (with user names) and agreement",
            responses=answers(404, description_404="no such episode"))
def episode_labels(episode_id: StoreId, user: Labeler, store: StoreDep) -> dict:
    _episode_or_404(store, episode_id)
    return {"episode_id": episode_id, "labels": [public(lab) for lab in store.labels(episode_id)],
            "agreement": public(store.agreement(episode_id))}
