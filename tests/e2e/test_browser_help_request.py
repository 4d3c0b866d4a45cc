"""Requested intervention in a real browser (Debian's chromium, Playwright): when the agent asks
for help, the trainer page shows the prompt (and beeps); taking over clears it."""

import pytest

from app.bench.serverproc import Server
from tests.e2e.test_browser_fit import MEASURE
from tests.helpers import fake_pad_script, wait_for

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def server(tmp_path):
    srv = Server(tmp_path, "--no-worker", "--no-viewer", "--no-gusts", "--new-run",
                 "--mode", "requested-intervention", "--request-rate", "0.5").start()
    yield srv
    srv.stop()


def test_the_request_prompt_appears_when_the_agent_asks_and_a_take_over_clears_it(browser, server):
    assert "requested-intervention" in server.get("/api/config")["modes"]
    page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
    page.add_init_script(fake_pad_script())
    page.goto(server.url + "/")
    page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
    page.click("#guide-close")
    assert page.locator("#request-controls").is_visible()  # the trainer's rate, in this mode only
    prompt = page.locator("#help-request")
    prompt.wait_for(state="visible", timeout=30_000)  # the rule warms up on ~3 s of the agent's steps
    assert "take over" in prompt.inner_text().lower()
    assert page.evaluate("window.colTrainer.helpShown") >= 1 and page.evaluate("window.colTrainer.beeps") >= 1
    m = page.evaluate(MEASURE)  # this mode's extra HUD lines still fit 1280x720 without scrolling
    assert m["page"] <= 720 and m["hud"][0] <= m["hud"][1], m
    page.evaluate("window.__fakePad.set([0, 0, 0, 0], true)")  # the person takes over
    wait_for(lambda: server.get("/api/state")["controller"] == "human", 10, "the take-over")
    prompt.wait_for(state="hidden", timeout=5_000)
