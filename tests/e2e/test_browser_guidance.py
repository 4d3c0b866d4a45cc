"""The trainer page guides a newcomer (Debian's chromium, Playwright): the first-run panel is shown
once and remembered, each episode's end is said in words, and a new run, or a reset or mode
change that would abort a flown episode, asks first."""

import re
import time

import pytest

from tests.helpers import CHROMIUM, CHROMIUM_ARGS, fake_pad_script, wait_for


@pytest.fixture
def server(page_server):
    return page_server  # the e2e tier's shared page server (tests/e2e/conftest.py)


@pytest.fixture
def page(server):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        # wait_for_function evals its predicate, which the pages' CSP forbids: bypass_csp
        page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
        page.add_init_script(fake_pad_script())
        page.on("pageerror", lambda e: print("pageerror:", e))
        page.goto(server.url + "/")
        page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
        yield page
        browser.close()


def test_the_first_run_guide_shows_once_and_help_brings_it_back(page):
    guide = page.locator("#guide")
    assert guide.is_visible()
    text = guide.inner_text().lower()
    for words in ("demonstration", "intervention", "evaluation", "take over", "w/s"):
        assert words in text, words
    assert page.locator("#guide svg.pad-map").is_visible()  # the pad's controls as a picture
    page.click("#guide-close")
    assert not guide.is_visible()
    page.reload()
    page.wait_for_function("window.colTrainer && window.colTrainer.state", timeout=30_000)
    assert not guide.is_visible()  # remembered
    page.click("#btn-help")
    assert guide.is_visible()


def test_an_episode_end_is_said_and_losing_work_asks_first(page, server):
    run = server.get("/api/state")["run_id"]
    # a new run always asks; "cancel" keeps the run
    page.click("#btn-new-run")
    assert page.locator("#confirm").is_visible() and "new run" in page.locator("#confirm-text").inner_text().lower()
    page.click("#confirm-cancel")
    time.sleep(0.5)
    assert server.get("/api/state")["run_id"] == run
    page.click("#btn-new-run")
    page.click("#confirm-ok")
    run = wait_for(lambda: (lambda r: r if r != run else None)(server.get("/api/state")["run_id"]), 5, "a new run")

    # a demonstration flown down to the end: the page says how it ended, with the return
    page.evaluate("window.__fakePad.set([0, 1, 0, 0], false)")  # left stick down: descend
    end = wait_for(lambda: server.get("/api/state")["last_episode"], 60, "the demonstration to end")
    page.wait_for_selector("#episode-end", state="visible", timeout=5_000)
    said = page.locator("#episode-end").inner_text()
    word = {"landed": "Landed", "missed": "Missed", "timeout": "Timeout"}[end["outcome"]]
    assert word in said and f"return {end['return']:.2f}" in said, (said, end)
    assert f"{end['distance_m']:.1f} m" in said and f"you flew {end['human_steps']} of {end['steps']}" in said

    # the next episode, flown a little: a reset or a mode change asks first, "cancel" keeps it
    wait_for(lambda: server.get("/api/state")["human_steps"] >= 3, 10, "human steps in the next episode")
    page.evaluate("window.__fakePad.set([0, 0, 0, 0], false)")
    episode = server.get("/api/state")["episode"]
    page.click("#btn-reset")
    assert re.search(r"flown for \d+ steps", page.locator("#confirm-text").inner_text())
    page.click("#confirm-cancel")
    page.select_option("#mode-select", "autonomous")
    assert page.locator("#confirm").is_visible()
    page.click("#confirm-cancel")
    time.sleep(0.5)
    st = server.get("/api/state")
    assert (st["episode"], st["mode"]) == (episode, "demonstration")
    assert page.locator("#mode-select").input_value() == "demonstration"  # put back
    page.click("#btn-reset")
    page.click("#confirm-ok")
    wait_for(lambda: server.get("/api/state")["episode"] == episode + 1, 5, "the reset")
    assert server.get(f"/api/runs/{run}/episodes")[1]["outcome"] == "aborted"
    # an episode nobody flew is reset without a question
    page.click("#btn-reset")
    wait_for(lambda: server.get("/api/state")["episode"] == episode + 2, 5, "the unasked reset")
    assert not page.locator("#confirm").is_visible()
