"""The HTML pages (the sign-in form for a visitor without a user)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse

from app import auth
from app.auth import PageViewer
from app.services import ASSETS

router = APIRouter()


@router.get("/", response_class=FileResponse, summary="The trainer page")
def index(request: Request, user: PageViewer):
    return auth.page_response(request, user, ASSETS / "index.html")


@router.get("/dashboard", response_class=FileResponse, summary="The training dashboard")
def dashboard(request: Request, user: PageViewer):
    return auth.page_response(request, user, ASSETS / "dashboard.html")
