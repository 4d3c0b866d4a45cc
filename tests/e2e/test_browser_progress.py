"""Progress of the worker's long work on the page (Debian's chromium, a real worker): after a
demonstration flown by a fake pad, the run goes to Evaluation and the actor-critic's pre-training
shows a bar with done / total and the time left on the HUD and on the dashboard, which also shows
the worker and links to /label."""

import re

import pytest

from app.bench.serverproc import Server
from tests.helpers import CHROMIUM, CHROMIUM_ARGS, fake_pad_script, wait_for

PRETRAIN = 20_000  # long enough to be seen on a busy machine; the test ends the server before it is done


@pytest.fixture
def server(tmp_path):
    srv = Server(tmp_path, "--no-viewer", "--no-gusts", "--new-run", "--pace", "10",
                 "--worker-args", f"--ac-pretrain-steps {PRETRAIN}").start()
    yield srv
    srv.stop()


def test_pretraining_shows_a_progress_bar_on_the_hud_and_the_dashboard(server):
    from playwright.sync_api import sync_playwright

    run = server.get("/api/state")["run_id"]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
            page.add_init_script(fake_pad_script())
            page.goto(server.url + "/")
            page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
            # a demonstration (the pad descends to the end), then Evaluation: the actor-critic pre-trains
            page.evaluate("window.__fakePad.set([0, 1, 0, 0], false)")
            wait_for(lambda: any(e["outcome"] for e in server.get(f"/api/runs/{run}/episodes")), 60, "a demonstration")
            page.evaluate("window.__fakePad.set([0, 0, 0, 0], false)")
            server.post("/api/sim/mode", {"mode": "evaluation"})
            page.wait_for_selector("#hud-progress", state="visible", timeout=60_000)
            shown = re.compile(rf"pre-training the critic: (\d+) / {PRETRAIN} · (about \d+ (s|min \d+ s) left)")
            # R_H's fit first ("fitting the reward model: n / 500"), then the critic's pre-training
            page.wait_for_function("/pre-training the critic: .* about/.test("
                                   "document.getElementById('hud-progress-text').innerText)", timeout=30_000)
            m = shown.search(page.locator("#hud-progress-text").inner_text())
            assert m, page.locator("#hud-progress-text").inner_text()
            assert 0 < page.evaluate("document.getElementById('hud-progress-bar').value") <= int(m[1]) / PRETRAIN + 0.1
            fits = page.evaluate("(h => h.scrollHeight <= h.clientHeight)(document.querySelector('.hud'))")
            assert fits  # the bar keeps the HUD within 1280x720

            page.goto(server.url + "/dashboard")
            page.wait_for_selector("#dash-progress", state="visible", timeout=10_000)
            assert shown.search(page.locator("#dash-progress-text").inner_text())
            page.wait_for_function("/updates\\/s/.test(document.getElementById('dash-worker').innerText)",
                                   timeout=10_000)
            worker = page.locator("#dash-worker").inner_text()
            assert re.search(r"worker: alive · 0 restarts · actor-critic: pre-training · \d+ updates/s", worker), worker
            assert page.locator("a[href='/label']").count() == 1
        finally:
            browser.close()
