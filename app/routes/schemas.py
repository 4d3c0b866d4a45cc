"""The HTTP API's request and response models. Request models' choices are the vocabularies'
values (``col_core.vocab``), so the OpenAPI schema, the checks and the page agree; responses the
page relies on have ``...Public`` models."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field

from col_core import vocab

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
