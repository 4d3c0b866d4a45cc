"""What the routes depend on: the running ``Services`` and the least role of each route."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request

from app.auth import require
from app.services import Services


def get_services(request: Request) -> Services:
    return request.app.state.col


ServicesDep = Annotated[Services, Depends(get_services)]
VIEWER, TRAINER = [require("viewer")], [require("trainer")]
"""``dependencies=`` of routes that any signed-in user may call / that only a trainer may call."""


def run_or_404(s: Services, run_id: int) -> dict:
    run = s.store.get_run(run_id)
    if run is None:
        raise HTTPException(404, f"no run {run_id}")
    return run
