"""The key-to-motion measurement of ``col bench browser`` (``app/bench/motion.py``) sees what it
says it sees, in Debian's chromium: the hook in the 3D view's frame gets the drone's pose message
only after a key press on a waiting demonstration, the pose is a moved one, and the stage stamps
of the server, the proxy and the view come in the order the data flows."""

from __future__ import annotations

import time

import pytest

from app.bench.motion import MOTION_HOOK, clock_offset, motion_trial, view_frame


@pytest.mark.slow
def test_a_key_press_on_a_waiting_demonstration_moves_the_drone_in_the_view_and_each_stage_is_stamped(
        view_server, browser):
    srv = view_server  # the e2e tier's shared server with the 3D view, a new run in Demonstration
    # a small window: the view's software rendering costs less (the bench times 1280x720)
    page = browser.new_page(viewport={"width": 800, "height": 500}, bypass_csp=True)
    page.add_init_script(MOTION_HOOK)
    page.goto(srv.url + "/")
    page.wait_for_function("window.colTrainer && window.colTrainer.wsOpen", timeout=30_000)
    page.locator("#hud-mode").click()  # the page (not the view) has the keyboard
    node = srv.get("/api/stats")["viewer"]["drone_node"]
    assert node and node.startswith("/")
    frame = view_frame(page, node)

    # untouched, a waiting demonstration does not move the drone: the armed hook sees no pose
    srv.wait(lambda s: s["waiting_for_person"], timeout=20)
    # The episode's start pose can reach the view just after the sim says it waits (seen in CI:
    # the reset's pose inside the untouched second); let it arrive before listening.
    time.sleep(2.0)
    frame.evaluate("window.__colMotion.armed = true")
    time.sleep(1.0)
    assert frame.evaluate("window.__colMotion.pose") is None
    frame.evaluate("window.__colMotion.armed = false")

    (page_off, page_err), (view_off, view_err) = clock_offset(page.main_frame, 3), clock_offset(frame, 3)
    assert abs(page_off) < 1000 and abs(view_off) < 1000  # one machine, one clock
    t = motion_trial(page, frame, srv, (page_off, view_off), settle_s=0.3)
    assert t["rest"] is not None and t["moved"] != t["rest"], "the pose after the press is not a moved one"
    assert not srv.get("/api/state")["waiting_for_person"]
    # one clock each (the server's; the view's); across clocks within their error bounds
    assert t["input_received"] <= t["step"] <= t["pushed"] <= t["relayed"]
    assert t["in_view"] <= t["drawn"]
    slack = page_err + view_err + 2.0
    assert t["key"] <= t["input_received"] + slack
    assert t["relayed"] <= t["in_view"] + slack
