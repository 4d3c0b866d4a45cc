"""The FastAPI app: ``create_app(settings)`` wires the parts and the routes together.

The lifespan starts ``Services`` (``services.py``: store, viewer, sim loop, worker supervisor)
and stops it. Routes (``routes/``: ``pages``, ``sim``, ``runs``, ``ws``, ``labels``, ``view`` (the
3D view, proxied), and ``auth``'s) only translate HTTP to calls on those objects; all rules live in ``control.py``,
``sim``, ``store/`` and ``worker/``. Who may call what is ``auth.py``'s: every route names the
least role it needs (viewer, labeler, trainer). Before any route, ``security``'s middlewares
check the Host, the Origin of state-changing requests and websockets, and the body's size.
``openapi`` declares what that answers on every route and serves ``/docs`` without a CDN.
"""

from __future__ import annotations

import asyncio
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app import auth, openapi, security
from app.routes import labels, pages, preferences, runs, sim, view, ws
from app.services import ASSETS, ROOT, Services, Settings

__all__ = ["ASSETS", "ROOT", "Services", "Settings", "create_app"]


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        auth.install_log_redaction()
        services = await asyncio.to_thread(Services, settings)
        app.state.col = services
        try:
            yield
        finally:
            await asyncio.to_thread(services.close)

    app = FastAPI(title="col — the Cycle-of-Learning trainer", version="0.1.0", lifespan=lifespan,
                  docs_url=None, redoc_url=None)  # /docs from our own files: openapi.install
    # The browser code under /static is public (the sign-in page needs none of it); data is not.
    if ASSETS.is_dir():
        app.mount("/static", StaticFiles(directory=ASSETS), name="static")
    app.state.auth = auth.Authenticator(settings.auth, lambda token: app.state.col.store.user_for_token(token))
    for module in (auth, labels, preferences, pages, sim, runs, ws, view):
        app.include_router(module.router)
    openapi.install(app)
    # Outermost last: headers on every reply (refusals too), then Host and Origin, then the body.
    app.add_middleware(security.BodyLimit)
    app.add_middleware(security.RequestGuard, hosts=settings.host_rule())
    app.add_middleware(security.SecurityHeaders)
    return app
