"""The gamepad check panel (Debian's chromium, a fake pad): "press any button" until a pad is
connected, then its raw axes, the dead-zone's effect, the mapped action and the input latency."""

import pytest

from tests.helpers import CHROMIUM, CHROMIUM_ARGS, fake_pad_script


@pytest.fixture
def server(page_server):
    return page_server  # the e2e tier's shared page server (tests/e2e/conftest.py)


def test_the_gamepad_check_shows_axes_dead_zone_action_and_latency(server):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
            page.add_init_script(fake_pad_script(connected=False))
            page.goto(server.url + "/")
            page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen && window.colTrainer.rttMs != null",
                                   timeout=30_000)
            page.click("#btn-padcheck")
            text = lambda sel: page.locator(sel).inner_text()
            page.wait_for_function("document.getElementById('pc-status').innerText.includes('Press any button')",
                                   timeout=5_000)
            assert text("#pc-raw-0") == "–" and text("#pc-deadzone") == "0.05"
            page.evaluate("window.__fakePad.connect()")
            # left x inside the dead-zone, left y half down, right x a fifth right, right y full up
            page.evaluate("window.__fakePad.set([0.03, 0.5, 0.2, -1], true)")
            page.wait_for_function("document.getElementById('pc-raw-1').innerText === '0.500'", timeout=5_000)
            assert "Fake Gamepad" in text("#pc-status")
            assert (text("#pc-raw-0"), text("#pc-dz-0")) == ("0.030", "0.000")  # inside the dead-zone: 0
            assert text("#pc-dz-1") == "0.474" and text("#pc-dz-2") == "0.158"  # (|v| - 0.05) / 0.95
            action = text("#pc-action")  # roll = right x, pitch = -right y, yaw = left x, throttle = -left y
            assert "roll 0.16 · pitch 1.00 · yaw 0.00 · throttle -0.47 · take-over ON (gamepad)" in action, action
            page.wait_for_function("/pad → page \\d+ ms · page → server ≈ \\d+ ms/.test("
                                   "document.getElementById('pc-latency').innerText)", timeout=5_000)
        finally:
            browser.close()
