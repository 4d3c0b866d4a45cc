"""The "A or B?" panel of /label end to end in Debian's chromium: a labeler signs in, opens the
panel, two clips of recorded episodes load side by side in their 3D views, they answer one pair
with the button and the next with the keyboard ("S": same); the store holds both answers with
the labeler's user id and the clips the page showed."""

import json

import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from app.bench.serverproc import Server
from app.store import Store
from tests.helpers import fly_episode, sign_in, wait_for


@pytest.fixture
def setup(tmp_path):
    with Store(f"sqlite:///{tmp_path / 'col.db'}") as store:
        user_id, token = store.create_user(name="lena", role="labeler")
        run = store.create_run(name="recorded", env_id="col/QuadrotorLanding-v0", config={})
        episodes = [fly_episode(store, run, i, seed=i, max_steps=80) for i in range(2)]
    srv = Server(tmp_path, "--auth", "on", "--no-worker", "--no-viewer", "--no-gusts", "--new-run").start()
    yield srv, user_id, token, episodes
    srv.stop()


def _wait(page, expr: str, timeout_ms: int) -> None:
    """``page.wait_for_function`` that says, on a timeout, what the panel was showing."""
    try:
        page.wait_for_function(expr, timeout=timeout_ms)
    except PlaywrightTimeout as e:
        state = page.evaluate("JSON.stringify({...(window.colPrefs || {}), "
                              "status: document.getElementById('pref-status').textContent, "
                              "error: document.getElementById('pref-error').textContent})")
        raise AssertionError(f"{expr!r} not true within {timeout_ms} ms: {json.loads(state)}") from e


def test_a_labeler_answers_a_or_b_and_it_is_stored(setup, browser):
    server, user_id, token, episodes = setup
    page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    sign_in(page, server.url + "/label", token)
    page.wait_for_selector("#tab-ab", state="visible", timeout=20_000)
    page.click("#tab-ab")  # waits for the tab to be enabled: label.js has wired it
    _wait(page, "window.colPrefs && window.colPrefs.loaded", 90_000)
    assert page.locator("#view-a canvas").is_visible() and page.locator("#view-b canvas").is_visible()
    assert page.locator("#label-layout").is_hidden()
    first = page.evaluate("window.colPrefs.pair")
    assert {first["a"]["episode_id"], first["b"]["episode_id"]} <= set(episodes)
    assert f"steps {first['a']['t_start']}" in page.locator("#cap-a").inner_text()
    page.click("#btn-pref-b")
    _wait(page, "window.colPrefs.posted === 1 && window.colPrefs.loaded", 60_000)
    second = page.evaluate("window.colPrefs.pair")
    page.keyboard.press("s")  # same
    _wait(page, "window.colPrefs.posted === 2", 60_000)
    assert "stored" in page.locator("#pref-status").inner_text()
    assert page.evaluate("window.colPrefs.frames") > 0 and not errors, errors

    with Store(f"sqlite:///{server.data_dir / 'col.db'}") as store:
        rows = wait_for(lambda: (r := store.preferences()) and len(r) == 2 and r, 5, "two stored answers")
    clip = lambda c: (c["episode_id"], c["t_start"], c["t_end"])
    for row, pair, answer in zip(rows, (first, second), ("b", "same")):
        assert row.answer == answer and row.user_id == user_id and row.user == "lena"
        assert (row.episode_a, row.a_start, row.a_end) == clip(pair["a"])
        assert (row.episode_b, row.b_start, row.b_end) == clip(pair["b"])
