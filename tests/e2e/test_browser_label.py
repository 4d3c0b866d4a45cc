"""The remote labeling page end to end in Debian's chromium (Playwright, no downloaded browser).

A labeler created in the store before the server starts signs in on the page, the newest recorded
episode loads and replays in the 3D view (not blank), they mark a range with the buttons and label
it good; the next episode loads, they select a range by shift-dragging the timeline and press B.
The store must then hold both labels with the labeler's user id, source "replay" and those ranges.
"""


import pytest

from app.bench.serverproc import Server
from app.store import Store
from tests.helpers import CHROMIUM, fly_episode, not_blank, wait_for

ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]  # fmt: skip


@pytest.fixture
def setup(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'col.db'}")
    user_id, token = store.create_user(name="lena", role="labeler")
    run = store.create_run(name="recorded", env_id="col/QuadrotorLanding-v0", config={})
    episodes = [fly_episode(store, run, i, seed=i, max_steps=80) for i in range(2)]
    store.close()
    srv = Server(tmp_path, "--auth", "on", "--no-worker", "--no-viewer", "--no-gusts", "--new-run").start()
    yield srv, user_id, token, episodes
    srv.stop()


def timeline_click(page, fraction, shift=False, to=None):
    box = page.locator("#timeline").bounding_box()
    y = box["y"] + box["height"] / 2
    x = lambda f: box["x"] + f * box["width"]
    if shift:
        page.keyboard.down("Shift")
    page.mouse.move(x(fraction), y)
    page.mouse.down()
    if to is not None:
        page.mouse.move(x(to), y, steps=5)
    page.mouse.up()
    if shift:
        page.keyboard.up("Shift")


def test_a_labeler_replays_and_labels_recorded_episodes(setup, tmp_path):
    from playwright.sync_api import sync_playwright

    server, user_id, token, episodes = setup
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            # wait_for_function evals its predicate, which the pages' CSP forbids: tests/test_browser_origin.py
            page = browser.new_page(viewport={"width": 1280, "height": 760}, bypass_csp=True)
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            # ---------------- sign in on the page's own form
            assert page.goto(server.url + "/label").status == 401
            page.fill("#signin-token", token)
            page.click("#signin-form button[type=submit]")
            page.wait_for_function("window.colLabel && window.colLabel.loaded", timeout=30_000)
            assert "lena (labeler)" in page.locator("#who").inner_text()
            L = lambda: page.evaluate("window.colLabel")
            assert L()["episodeId"] == episodes[1]  # nothing labelled yet: the newest first
            assert L()["webgl"] is True and page.locator("#queue tbody tr").count() == 2

            # ---------------- the replay plays and the 3D view shows the scene
            page.click("#btn-play")
            wait_for(lambda: L()["step"] >= 10, 30, "the replay to advance")
            assert L()["playing"]
            page.click("#btn-play")  # pause
            assert not L()["playing"]
            shot = page.locator("#replay").screenshot()
            (tmp_path / "replay.png").write_bytes(shot)
            assert not_blank(shot) > 5.0, "the 3D replay looks blank"

            # ---------------- a range by the buttons (timeline clicks move the playhead), then "good"
            timeline_click(page, 0.25)
            page.click("#btn-mark-start")
            a = L()["step"]
            timeline_click(page, 0.6)
            page.click("#btn-mark-end")
            b = L()["step"]
            assert 0 < a < b and L()["range"] == [a, b]
            assert f"steps {a}–{b}" in page.locator("#range-label").inner_text()
            page.click("#btn-good")
            wait_for(lambda: L()["posted"] == 1, 10, "the label to be stored")
            wait_for(lambda: L()["loaded"] and L()["episodeId"] == episodes[0], 10, "the next episode to load")
            assert page.locator("#queue tbody tr").count() == 1  # the labelled one has left the queue

            # ---------------- a range by shift-dragging the timeline, then the B key
            timeline_click(page, 0.2, shift=True, to=0.5)
            c, d = L()["range"]
            assert 0 < c < d
            page.keyboard.press("KeyB")
            wait_for(lambda: L()["posted"] == 2, 10, "the second label to be stored")
            assert errors == [], errors
        finally:
            browser.close()

    store = Store(server.db)
    try:
        first, second = store.labels(episodes[1]), store.labels(episodes[0])
    finally:
        store.close()
    assert [(x.user_id, x.label, x.source, x.t_start, x.t_end, x.window_s) for x in first] == [
        (user_id, "good", "replay", a, b, None)]  # fmt: skip
    assert [(x.user_id, x.label, x.source, x.t_start, x.t_end) for x in second] == [
        (user_id, "bad", "replay", c, d)]  # fmt: skip
