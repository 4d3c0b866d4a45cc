"""The trainer page fits a 1280x720 window (Debian's chromium): with the first-run guide open,
the sim paused and an error shown, the HUD does not scroll and every control is on screen."""

import pytest

from tests.helpers import CHROMIUM, CHROMIUM_ARGS


@pytest.fixture
def server(page_server):
    return page_server  # the e2e tier's shared page server (tests/e2e/conftest.py)


MEASURE = """() => {
  const hud = document.querySelector('.hud');
  const shown = [...document.querySelectorAll('.hud .controls, .hud .live, .hud .controller, .hud .facts')];
  return {page: document.scrollingElement.scrollHeight, hud: [hud.scrollHeight, hud.clientHeight],
          hudBottom: hud.getBoundingClientRect().bottom, bottoms: shown.map(e => e.getBoundingClientRect().bottom)};
}"""


def test_the_trainer_page_fits_1280x720_without_scrolling_the_hud(server):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
            page.goto(server.url + "/")
            page.wait_for_function("window.colTrainer && window.colTrainer.state", timeout=30_000)
            page.click("#btn-pause")  # the PAUSED badge
            page.wait_for_selector("#hud-paused", state="visible", timeout=5_000)
            page.select_option("#switching-select", "advantage")  # refused by this server: an error line
            page.wait_for_selector("#hud-error", state="visible", timeout=5_000)
            m = page.evaluate(MEASURE)
            assert m["page"] <= 720, m
            assert m["hud"][0] <= m["hud"][1], m  # the HUD's content fits its box: no scrolling
            assert m["hudBottom"] <= 720 and max(m["bottoms"]) <= m["hudBottom"], m
        finally:
            browser.close()
