"""A run's records in the store: runs, episodes, metrics, switches, policy versions, human time, CSV export."""

from __future__ import annotations

import tempfile

from fastapi import APIRouter
from fastapi.responses import StreamingResponse

from app.openapi import answers
from app.routes.deps import VIEWER, ServicesDep, StoreId, run_or_404
from app.routes.schemas import HumanTimePublic
from app.store import public

router = APIRouter(dependencies=VIEWER)
NOT_FOUND = answers(404, description_404="no such run")


@router.get("/api/runs", summary="All runs, with counts")
def runs(s: ServicesDep) -> list[dict]:
    return [public(r) for r in s.store.list_runs()]


@router.get("/api/runs/{run_id}", summary="One run", responses=NOT_FOUND)
def run(s: ServicesDep, run_id: StoreId) -> dict:
    return public(run_or_404(s, run_id))


@router.get("/api/runs/{run_id}/episodes", summary="A run's episodes", responses=NOT_FOUND)
def episodes(s: ServicesDep, run_id: StoreId) -> list[dict]:
    run_or_404(s, run_id)
    return [public(e) for e in s.store.episodes(run_id)]


@router.get("/api/runs/{run_id}/metrics", summary="A run's training metrics after an id", responses=NOT_FOUND)
def metrics(s: ServicesDep, run_id: StoreId, after: StoreId = 0) -> list[dict]:
    run_or_404(s, run_id)
    return [public(m) for m in s.store.metrics(run_id, after_id=after)]


@router.get("/api/runs/{run_id}/switches", summary="A run's modality switches (stages), in order", responses=NOT_FOUND)
def switches(s: ServicesDep, run_id: StoreId) -> list[dict]:
    run_or_404(s, run_id)
    return [public(w) for w in s.store.switches(run_id)]


@router.get("/api/runs/{run_id}/human-time", summary="A run's human time per stage and its success vs human minutes",
            responses=NOT_FOUND)
def human_time(s: ServicesDep, run_id: StoreId) -> HumanTimePublic:
    run_or_404(s, run_id)
    return HumanTimePublic.of(s.store.human_time(run_id, control_hz=s.sim.config.control_hz))


@router.get("/api/runs/{run_id}/checkpoints", summary="A run's policy versions", responses=NOT_FOUND)
def checkpoints(s: ServicesDep, run_id: StoreId) -> list[dict]:
    run_or_404(s, run_id)
    return [public(c) for c in s.store.checkpoints(run_id)]


@router.get("/api/runs/{run_id}/export.csv", summary="Every step of a run as CSV", responses=NOT_FOUND, response_class=StreamingResponse)
def export(s: ServicesDep, run_id: StoreId):
    run_or_404(s, run_id)
    tmp = tempfile.SpooledTemporaryFile(max_size=8 << 20, mode="w+", newline="")
    s.store.export_steps_csv(run_id, tmp)
    tmp.seek(0)

    def chunks():
        try:
            while block := tmp.read(1 << 16):
                yield block
        finally:
            tmp.close()

    return StreamingResponse(chunks(), media_type="text/csv", headers={
        "Content-Disposition": f'attachment; filename="run-{run_id}.csv"'})
