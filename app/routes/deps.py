"""What the routes depend on: the running ``Services`` and the least role of each route."""

from __future__ import annotations

from typing import Annotated

from annotated_types import Ge, Le
from fastapi import Depends, HTTPException, Request

from app.auth import require
from app.services import Services
from app.store.rows import RunRow


def get_services(request: Request) -> Services:
    return request.app.state.col


ServicesDep = Annotated[Services, Depends(get_services)]
StoreId = Annotated[int, Ge(-(2**31)), Le(2**31 - 1)]
"""An id from a path or query, in the range of the store's id columns (INTEGER: 32 bits on
PostgreSQL, which refuses a larger bound value; SQLite raises OverflowError past 64 bits): a 500
either way, so an id outside it is a 422 like any other malformed value."""
VIEWER, TRAINER = [require("viewer")], [require("trainer")]
"""``dependencies=`` of routes that any signed-in user may call / that only a trainer may call."""


def run_or_404(s: Services, run_id: int) -> RunRow:
    run = s.store.get_run(run_id)
    if run is None:
        raise HTTPException(404, f"no run {run_id}")
    return run
