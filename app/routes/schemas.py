"""The HTTP API's request and response models. Request models' choices are the vocabularies'
values (``col_core.vocab``), so the OpenAPI schema, the checks and the page agree; responses the
page relies on have ``...Public`` models."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field

from col_core import vocab
from col_core.learn.human_time import HumanTime, milestones

from app.store.human import RunHumanTime

ClientId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
"""An idempotency key from the browser: 1-64 characters of [A-Za-z0-9-_.:] (as
``control.parse_client_id``, the websocket's check)."""
MAX_RUN_NAME = 200
"""Characters of a run's name (the dashboard shows it in a select; nothing needs more)."""


class ModeBody(BaseModel):
    mode: Literal[vocab.values(vocab.Modality)]


class LabelBody(BaseModel):
    label: Literal[vocab.values(vocab.Label)]
    client_id: ClientId


class SwitchingBody(BaseModel):
    kind: Literal[vocab.values(vocab.Switching)]


class RequestRateBody(BaseModel):
    rate: float = Field(gt=0.0, lt=1.0, allow_inf_nan=False)
    """Target share of agent steps on which the agent asks for help (requested interventions)."""


class NewRunBody(BaseModel):
    name: str | None = Field(None, max_length=MAX_RUN_NAME)


class LabelAckPublic(BaseModel):
    ok: bool
    client_id: str


class ConfigPublic(BaseModel):
    """What the page needs to connect (``GET /api/config``)."""

    view_path: str | None
    """Where the 3D view is on this server (``/view/``); None when it runs without its viewer."""
    view_twin: bool
    """Whether the page may frame the view under its loopback twin name (sign-in off: no cookie
    needs to reach it); with sign-in on it frames it on its own host, where the cookie goes."""
    control_hz: float
    input_hz: int
    deadman_ms: int
    modes: list[str]
    switching: list[str]
    history: int
    """The run's observation history k."""
    vocabularies: dict[str, list[str]]
    """Every vocabulary by name (``col_core.vocab.vocabularies``)."""


class HumanSecondsPublic(BaseModel):
    """Seconds of a person's time by activity (``col_core.learn.human_time``'s rules)."""

    flying_s: float
    watching_s: float
    labeling_s: float
    total_s: float
    minutes: float
    """``total_s`` in minutes."""

    @classmethod
    def of(cls, t: HumanTime) -> dict:
        return {"flying_s": t.flying_s, "watching_s": t.watching_s, "labeling_s": t.labeling_s,
                "total_s": t.total_s, "minutes": t.minutes}


class StageHumanTimePublic(HumanSecondsPublic):
    mode: str
    episodes: int
    """Ended episodes of this modality."""


class CurvePointPublic(BaseModel):
    minutes: float
    """Cumulative human minutes at an episode the agent flew alone."""
    success: float
    """Success rate of the newest agent-only episodes (up to ``human_time.SUCCESS_WINDOW``) there."""


class HumanTimePublic(BaseModel):
    """A run's human time (``GET /api/runs/{id}/human-time``): per stage, in total, and the
    dashboard's main curve, success vs human minutes."""

    run_id: int
    control_hz: float
    total: HumanSecondsPublic
    stages: list[StageHumanTimePublic]
    curve: list[CurvePointPublic]
    thresholds: dict[str, float | None]
    """Human minutes to each success level ("0.5", "0.8", "0.9") on the curve; None: not reached."""

    @classmethod
    def of(cls, r: RunHumanTime) -> HumanTimePublic:
        curve = [(p.minutes, p.success) for p in r.curve]
        return cls(run_id=r.run_id, control_hz=r.control_hz, total=HumanSecondsPublic.of(r.total),
                   stages=[{"mode": s.mode, "episodes": s.episodes, **HumanSecondsPublic.of(s.time)} for s in r.stages],
                   curve=[{"minutes": m, "success": s} for m, s in curve],
                   thresholds={str(k): v for k, v in milestones(curve).items()})
