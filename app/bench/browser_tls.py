"""``col bench browser-tls``: the trainer page's latencies in a real browser, over https and plain http.

For each variant a real ``col serve`` on 127.0.0.1, no worker, Intervention mode, and Debian's
headless Chromium (Playwright, a dev dependency): ``https`` and ``http`` with sign-in on (the same
page and the same proxied 3D view, framed on the page's own host; https with a self-signed pair
made for the run, ``app.tls``), and ``http-open``, sign-in off, where the page frames the view
under the loopback twin name (its own renderer process: docs/api.md "The 3D view").

- ``--loads`` fresh page loads, each timed from just before the navigation: the page's ``load``
  event, its websocket open, its first ``state`` message, and the 3D view connected (viser counts
  the browser's client once it reported its camera, through the app's ``/view`` proxy; read from
  ``/api/stats`` every 20 ms, so that figure is ±20 ms).
- ``--tries`` take-overs with the keyboard on the last page (Space held ~1 s, released ~1 s): key
  to HUD (the keydown until the HUD shows the server's "take-over held": page -> input worker ->
  websocket -> server -> the next state message), take-over on (keydown until the HUD says "YOU
  HAVE CONTROL": a sim step flown by the person) and off (keyup until it no longer does). Times
  are taken in the page (event time stamps, a MutationObserver on the HUD), on one clock.

Reported: median and p90 of each, per variant. Loopback only; the figures include the sim's
10.5 Hz step and 10 Hz state cadence, which bound take-over latency from below on average.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from app.bench.motion import MOTION_HOOK, measure_motion
from app.bench.serverproc import Server, poll_until
from col_core.cli import Opt, every, parse

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-quic",
        "--no-first-run", "--disable-component-update", "--disable-sync"]  # fmt: skip

# Runs before the page's own scripts: the first websocket open and state, and every HUD change.
PROBE = """
window.__bench = {ws: null, state: null, hud: [], keys: []};
const now = () => performance.timeOrigin + performance.now();
const poll = setInterval(() => {
  const T = window.colTrainer;
  if (!T) return;
  if (T.wsOpen && window.__bench.ws === null) window.__bench.ws = now();
  if (T.state && window.__bench.state === null) window.__bench.state = now();
  if (window.__bench.ws !== null && window.__bench.state !== null) clearInterval(poll);
}, 2);
for (const type of ["keydown", "keyup"]) {
  addEventListener(type, (e) => { if (!e.repeat) window.__bench.keys.push([type, e.code, performance.timeOrigin + e.timeStamp]); },
                   {capture: true});
}
document.addEventListener("DOMContentLoaded", () => {
  for (const id of ["hud-controller", "hud-server-input"]) {
    const el = document.getElementById(id);
    new MutationObserver(() => window.__bench.hud.push([id, el.textContent, now()]))
      .observe(el, {childList: true, characterData: true, subtree: true});
  }
});
"""


def _quantiles(values: list[float]) -> tuple[float, float] | None:
    if not values:
        return None
    if len(values) == 1:
        return values[0], values[0]
    return statistics.median(values), statistics.quantiles(values, n=10, method="inclusive")[-1]


MISS_S = 30.0


def _view_clients(srv: Server) -> int:
    return srv.get("/api/stats").get("viewer", {}).get("clients", 0)


def _load(ctx, srv: Server) -> tuple[object, dict[str, float]]:
    """One fresh page load: its timings in ms from just before the navigation."""
    poll_until(lambda: _view_clients(srv) == 0, 20, "the previous view to disconnect")
    page = ctx.new_page()
    t0 = time.time() * 1000
    page.goto(srv.url + "/", wait_until="load")
    loaded = page.evaluate("performance.timeOrigin + performance.getEntriesByType('navigation')[0].loadEventEnd")
    poll_until(lambda: _view_clients(srv) >= 1, 60, "the 3D view to connect")
    view = time.time() * 1000
    probe = poll_until(lambda: page.evaluate("window.__bench.ws && window.__bench.state && window.__bench"),
                  30, "the page's websocket and first state")  # fmt: skip
    return page, {"page load": loaded - t0, "websocket open": probe["ws"] - t0,
                  "first state": probe["state"] - t0, "3D view connected": view - t0}


def _takeovers(page, srv: Server, tries: int) -> dict[str, list[float]]:
    """``tries`` Space holds; per try the latencies (ms) read back from the page's probe. A hold or
    release the server did not see within ``MISS_S`` counts as missed (reported, not timed)."""
    srv.post("/api/sim/resume")
    poll_until(lambda: srv.get("/api/state")["controller"] == "agent", 30, "the agent to fly")
    page.bring_to_front()  # the page, not the view, has the keyboard
    page.evaluate("document.activeElement && document.activeElement.blur()")
    missed = 0
    for _ in range(tries):
        for key, who in ((page.keyboard.down, "human"), (page.keyboard.up, "agent")):
            key("Space")
            try:
                poll_until(lambda w=who: srv.get("/api/state")["controller"] == w, MISS_S, "the hand-over", every=0.05)
            except TimeoutError:
                missed += 1
            time.sleep(1.0)
    time.sleep(0.3)
    b = page.evaluate("window.__bench")
    out = {"key to HUD": [], "take-over on": [], "take-over off": [], "missed hand-overs": [missed]}
    for kind, code, t in b["keys"]:
        if code != "Space":
            continue
        later = [(el, text, th) for el, text, th in b["hud"] if th >= t]
        if kind == "keydown":
            held = next((th for el, text, th in later if el == "hud-server-input" and "take-over held" in text), None)
            you = next((th for el, text, th in later if el == "hud-controller" and "YOU" in text), None)
            out["key to HUD"] += [held - t] if held else []
            out["take-over on"] += [you - t] if you else []
        else:
            back = next((th for el, text, th in later if el == "hud-controller" and "YOU" not in text), None)
            out["take-over off"] += [back - t] if back else []
    return out


VARIANTS = {"https": (True, "on"), "http": (False, "on"), "http-open": (False, "off")}


def run_variant(name: str, loads: int, tries: int, out_dir: Path, motions: int = 0) -> dict[str, list[float]]:
    from playwright.sync_api import sync_playwright

    from app.store import Store, default_url
    from app.tls import self_signed

    tls, auth = VARIANTS[name]
    data = out_dir / name
    data.mkdir(parents=True)
    with Store(default_url(data)) as store:
        token = store.create_user(name="bench", role="trainer")[1]
    pair = self_signed(data / "tls") if tls else None
    srv = Server(data, "--auth", auth, "--no-worker", "--no-gusts", "--new-run", "--mode", "intervention",
                 token=token, tls=pair).start(timeout=180)  # fmt: skip
    results: dict[str, list[float]] = {}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            ctx = browser.new_context(viewport={"width": 1100, "height": 700}, ignore_https_errors=True)
            ctx.add_cookies([{"name": "col_token", "value": token, "url": srv.url}])
            ctx.add_init_script(PROBE)
            if motions:
                ctx.add_init_script(MOTION_HOOK)  # in the page and in the view's frame (motion.py)
            page = None
            for _ in range(loads):
                if page is not None:
                    page.close()
                page, timings = _load(ctx, srv)
                for k, v in timings.items():
                    results.setdefault(k, []).append(v)
            results.update(_takeovers(page, srv, tries))
            if motions:
                results.update(measure_motion(page, srv, motions))
            browser.close()
    finally:
        srv.stop()
    return results


def report(by_scheme: dict[str, dict[str, list[float]]], cmd: str) -> str:
    names = list(next(iter(by_scheme.values())))
    lines = [f"$ {cmd}", "", "| ms (median / p90, n) | " + " | ".join(by_scheme) + " |",
             "|---|" + "---|" * len(by_scheme)]  # fmt: skip
    for name in names:
        cells = []
        for r in by_scheme.values():
            q = _quantiles(r.get(name, []))
            if name == "missed hand-overs":
                cells.append(str(r[name][0]))
            else:
                cells.append(f"{q[0]:.0f} / {q[1]:.0f} (n={len(r[name])})" if q else "–")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass(frozen=True)
class BrowserTlsBenchConfig:
    """What is timed per scheme, and over which schemes."""

    loads: int = 5
    """Fresh page loads per scheme."""
    tries: int = 20
    """Take-overs (Space held, released) per scheme."""
    motions: int = 10
    """Key presses timed to the drone moving in the 3D view per scheme (0: none)."""
    variants: tuple[str, ...] = tuple(VARIANTS)
    """https and http: sign-in on; http-open: sign-in off (the view under the twin name)."""

    def __post_init__(self) -> None:
        if self.loads < 1 or self.tries < 1:
            raise ValueError("--loads and --tries must be >= 1")
        if self.motions < 0 or not self.variants:
            raise ValueError("--motions must be >= 0 and --variants name at least one")


def options(argv: list[str] | None = None) -> BrowserTlsBenchConfig:
    """``col bench browser-tls``'s command line, parsed (``--help``: the options; exit 2 on a bad one)."""
    return parse(BrowserTlsBenchConfig, argv, prog="col bench browser-tls", description=__doc__.split("\n\n")[0],
                 shown={BrowserTlsBenchConfig: every(BrowserTlsBenchConfig, variants=Opt(choices=tuple(VARIANTS)))})


def main(argv: list[str] | None = None) -> int:
    from col_core.bench.runner import command_line

    args = options(argv)
    with tempfile.TemporaryDirectory(prefix="col-bench-browser-") as tmp:
        by_scheme = {}
        for v in args.variants:
            by_scheme[v] = run_variant(v, args.loads, args.tries, Path(tmp), args.motions)
            print(f"{v}: done", file=sys.stderr, flush=True)
    print(report(by_scheme, command_line("browser-tls", argv)))
    return 0
