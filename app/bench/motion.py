"""Key press to the drone moving in the 3D view, in a real browser (part of ``col bench browser``).

The trial: a demonstration waits for the person (``waiting_for_person``: the sim takes no step
and the drone stands still until a stick or key acts), so the first pose of the drone that
reaches the view after a key press is the press's doing, and nothing else moves the drone
before it. Each trial resets the episode, waits until the view has shown the reset pose, then
holds W (throttle up) until the view has drawn the drone moved, and releases it.

Where each time is taken (all on the wall clock, ms; the browser's ``performance.timeOrigin +
performance.now()`` is put on the bench's ``time.time()`` by ``clock_offset``, which the server
shares):

- ``key``: the trainer page's capture-phase ``keydown`` listener (as the page's own handler sees it);
- ``input_received``: the server reads the input frame off ``/ws/control`` (``first_motion`` in
  ``/api/stats``, from ``InputSample.received``); between the two: the page's input worker;
- ``step``: the sim's first control step that flies it (the waiting demonstration polls the
  input once per 10.5 Hz control step, so this adds up to 95 ms);
- ``pushed``: the viewer's push thread hands that step's first pose to viser (30 Hz ticks:
  up to 33 ms; ``traced_push_time`` in ``/api/stats``'s ``viewer``);
- ``relayed``: the app's ``/view/`` proxy takes viser's next frame to pass it on to the browser
  (``traced_relay_time``): viser's event loop, its websocket to the proxy;
- ``in_view``: the decoded ``SetPositionMessage`` of the drone's node reaches the view's main
  thread (``MOTION_HOOK`` below): loopback, the view's websocket worker (which decodes the batch
  and may pace batches out), its post to the view's main thread (a busy one takes it late); and
  the proxy's send, which waits while the browser does not read;
- ``drawn``: the end of the first animation frame after that (viser applies queued scene
  messages in its render loop, before the frame's ``render``), i.e. the frame whose draw calls
  show the drone moved. The compositor's presenting it is not seen (software rendering).
"""

from __future__ import annotations

import random
import statistics
import time

from app.bench.serverproc import poll_until

POLL_S = 0.01
"""Seconds between the bench's polls of the server and the view."""

# Runs in every frame before its own scripts; active in the 3D view (``/view/``) only. viser's
# client owns its websocket in a dedicated worker that decodes each message batch (zstd, msgpack)
# and posts it to the main thread, so the hook wraps ``Worker`` to see those posts first, and
# ``requestAnimationFrame`` to stamp the end of the frame that applies them.
# In the trainer page itself it stamps the W key's ``keydown`` (registered before the page's own).
MOTION_HOOK = """(() => {
  if (!location.pathname.startsWith("/view")) {
    const K = window.__colKey = {t: null};
    addEventListener("keydown", (e) => { if (e.code === "KeyW" && !e.repeat) K.t = performance.timeOrigin + performance.now(); },
                     true);
    return;
  }
  const M = window.__colMotion = {node: null, armed: false, pose: null, frame: null, last: null, rest: null,
                                  batches: 0, stall: 0, frames: 0, lastTs: null};
  const now = () => performance.timeOrigin + performance.now();
  const Real = window.Worker;
  window.Worker = class extends Real {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (ev) => {
        const d = ev.data;
        if (!d || d.type !== "message_batch") return;
        const t = now();
        M.batches += 1;
        for (const m of d.messages) {
          if (m.type !== "SetPositionMessage" || m.name !== M.node) continue;
          if (M.armed && M.pose === null) M.pose = {t, position: Array.from(m.position)};
          M.last = Array.from(m.position);
        }
      });
    }
  };
  // how busy the view's main thread is while armed: the longest wait of a 20 ms timer, frames run
  let due = performance.now() + 20;
  setInterval(() => { const t = performance.now(); if (M.armed) M.stall = Math.max(M.stall, t - due); due = t + 20; }, 20);
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (cb) => raf((ts) => {
    if (M.armed && M.frame === null && ts !== M.lastTs) { M.frames += 1; M.lastTs = ts; }
    const applies = M.pose !== null && (M.frame === null || M.frame.ts === ts);
    cb(ts);
    if (applies) M.frame = {ts, t: now()};
  });
})()"""

ROWS = {  # row name: (from, to)
    "key to drone moving in the 3D view (frame drawn)": ("key", "drawn"),
    "- key to the server has the input": ("key", "input_received"),
    "- input to the sim's first step with it": ("input_received", "step"),
    "- step to its pose handed to viser": ("step", "pushed"),
    "- viser and the /view/ proxy": ("pushed", "relayed"),
    "- proxy to pose in the view's page": ("relayed", "in_view"),
    "- pose in the view's page to the frame drawn": ("in_view", "drawn"),
}


def clock_offset(frame, tries: int = 40, bound_ms: float = 5.0, budget_s: float = 60.0) -> tuple[float, float]:
    """``time.time()`` minus the frame's ``performance.timeOrigin + performance.now()`` (ms) and
    its error bound: each read lies between two bench clock reads, so the offset lies in each
    bracket; the midpoint and half-width of their intersection. Reads go on (up to ``tries``, or
    ``budget_s``) until the bound is ``bound_ms``: a read in a busy view waits for its frame."""
    lo, hi = -float("inf"), float("inf")
    end = time.monotonic() + budget_s
    for i in range(tries):
        t0 = 1000.0 * time.time()
        t = frame.evaluate("performance.timeOrigin + performance.now()")
        t1 = 1000.0 * time.time()
        lo, hi = max(lo, t0 - t), min(hi, t1 - t)
        if lo > hi:
            raise RuntimeError(f"the browser's clock moved against the bench's during the reads ({lo:.1f} > {hi:.1f} ms)")
        if (i >= 2 and (hi - lo) / 2 <= bound_ms) or time.monotonic() > end:
            break
    return (lo + hi) / 2, (hi - lo) / 2


def view_frame(page, node: str):
    """The 3D view's frame in the trainer page (the iframe's ``/view/``), once its client runs,
    with its hook told the drone's node (``/api/stats``'s ``viewer.drone_node``)."""
    page.frame_locator("#view").locator("canvas").first.wait_for(timeout=60_000)
    for frame in page.frames:
        if "/view/" in frame.url and frame.evaluate("!!window.__colMotion"):
            frame.evaluate("n => { window.__colMotion.node = n; }", node)
            return frame
    raise RuntimeError("the 3D view's frame has no motion hook (add MOTION_HOOK as an init script)")


def _idle_demo(server) -> int:
    """Reset into a fresh waiting demonstration whose reset pose the view has shown; its index."""
    before = server.get("/api/state")["episode"]
    server.post("/api/sim/reset")
    state = poll_until(lambda: (s := server.get("/api/state"))["episode"] != before and s["waiting_for_person"] and s,
                       10, "a new demonstration waiting for the person", every=POLL_S)
    poll_until(lambda: server.get("/api/stats")["viewer"]["backlog"] == 0, 5, "the view's reset pose", every=POLL_S)
    return state["episode"]


def motion_trial(page, frame, server, offsets: tuple[float, float], settle_s: float = 0.4) -> dict:
    """One press: the stage times (ms, bench wall clock; the page's and the view's clocks moved
    by ``offsets``) of one key press moving the drone, and the drone's position in the view
    before the press (``rest``, the last one its node had) and in the first pose after (``moved``)."""
    episode = _idle_demo(server)
    time.sleep(settle_s)  # a random phase of the sim's poll and the viewer's ticks (the caller's)
    frame.evaluate("(() => { const M = window.__colMotion; M.pose = null; M.frame = null; M.rest = M.last;"
                   " M.stall = 0; M.frames = 0; M.armedAt = performance.timeOrigin + performance.now(); M.armed = true; })()")
    page.evaluate("window.__colKey.t = null")
    page.keyboard.down("KeyW")
    try:
        seen = poll_until(lambda: frame.evaluate("(M => M.frame && M)(window.__colMotion)"), 30,
                          "the drone to move in the view", every=POLL_S)  # a starved view draws a frame every few s
    finally:
        page.keyboard.up("KeyW")
        frame.evaluate("window.__colMotion.armed = false")
    stats = poll_until(lambda: (s := server.get("/api/stats"))["first_motion"] and s["first_motion"]["episode"] == episode
                       and (s["viewer"]["traced_push_time"] or 0) >= s["first_motion"]["step"]
                       and s["viewer"]["traced_relay_time"] and s, 5, "the server's stamps", every=POLL_S)
    page_off, view_off = offsets
    fm, viewer = stats["first_motion"], stats["viewer"]
    return {"key": page.evaluate("window.__colKey.t") + page_off,
            "input_received": 1000 * fm["input_received"], "step": 1000 * fm["step"],
            "pushed": 1000 * viewer["traced_push_time"], "relayed": 1000 * viewer["traced_relay_time"],
            "in_view": seen["pose"]["t"] + view_off, "drawn": seen["frame"]["t"] + view_off,
            "rest": seen["rest"], "moved": seen["pose"]["position"],
            # the view's main thread from arming to the frame drawn: its longest stall, its frames/s
            "view_stall_ms": seen["stall"], "view_fps": 1000 * seen["frames"] / max(1.0, seen["frame"]["t"] - seen["armedAt"])}


def measure_motion(page, server, n: int, seed: int = 1) -> dict[str, list[float]]:
    """``n`` presses of W, each on a fresh waiting demonstration: the ``ROWS``' samples (ms).
    ``page`` was opened with ``MOTION_HOOK`` as an init script and has the keyboard."""
    rng = random.Random(seed)
    server.post("/api/sim/mode", {"mode": "demonstration"})
    frame = view_frame(page, server.get("/api/stats")["viewer"]["drone_node"])
    (page_off, page_err), (view_off, view_err) = clock_offset(page.main_frame), clock_offset(frame)
    print(f"browser clocks to the bench's: page {page_off:+.1f} ± {page_err:.1f} ms, view {view_off:+.1f} ± {view_err:.1f} ms",
          flush=True)
    out = {row: [] for row in ROWS}
    stalls, fps = [], []
    for _ in range(n):
        t = motion_trial(page, frame, server, (page_off, view_off), settle_s=rng.uniform(0.3, 0.7))
        for row, (a, b) in ROWS.items():
            out[row].append(t[b] - t[a])
        stalls.append(t["view_stall_ms"])
        fps.append(t["view_fps"])
    (p2, pe2), (v2, ve2) = clock_offset(page.main_frame), clock_offset(frame)
    print(f"and after the presses: page {p2:+.1f} ± {pe2:.1f} ms, view {v2:+.1f} ± {ve2:.1f} ms", flush=True)
    print(f"the view's main thread per press: longest stall median {statistics.median(stalls):.0f} ms "
          f"(max {max(stalls):.0f}), {statistics.median(fps):.1f} frames/s", flush=True)
    return out
