"""End to end in Debian's chromium (Playwright, no downloaded browser).

A fake gamepad, injected by an init script, flies a demonstration and then an intervention with
the trigger held for part of it; the store must then hold those steps, with the hand-overs where
the trigger changed (and, on a loaded machine, where the page's main thread stalled past the
dead-man: the init script records those stalls). The 3D view must render (the screenshot is not
blank).
"""

import time

import pytest

from app.bench.serverproc import Server
from app.store import Store
from tests.helpers import CHROMIUM, not_blank, wait_for

FAKE_PAD = """
(() => {
  const buttons = Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0}));
  const state = {axes: [0, 0, 0, 0], buttons};
  window.__fakePad = {
    set(axes, trigger) {
      state.axes = axes.slice();
      state.buttons[7] = {pressed: trigger, touched: trigger, value: trigger ? 1 : 0};
    },
  };
  const pad = () => ({id: "Fake Gamepad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
                      timestamp: performance.now(), axes: state.axes.slice(),
                      buttons: state.buttons.map(b => ({...b})), vibrationActuator: null});
  Object.defineProperty(Navigator.prototype, "getGamepads", {value: () => [pad(), null, null, null],
                                                              configurable: true});
  window.addEventListener("load", () => {
    const e = new Event("gamepadconnected");
    e.gamepad = pad();
    window.dispatchEvent(e);
  });
})();
"""


def set_pad(page, throttle=0.0, trigger=False):
    # standard mapping, Mode 2: axes[1] is the left stick's y, up (climb) is negative
    page.evaluate("([t, g]) => window.__fakePad.set([0, -t, 0, 0], g)", [throttle, trigger])


def choose_mode(page, mode):
    page.select_option("#mode-select", mode)
    # a change that would abort an episode the person has flown asks first (the page's own dialog)
    page.evaluate("(d => d.open && document.getElementById('confirm-ok').click())(document.getElementById('confirm'))")


@pytest.fixture
def server(tmp_path):
    srv = Server(tmp_path, "--no-worker", "--no-gusts", "--new-run").start()
    yield srv
    srv.stop()


def test_fly_a_demonstration_and_an_intervention_from_the_browser(server, tmp_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        try:
            # wait_for_function evals its predicate, which the pages' CSP forbids: tests/test_browser_origin.py
            page = browser.new_page(viewport={"width": 1100, "height": 700}, bypass_csp=True)
            page.add_init_script(FAKE_PAD)
            page.goto(server.url + "/")
            page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
            # the 3D view renders: wait for viser's canvas in the iframe, then look at it
            frame = page.frame_locator("#view")
            frame.locator("canvas").first.wait_for(timeout=60_000)
            time.sleep(3)
            shot = page.locator("#view").screenshot()
            (tmp_path / "view.png").write_bytes(shot)
            assert not_blank(shot) > 5.0, "the 3D view looks blank"
            page.wait_for_function("document.getElementById('input-status').innerText.toLowerCase()"
                                   ".includes('gamepad')", timeout=10_000)

            # ---------------- demonstration: the fake pad descends until the episode ends
            choose_mode(page, "demonstration")
            run_id = server.get("/api/state")["run_id"]
            server.post("/api/sim/reset")
            set_pad(page, throttle=-1.0)
            st = wait_for(lambda: (lambda s: s if s["controller"] == "human" else None)(server.get("/api/state")),
                          10, "the human to have control")
            # the HUD shows it from the next state message on (10 a second, later on a loaded machine)
            page.wait_for_function("document.getElementById('hud-controller').innerText.toUpperCase()"
                                   ".includes('YOU')", timeout=10_000)
            rate = server.get("/api/state")["input_rate_hz"]
            print(f"\ninput messages received with the 3D view on: {rate:.1f} Hz")  # a figure, not asserted
            assert rate > 0, rate  # the page's samples arrive and are counted

            def finished(mode):
                eps = [e for e in server.get(f"/api/runs/{run_id}/episodes")
                       if e["mode"] == mode and e["outcome"] not in (None, "aborted")]
                return eps[-1] if eps else None

            demo = wait_for(lambda: finished("demonstration"), 60, "the demonstration to end")
            store = Store(server.db)
            steps = store.steps(demo["id"])
            human = sum(s.controller == "human" for s in steps)
            stalled = sum(s.stalled for s in steps)  # lost to page stalls (the agent held the drone)
            assert demo["human_steps"] == human and demo["stalled_steps"] == stalled
            assert human + stalled >= 0.9 * len(steps), (human, stalled, len(steps))

            # ---------------- intervention: trigger held 2 s, released 2 s, held to the ground
            set_pad(page, throttle=0.0, trigger=False)
            choose_mode(page, "intervention")
            wait_for(lambda: server.get("/api/state")["mode"] == "intervention", 5, "intervention mode")
            time.sleep(1.0)
            pressed = time.time()
            set_pad(page, throttle=0.0, trigger=True)
            time.sleep(2.0)
            released = time.time()
            set_pad(page, throttle=0.0, trigger=False)
            time.sleep(2.0)
            pressed_again = time.time()
            set_pad(page, throttle=-1.0, trigger=True)
            inter = wait_for(lambda: finished("intervention"), 60, "the intervention episode to end")
            steps = store.steps(inter["id"])
            store.close()
            # who was meant to fly: a step lost to a page stall while the trigger was held is the
            # person's (the record flags it; a loaded machine stalls the page now and then)
            ctrl = ["human" if s.stalled else s.controller for s in steps]
            wall = [s.wall_time for s in steps]
            assert [s.t for s in steps] == list(range(len(steps)))
            flips = [t for t in range(1, len(ctrl)) if ctrl[t] != ctrl[t - 1]]
            assert all(steps[t].handover for t in flips)
            # agent -> human (held) -> agent (released) -> human (held to the ground): three
            # hand-overs, each after the test changed the trigger; a stall is no new intervention
            assert len(flips) == 3, (flips, ctrl)
            assert ctrl[0] == "agent" and ctrl[flips[0]] == "human" and ctrl[flips[1]] == "agent"
            assert wall[flips[0]] >= pressed and wall[flips[1]] >= released and wall[flips[2]] >= pressed_again
            assert inter["interventions"] == 2

            # ---------------- evaluation: the agent flies, the person judges (key G, page button)
            set_pad(page, throttle=0.0, trigger=False)
            choose_mode(page, "evaluation")
            wait_for(lambda: server.get("/api/state")["mode"] == "evaluation", 5, "evaluation mode")
            time.sleep(1.5)
            page.keyboard.press("KeyG")
            page.click("#btn-bad")
            eval_ep = server.get("/api/state")["episode_id"]
            store = Store(server.db)
            got = wait_for(lambda: (lambda labs: labs if len(labs) >= 2 else None)(store.labels(eval_ep)),
                           10, "two live labels in the store")
            store.close()
            assert sorted(lab.label for lab in got) == ["bad", "good"]
            assert all(lab.source == "live" and lab.t_start <= lab.t_end for lab in got)

            # ---------------- the dashboard lists those episodes and draws its plots
            page.goto(server.url + "/dashboard")
            page.wait_for_function(
                "document.querySelectorAll('#episodes-table tbody tr').length >= 2", timeout=20_000)
            for plot in ("#plot-return", "#plot-samples", "#plot-interventions"):
                page.locator(f"{plot} canvas").first.wait_for(timeout=10_000)
            href = page.locator("#export-csv").get_attribute("href")
            assert href == f"/api/runs/{run_id}/export.csv"
            # the version the run keeps (the worker's version selection publishes it as metrics)
            store = Store(server.db)
            store.add_metrics(run_id=run_id, rows=[{"time": time.time(), "version": None, "name": k, "value": v} for k, v in
                                       (("champion_version", 3.0), ("champion_score", 0.9), ("champion_episodes", 5.0),
                                        ("selection_kept", 1.0), ("selection_rejected", 2.0))])
            store.close()
            page.wait_for_function("document.getElementById('summary').textContent.includes("
                                   "'kept v3 (return 0.90 over 5 episodes; 1 kept, 2 rejected)')", timeout=10_000)
        finally:
            browser.close()
