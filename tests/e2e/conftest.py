"""Fixtures of the e2e tier shared by several test files."""

from __future__ import annotations

import pytest

from app.bench.serverproc import Server
from tests.helpers import CHROMIUM, CHROMIUM_ARGS


@pytest.fixture
def browser():
    """Debian's headless chromium under Playwright (never a downloaded browser)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def _shared(data, *flags):
    """A ``col serve --no-worker --no-gusts`` (plus ``flags``) shared by several tests (a server's
    start costs 5-15 s on two busy cores), paused between them."""
    srv = Server(data, "--no-worker", "--no-gusts", *flags).start()
    srv.post("/api/sim/pause")
    return srv


def _as_new(srv):
    """The shared server as a fresh ``--new-run`` one is: a new run, Demonstration, manual
    switching, stepping (what an earlier test changed is undone; its runs stay in the store);
    paused again after the test."""
    old = srv.get("/api/state")["run_id"]
    srv.post("/api/sim/mode", {"mode": "demonstration"})
    srv.post("/api/sim/switching", {"kind": "manual"})
    srv.post("/api/sim/new-run")
    srv.post("/api/sim/resume")
    # as at a fresh server's start: the new run's first demonstration has begun and waits
    st = srv.wait(lambda s: s["run_id"] != old and s["waiting_for_person"], 30)
    assert (st["mode"], st["switching"], st["paused"]) == ("demonstration", "manual", False), st
    yield srv
    srv.post("/api/sim/pause")


@pytest.fixture(scope="session")
def _page_server(tmp_path_factory):
    srv = _shared(tmp_path_factory.mktemp("page-server"), "--no-viewer")
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="session")
def _view_server(tmp_path_factory):
    srv = _shared(tmp_path_factory.mktemp("view-server"))
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture
def page_server(_page_server):
    """The tier's shared ``col serve --no-worker --no-viewer --no-gusts``, as if new (``_as_new``)."""
    yield from _as_new(_page_server)


@pytest.fixture
def view_server(_view_server):
    """The tier's shared ``col serve --no-worker --no-gusts`` with the 3D view, as if new (``_as_new``)."""
    yield from _as_new(_view_server)
