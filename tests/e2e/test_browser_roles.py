"""Pages follow the signed-in role (Debian's chromium, a server with sign-in on): a labeler gets a
read-only trainer page (no fly, pause, reset or mode controls; the HUD fed over HTTP, no endless
"reconnecting…"), a trainer gets the controls, and every page signs out."""

import time

import pytest

from app.bench.serverproc import Server
from app.store import Store, default_url
from tests.helpers import CHROMIUM, CHROMIUM_ARGS, sign_in

CONTROLS = ("#btn-pause", "#btn-reset", "#btn-new-run", "#mode-select", "#btn-good", "#btn-padcheck")


@pytest.fixture
def server(tmp_path):
    with Store(default_url(tmp_path)) as store:
        tokens = {role: store.create_user(name=f"{role[:3]}", role=role)[1] for role in ("trainer", "labeler", "viewer")}
    srv = Server(tmp_path, "--auth", "on", "--no-worker", "--no-viewer", "--no-gusts", "--new-run").start()
    yield srv, tokens
    srv.stop()


def test_labelers_watch_read_only_trainers_fly_and_every_page_signs_out(server):
    from playwright.sync_api import sync_playwright

    srv, tokens = server
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
            sign_in(page, srv.url + "/", tokens["labeler"])
            page.wait_for_function("window.colTrainer && window.colTrainer.readonly && window.colTrainer.state",
                                   timeout=30_000)
            assert all(not page.locator(c).is_visible() for c in CONTROLS)
            assert "read-only" in page.locator("#readonly-note").inner_text().lower()
            step = page.evaluate("window.colTrainer.state.step")
            time.sleep(3)  # the HUD keeps up over HTTP, and never says it is reconnecting
            assert "reconnecting" not in page.locator("#hud-link").inner_text()
            assert page.evaluate("window.colTrainer.wsOpen") is False and page.locator("#hud-stale").is_hidden()
            assert page.evaluate("window.colTrainer.state.step") is not None and step is not None
            for path in ("/dashboard", "/label", "/"):  # every page: who, and a sign-out
                page.goto(srv.url + path)
                page.wait_for_selector("#btn-signout", state="visible", timeout=10_000)
                assert "lab (labeler)" in page.locator("#who").inner_text()
            page.click("#btn-signout")
            page.wait_for_selector("#signin-form", timeout=10_000)  # signed out: the sign-in form

            page.wait_for_load_state()
            page.fill("#signin-token", tokens["trainer"])  # the form, where the trainer page was
            page.click("#signin-form button[type=submit]")
            page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
            assert all(page.locator(c).is_visible() for c in CONTROLS) and page.locator("#readonly-note").is_hidden()
            assert page.locator("#btn-signout").is_visible()
        finally:
            browser.close()
