"""The sim's routes: what the page needs to connect, the HUD state and loop statistics, and the
trainer's commands (pause, resume, reset, new run, modality, switching function, live label)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from app.auth import Trainer
from app.openapi import answers, invalid
from app.routes.deps import TRAINER, VIEWER, ServicesDep
from app.routes.view import PATH as VIEW_PATH
from app.routes.schemas import ConfigPublic, LabelAckPublic, LabelBody, ModeBody, NewRunBody, RequestRateBody, SwitchingBody
from app.services import LabelKeyTaken, Services
from app.sim import MODES
from col_core import vocab

router = APIRouter()


@router.get("/api/config", summary="What the page needs to connect", dependencies=VIEWER)
def config(s: ServicesDep) -> ConfigPublic:
    return ConfigPublic(view_path=VIEW_PATH if s.viewer else None, view_twin=s.settings.auth == "off",
                        control_hz=s.sim.config.control_hz,
                        input_hz=30, deadman_ms=int(s.control.deadman_s * 1000), modes=[m.value for m in MODES],
                        switching=list(vocab.values(vocab.Switching)), history=s.sim.run_history.k,
                        vocabularies=vocab.vocabularies())


@router.get("/api/state", summary="The HUD state (as the websocket's state message)", dependencies=VIEWER)
def state(s: ServicesDep) -> dict:
    return s.state()


@router.get("/api/stats", summary="Loop timing, latencies and process memory", dependencies=VIEWER)
def stats(s: ServicesDep) -> dict:
    out = s.sim.stats()
    out["interrupted_at_start"] = s.interrupted
    out["input_messages"] = s.control.messages
    out["input_refused"] = s.control.refused
    if s.viewer is not None:
        out["viewer"] = viewer = s.viewer.stats()
        traced = viewer["traced_push_time"]
        # when the proxy passed on the traced pose: its first frame to a browser after it
        viewer["traced_relay_time"] = None if traced is None else min(
            (t for t in list(s.view_relays) if t >= traced), default=None)
    return out


def _cmd(s: Services, name: str, value=None, field: str | None = None) -> dict:
    """Run a sim command; a value the sim refuses (advantage switching on a server not started
    with it) is a 422 on the body's ``field``."""
    try:
        s.sim.command(name, value)
    except ValueError as exc:
        raise invalid(("body", field) if field else ("body",), str(exc), value) from None
    return s.state()


@router.post("/api/sim/pause", summary="Pause the simulation (the episode stays open)", dependencies=TRAINER)
def pause(s: ServicesDep) -> dict:
    return _cmd(s, "pause")


@router.post("/api/sim/resume", summary="Resume the simulation", dependencies=TRAINER)
def resume(s: ServicesDep) -> dict:
    return _cmd(s, "resume")


@router.post("/api/sim/reset", summary="End the episode (aborted) and start a new one", dependencies=TRAINER)
def reset(s: ServicesDep) -> dict:
    return _cmd(s, "reset")


@router.post("/api/sim/new-run", summary="Start a new run (new policy from scratch)", dependencies=TRAINER)
def new_run(s: ServicesDep, body: NewRunBody | None = None) -> dict:
    return _cmd(s, "new_run", body.name if body else None, "name")


@router.post("/api/sim/mode", summary="Switch the modality by hand (restarts the episode)", dependencies=TRAINER)
def mode(s: ServicesDep, body: ModeBody) -> dict:
    return _cmd(s, "mode", body.mode, "mode")


@router.post("/api/sim/switching", summary="Choose the switching function", dependencies=TRAINER)
def switching(s: ServicesDep, body: SwitchingBody) -> dict:
    return _cmd(s, "switching", body.kind, "kind")


@router.post("/api/sim/request-rate", summary="Set how often the agent asks for help (requested interventions)",
             dependencies=TRAINER)
def request_rate(s: ServicesDep, body: RequestRateBody) -> dict:
    return _cmd(s, "request_rate", body.rate, "rate")


@router.post("/api/sim/label", summary="A live good / bad judgement of the agent (Evaluation mode)",
             responses=answers(409, description_409="the client_id already names another of your labels"))
def label(s: ServicesDep, body: LabelBody, user: Trainer) -> LabelAckPublic:
    try:
        s.live_label(body.label, body.client_id, user.user_id)
    except LabelKeyTaken as exc:
        raise HTTPException(409, str(exc)) from None
    return LabelAckPublic(ok=True, client_id=body.client_id)
